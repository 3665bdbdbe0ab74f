"""``campbell.png``: tuned backward and forward frequencies against rotation speed."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot(rows, model, engine_orders, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fam = [r for r in rows if r["family"] == model.family]
    speeds = np.unique([r["omega_rotation"] for r in fam])
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    cmap = plt.get_cmap("viridis")
    n_nd = model.n_blades // 2 + 1
    for nd in range(n_nd):
        sel = [r for r in fam if r["nodal_diameter"] == nd]
        colour = cmap(nd / max(n_nd - 1, 1))
        ax.plot(speeds, [r["backward"] for r in sel], "-", color=colour, lw=1.2, label=f"{nd}ND")
        if 0 < nd < model.n_blades / 2:
            ax.plot(speeds, [r["forward"] for r in sel], "--", color=colour, lw=1.0)
    lo, hi = ax.get_ylim()
    for e in engine_orders:
        if e == 0:
            continue
        ax.plot(speeds, abs(e) * speeds, ":", color="0.4", lw=0.8)
        x = min(hi / abs(e), speeds[-1])  # where the line leaves the plot
        if lo <= abs(e) * x <= hi:
            ax.annotate(f"{abs(e)}EO", (x, abs(e) * x), fontsize=7, ha="right", va="top")
    if model.omega_rotation > 0:
        ax.axvline(model.omega_rotation, color="k", lw=0.6)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("rotation speed (rad/s)")
    ax.set_ylabel("natural frequency, rotating frame (rad/s)")
    ax.set_title(f"Family {model.family}: backward (solid) and forward (dashed) waves")
    ax.legend(fontsize=6, ncol=2, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
