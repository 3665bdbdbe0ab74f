"""``patopt sensitivity`` and ``patopt tolerance`` as jobs (see :mod:`patopt.jobs`).

``sensitivity``: exact dAF/dd per slot of given patterns (``sensitivity.csv``,
``sensitivity.png``). ``tolerance``: the widest manufacturing tolerance keeping a
pattern's worst case under a target AF, or the ranges of random mistuning that meet it
(``tolerance.json``, ``tolerance.csv``, ``tolerance.png``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import ConfigError, is_int, is_number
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


# -- tolerance ------------------------------------------------------------------------


def _number_option(options, key, default, ok, what):
    value = options.get(key, default)
    if value is None:
        value = default
    if not (is_number(value) and ok(value)):
        raise ConfigError(f"--{key.replace('_', '-')}: must be {what}, got {value!r}")
    return float(value)


def _tolerance_pattern(cfg, options, base_dir):
    """(name, deviations) of the pattern to tolerance, or None for random mistuning."""
    import json

    from .search.space import parse_pattern

    names, d = _patterns(cfg, options, base_dir, required=False)
    if d is not None:
        return names[0], d[0]
    section = cfg.raw.get("pattern")
    if section is None:
        return None
    space = parse_pattern(section, cfg.model.n_blades)
    if not space.search:
        pattern = space.build({})
        return pattern.describe().split(":")[0], pattern.deviations(cfg.model.n_blades)
    best = cfg.output_directory / "best.json"
    if not best.exists():
        raise ConfigError(
            f"[pattern]: family {space.family!r} has searched parameters; fix them all in "
            f"[pattern.fixed], give --deviations, or run `patopt run` first to write {best}"
        )
    data = json.loads(best.read_text())
    if data.get("family") != space.family:
        raise ConfigError(
            f"[pattern] family: {space.family!r}, but {best} holds a {data.get('family')!r} pattern"
        )
    d = np.asarray(data["deviations"], dtype=float)
    if d.shape != (cfg.model.n_blades,):
        raise ConfigError(f"{best}: deviations must hold {cfg.model.n_blades} values")
    return f"best {space.family} pattern of {best}", d


def _worst_settings(cfg):
    """Draws, starts, budget and seed from a worst_case [objective] (or defaults)."""
    from .search.space import parse_objective

    seed = (cfg.raw.get("search") or {}).get("seed", 0)
    section = cfg.raw.get("objective")
    if isinstance(section, dict) and section.get("kind") == "worst_case":
        obj = parse_objective(section, default_seed=seed)
        return obj.n, obj.starts, obj.budget, obj.seed
    return 100, 4, 60, seed if is_int(seed, 0) else 0


def _plot_tolerance(path, res, pattern_name):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    if pattern_name is not None:
        t = 100 * res.ranges
        ax.semilogx(t, res.sampled, "o-", ms=3, label="worst of the draws")
        ax.semilogx(t, res.worst, "s-", ms=3, label="searched worst (monotone)")
        ax.axvline(100 * res.tolerance, color="tab:green", ls=":", label="tolerance")
        ax.set_xlabel("tolerance t (%): |delta| <= t")
        ax.set_ylabel("worst AF (max over EOs)")
        ax.set_title(f"{pattern_name}: widest t = {100 * res.tolerance:.3g} %", fontsize=9)
    else:
        ax.semilogx(100 * res.ranges, res.max_af, "o-", ms=3, label="max of the samples")
        q = 100 * (1 - res.allowed)
        ax.semilogx(100 * res.ranges, res.quantile_af, "s-", ms=3, label=f"{q:g} % quantile")
        for lo, hi in res.intervals:
            ax.axvspan(100 * lo, 100 * hi, color="tab:green", alpha=0.15)
        ax.set_xlabel("random mistuning range A (%)")
        ax.set_ylabel("AF (max over EOs)")
        ax.set_title(f"ranges meeting AF {res.target:g} (shaded)", fontsize=9)
    ax.axhline(res.target, color="k", lw=1, ls="--", label="target")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@register_command("tolerance")
def _tolerance(cfg, options, base_dir):
    if options.get("target") is None:
        raise ConfigError("--target: required (the target AF, e.g. 1.45)")
    target = _number_option(options, "target", None, lambda v: v > 0, "a number > 0 (an AF)")
    max_range = _number_option(
        options, "max_range", 0.4, lambda v: 0 < v < 1, "a fraction in (0, 1), e.g. 0.4"
    )
    allowed = _number_option(
        options, "exceedance", 0.01, lambda v: 0 < v < 1, "a probability in (0, 1)"
    )
    picked = _tolerance_pattern(cfg, options, base_dir)
    model, eos = cfg.model, [int(e) for e in cfg.engine_orders]
    n, starts, budget, seed = _worst_settings(cfg)
    if picked is None:
        if target < 1:
            raise ConfigError(
                f"--target: {target:g} is below 1; random mistuning's AF tends to 1 as the "
                "range goes to 0, and no range can meet it"
            )
        mc = cfg.raw.get("mc") or {}
        n_samples = mc.get("n_samples", 500) if is_int(mc.get("n_samples", 500), 2) else 500
        mc_seed = mc.get("seed", seed) if is_int(mc.get("seed", seed), 0) else seed
    else:
        name, d = picked
        from .response import forced_response

        nominal = float(forced_response(model, d, eos, band=cfg.band).amplification.max())
        if nominal > target:
            raise ConfigError(
                f"--target: {target:g} is below the pattern's own AF {nominal:.4f}; no "
                "tolerance can meet it"
            )

    def run(job, out_dir, progress, cancel):
        import pandas as pd

        from .io import write_json_atomic, write_text_atomic
        from .tolerance import pattern_tolerance, random_tolerance

        out = _out(job, out_dir, "tolerance")
        out.mkdir(parents=True, exist_ok=True)
        if picked is None:
            res = random_tolerance(
                model,
                eos,
                target,
                allowed=allowed,
                n_samples=n_samples,
                seed=mc_seed,
                band=cfg.band,
                progress=lambda i, k: progress(i / k, f"range {i}/{k}"),
            )
            table = pd.DataFrame(
                {
                    "range": res.ranges,
                    "exceedance": res.exceedance,
                    "max_af": res.max_af,
                    "quantile_af": res.quantile_af,
                    "meets": res.meets,
                }
            )
            spans = ", ".join(f"{100 * a:.3g}-{100 * b:.3g} %" for a, b in res.intervals)
            summary = (
                f"random mistuning: ranges with P(AF > {target:g}) <= {allowed:g} "
                f"({n_samples} discs per range): {spans or 'none on the grid'}"
            )
            result = {
                "mode": "random",
                "target": target,
                "exceedance": allowed,
                "n_samples": n_samples,
                "intervals": [list(iv) for iv in res.intervals],
                "table": table.to_dict("records"),
            }
            label = None
        else:
            res = pattern_tolerance(
                model,
                d,
                eos,
                target,
                max_range=max_range,
                n=n,
                starts=starts,
                budget=budget,
                seed=seed,
                band=cfg.band,
                progress=progress,
                cancel=cancel,
            )
            table = pd.DataFrame(
                {
                    "tolerance": res.ranges,
                    "sampled_worst": res.sampled,
                    "searched_worst": res.searched,
                    "worst": res.worst,
                }
            )
            for k, e in enumerate(eos):
                table[f"{e}EO searched"] = res.per_eo[:, k]
            if res.holds_to_max:
                summary = (
                    f"{name}: the worst case stays under AF {target:g} up to the largest "
                    f"tolerance searched, +-{100 * max_range:.3g} % (worst {res.worst[-1]:.4f})"
                )
            else:
                summary = (
                    f"{name}: widest tolerance +-{100 * res.tolerance:.4g} % keeps the worst "
                    f"case under AF {target:g} (nominal {res.nominal:.4f}; exceeded at "
                    f"+-{100 * res.exceeded_at:.4g} %)"
                )
            result = {
                "mode": "pattern",
                "pattern": name,
                "deviations": d.tolist(),
                "target": target,
                "tolerance": res.tolerance,
                "holds_to_max": res.holds_to_max,
                "exceeded_at": res.exceeded_at,
                "max_range": max_range,
                "nominal": res.nominal,
                "draws": n,
                "starts": starts,
                "budget": budget,
                "seed": seed,
                "table": table.to_dict("records"),
            }
            label = name
        write_text_atomic(out / "tolerance.csv", table.to_csv(index=False))
        _plot_tolerance(out / "tolerance.png", res, label)
        result["summary"] = summary
        result["directory"] = str(out)
        result["complete"] = not (cancel is not None and cancel.is_set())
        write_json_atomic(out / "tolerance.json", result)
        progress(1.0, f"wrote {out / 'tolerance.json'}, tolerance.csv and tolerance.png")
        return result

    return run
