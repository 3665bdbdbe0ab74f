"""``campbell.png`` and ``interference.png``: tuned rotating frequencies and crossings.

Both plots read only computed rows: the Campbell table (:func:`patopt.models.gyroscopic.
campbell_table`) and the engine-order crossings (:func:`patopt.models.gyroscopic.
campbell_crossings`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot", "plot_interference", "fold"]


def fold(engine_order: int, n_blades: int) -> int:
    """The nodal diameter ``0..N/2`` that engine order ``e`` excites (``e mod N`` folded)."""
    r = int(engine_order) % n_blades
    return min(r, n_blades - r)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _mark_crossings(ax, crossings, x_key):
    for excited, style in ((True, "o"), (False, "o")):
        sel = [c for c in crossings if c["excited"] == excited]
        if not sel:
            continue
        ax.plot(
            [c[x_key] for c in sel],
            [c["frequency"] for c in sel],
            style,
            ms=5 if excited else 4,
            mfc="red" if excited else "none",
            mec="red",
            lw=0,
            label="crossing (excited)" if excited else "crossing (other wave)",
        )


def plot(rows, model, engine_orders, path: Path, crossings=()) -> None:
    """Family ``model.family`` against speed, the engine-order lines and the crossings.

    Parameters
    ----------
    rows : list of dict
        Campbell table rows (``omega_rotation``, ``nodal_diameter``, ``family``,
        ``backward``, ``forward``; rad/s).
    model : CyclicModel
    engine_orders : sequence of int
    path : pathlib.Path
    crossings : list of dict, optional
        Crossing rows (``speed``, ``frequency``, ``family``, ``excited``); those of the
        plotted family are marked (filled: the wave the engine order forces).
    """
    plt = _pyplot()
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
    _mark_crossings(ax, [c for c in crossings if c["family"] == model.family], "speed")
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


def plot_interference(rows, model, engine_orders, speed_range, path: Path, crossings=()):
    """The interference (ZZENF / SAFE) diagram: families against nodal diameter.

    Every family's backward (solid) and forward (dashed) frequencies at the top speed
    of the range, against nodal diameter ``0..N/2``; each engine order's excitation
    ``|e| Omega`` over the speed range as a bar at its folded nodal diameter, the
    zig-zag of the engine orders ``0..max |e|`` at the top speed, and the crossings.

    Parameters
    ----------
    rows : list of dict
        Campbell table rows; those at the highest speed are drawn.
    model : CyclicModel
    engine_orders : sequence of int
    speed_range : (float, float)
        Lowest and highest speed, rad/s.
    path : pathlib.Path
    crossings : list of dict, optional
    """
    plt = _pyplot()
    nb = model.n_blades
    top = max(r["omega_rotation"] for r in rows)
    at_top = [r for r in rows if r["omega_rotation"] == top]
    nds = np.arange(nb // 2 + 1)
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    cmap = plt.get_cmap("tab10")
    for fam in sorted({r["family"] for r in at_top}):
        sel = sorted((r for r in at_top if r["family"] == fam), key=lambda r: r["nodal_diameter"])
        colour = cmap(fam % 10)
        ax.plot(nds, [r["backward"] for r in sel], "-", color=colour, lw=1.2, label=f"family {fam}")
        ax.plot(nds, [r["forward"] for r in sel], "--", color=colour, lw=1.0)
    e_max = max([abs(int(e)) for e in engine_orders] + [1])
    orders = np.arange(e_max + 1)
    ax.plot([fold(e, nb) for e in orders], orders * top, "-", color="0.6", lw=0.8)
    low, high = speed_range
    for e in engine_orders:
        x = fold(e, nb)
        ax.plot([x, x], [abs(e) * low, abs(e) * high], "-", color="k", lw=3, alpha=0.35)
        ax.annotate(f"{e}EO", (x, abs(e) * high), fontsize=7, ha="left", va="bottom")
    _mark_crossings(ax, list(crossings), "nodal_diameter")
    ax.set_xlabel("nodal diameter")
    ax.set_ylabel("natural frequency, rotating frame (rad/s)")
    ax.set_title(
        f"Interference diagram at {top:g} rad/s; bars: |e| Omega over {low:g}-{high:g} rad/s"
    )
    ax.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
