"""``patopt campbell``: tuned forward and backward frequencies against rotation speed.

For a rotating cyclic model (``sector_gyroscopic`` given) it solves, at every rotation
speed and nodal diameter ``n = 0..N/2``, the tuned sector's gyroscopic eigenproblem for
the backward wave (``+n``, the one engine order ``+n`` excites) and the forward wave
(``-n``), in the rotating frame, and writes

- ``campbell.csv``: ``omega_rotation, nodal_diameter, family, backward, forward,
  split_percent`` (frequencies in rad/s; the split relative to the pair's mean);
- ``campbell.png``: the targeted family's frequencies against speed, one colour per
  nodal diameter (backward solid, forward dashed), with the engine-order lines
  ``w = e * Omega`` of ``[excitation] engine_orders`` and the model's own speed.

Options: ``max_speed`` (default 1.5 times the model's speed, or 300 rad/s at rest),
``n_speeds`` (default 31).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import ConfigError
from .jobs import register_command

__all__ = ["campbell_table"]


def campbell_table(model, speeds) -> list[dict]:
    """Tuned backward / forward frequencies of every nodal diameter and family.

    Parameters
    ----------
    model : CyclicModel
        With ``sector_gyroscopic``.
    speeds : array_like, shape (S,)
        Rotation speeds, rad/s.

    Returns
    -------
    list of dict
        One row per (speed, nodal diameter, family): ``omega_rotation``,
        ``nodal_diameter``, ``family``, ``backward``, ``forward`` (rad/s) and
        ``split_percent``.
    """
    from .models.gyroscopic import sector_frequencies

    rows = []
    for omega in np.asarray(speeds, dtype=float):
        for nd in range(model.n_blades // 2 + 1):
            back = sector_frequencies(model, nd, omega)
            fwd = sector_frequencies(model, -nd, omega)
            for fam, (b, f) in enumerate(zip(back, fwd)):
                rows.append(
                    {
                        "omega_rotation": float(omega),
                        "nodal_diameter": nd,
                        "family": fam,
                        "backward": float(b),
                        "forward": float(f),
                        "split_percent": float(200.0 * abs(b - f) / (b + f)),
                    }
                )
    return rows


def _option(options, name, default, kind, minimum):
    value = options.get(name, default)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is int:
        ok = ok and float(value).is_integer()
    if not ok or not np.isfinite(value) or value < minimum:
        raise ConfigError(
            f"campbell {name}: must be {'an integer' if kind is int else 'a number'} "
            f">= {minimum}, got {value!r}"
        )
    return kind(value)


def _plot(rows, model, engine_orders, path: Path) -> None:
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


@register_command("campbell")
def _campbell(cfg, options, base_dir):
    model = cfg.model
    if getattr(model, "sector_gyroscopic", None) is None:
        raise ConfigError(
            f"[model] type: campbell needs a rotating cyclic model (sector_gyroscopic), got "
            f'{type(model).__name__}; use type = "coriolis" or give sector_gyroscopic'
        )
    default_max = 1.5 * model.omega_rotation if model.omega_rotation > 0 else 300.0
    max_speed = _option(options, "max_speed", default_max, float, 0.0)
    n_speeds = _option(options, "n_speeds", 31, int, 2)

    def run(job, out_dir, progress, cancel):
        import csv

        out = Path(out_dir) if out_dir is not None else cfg.output_directory
        out.mkdir(parents=True, exist_ok=True)
        speeds = np.linspace(0.0, max_speed, n_speeds)
        progress(0.0, f"campbell: {n_speeds} speeds x {model.n_blades // 2 + 1} nodal diameters")
        rows = campbell_table(model, speeds)
        with open(out / "campbell.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        _plot(rows, model, cfg.engine_orders, out / "campbell.png")
        progress(1.0, f"wrote {out / 'campbell.csv'} and campbell.png")
        at_speed = campbell_table(model, [model.omega_rotation])
        return {
            "model": type(model).__name__,
            "omega_rotation": model.omega_rotation,
            "speeds": speeds.tolist(),
            "files": ["campbell.csv", "campbell.png"],
            "at_model_speed": [r for r in at_speed if r["family"] == model.family],
            "complete": True,
        }

    return run
