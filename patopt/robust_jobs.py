"""``patopt sensitivity`` and ``patopt tolerance`` as jobs (see :mod:`patopt.jobs`).

``sensitivity``: exact dAF/dd per slot of given patterns (``sensitivity.csv``,
``sensitivity.png``). ``tolerance``: the widest manufacturing tolerance keeping a
pattern's worst case under a target AF, or the ranges of random mistuning that meet it
(``tolerance.json``, ``tolerance.csv``, ``tolerance.png``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .jobs import register_command, resolve


def _out(job, out_dir, sub):
    return Path(out_dir) if out_dir is not None else job.config.output_directory / sub


def _patterns(cfg, options, base_dir, required=True):
    from .io import read_patterns

    n = cfg.model.n_blades
    if options.get("deviations"):
        return read_patterns(resolve(base_dir, options["deviations"]), n)
    if not required:
        return None, None
    return ["tuned"], np.zeros((1, n))


# -- sensitivity ----------------------------------------------------------------------


def _plot_sensitivity(path, names, d, grad, eos):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = min(len(names), 6)
    fig, axes = plt.subplots(
        rows, len(eos), figsize=(4.2 * len(eos), 2.6 * rows), squeeze=False, sharex=True
    )
    slots = np.arange(d.shape[1])
    for b in range(rows):
        for k, e in enumerate(eos):
            ax = axes[b, k]
            g = grad[b, :, k]
            ax.bar(slots, g / 100.0, color=np.where(g >= 0, "tab:red", "tab:blue"))
            ax.axhline(0, color="k", lw=0.8)
            ax.set_title(f"{names[b]}, {e}EO", fontsize=9)
            ax.grid(alpha=0.3)
        axes[b, 0].set_ylabel("dAF / d(deviation %)")
    for ax in axes[-1]:
        ax.set_xlabel("slot")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@register_command("sensitivity")
def _sensitivity(cfg, options, base_dir):
    names, d = _patterns(cfg, options, base_dir)

    def run(job, out_dir, progress, cancel):
        import pandas as pd

        from .io import write_text_atomic
        from .sensitivities import sensitivity

        eos = [int(e) for e in cfg.engine_orders]
        progress(0.0, f"patopt sensitivity: {len(names)} patterns x {len(eos)} EOs")
        sens = sensitivity(cfg.model, d, eos, band=cfg.band)
        out = _out(job, out_dir, "sensitivity")
        out.mkdir(parents=True, exist_ok=True)
        rows = []
        for b, name in enumerate(names):
            for k, e in enumerate(eos):
                for j in range(d.shape[1]):
                    rows.append(
                        {
                            "pattern": name,
                            "engine_order": e,
                            "slot": j,
                            "deviation": d[b, j],
                            "dAF_dd": sens.gradient[b, j, k],
                            "amplification": sens.amplification[b, k],
                            "peak_blade": int(sens.peak_blade[b, k]),
                            "tied": bool(sens.tied[b, k]),
                        }
                    )
        write_text_atomic(out / "sensitivity.csv", pd.DataFrame(rows).to_csv(index=False))
        _plot_sensitivity(out / "sensitivity.png", names, d, sens.gradient, eos)
        progress(1.0, f"wrote {out / 'sensitivity.csv'} and sensitivity.png")
        return {
            "engine_orders": eos,
            "directory": str(out),
            "patterns": [
                {
                    "name": name,
                    "deviations": d[b].tolist(),
                    "per_eo": {
                        str(e): {
                            "amplification": float(sens.amplification[b, k]),
                            "peak_blade": int(sens.peak_blade[b, k]),
                            "peak_frequency": float(sens.peak_frequency[b, k]),
                            "tied": bool(sens.tied[b, k]),
                            "at_band_edge": bool(sens.at_band_edge[b, k]),
                            "gradient": sens.gradient[b, :, k].tolist(),
                        }
                        for k, e in enumerate(eos)
                    },
                }
                for b, name in enumerate(names)
            ],
        }

    return run
