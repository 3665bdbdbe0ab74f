"""The built-in commands as jobs (see :mod:`patopt.jobs` for the contract)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .jobs import register_command, resolve


def _out(job, out_dir, default_sub=None) -> Path:
    if out_dir is not None:
        return Path(out_dir)
    base = job.config.output_directory
    return base / default_sub if default_sub else base


def _log(progress):
    return lambda message: progress(None, message)


def _check_out(job, out_dir, default_sub=None) -> Path:
    """The output directory, checked writable before any computing."""
    from .io import check_output_directory

    where = "output directory" if out_dir is not None else "[output] directory"
    return check_output_directory(_out(job, out_dir, default_sub), where)


#: Patterns per engine call (the engine's chunk; see patopt.response.CHUNK).
_ENGINE_CHUNK = 512


def _guard(model, n_patterns: int, n_eo: int, name: str, results: int = 0) -> None:
    """Estimate, before any computing, the memory ``n_patterns`` evaluations at once need.

    ``results`` adds the bytes of what the command keeps (e.g. every Monte-Carlo AF).
    """
    from ._validation import check_memory

    n = int(model.n_blades)
    hook = getattr(model, "_bytes_per_pattern", None)
    per = hook() if hook is not None else 6 * 8 * n**2
    n_patterns = int(n_patterns)
    need = (
        min(n_patterns, _ENGINE_CHUNK) * per  # the dense modal problem of one chunk
        + n_patterns * n * (8 + 2 * 8 * n_eo)  # deviations, blade peaks and frequencies
        + int(results)
    )
    check_memory(name, need, f"evaluating {n_patterns:,} patterns of {n} blades at once")


def _draws(objective) -> int:
    """Patterns one candidate costs an objective (its random draws; 1 for nominal)."""
    n = getattr(objective, "n", None)
    if n is None:
        base = getattr(objective, "base", None)
        n = getattr(base, "n", 1)
    parts = getattr(objective, "components", None) or getattr(objective, "objectives", None)
    if parts:
        n = max([n] + [_draws(o[0] if isinstance(o, tuple) else o) for o in parts])
    return int(n) + 1


def _perturbation_range(objective) -> float:
    r = getattr(objective, "range", None)
    if r is None:
        r = getattr(getattr(objective, "base", None), "range", 0.0)
    parts = getattr(objective, "components", None) or getattr(objective, "objectives", None)
    for o in parts or ():
        r = max(r, _perturbation_range(o[0] if isinstance(o, tuple) else o))
    return float(r or 0.0)


def _check_perturbation(space, objective, n_blades) -> None:
    """A pattern plus its largest perturbation must stay a deviation > -1 (else trial 1
    would fail): checked at the corners of the space, where the extremes are."""
    from .config import ConfigError

    r = _perturbation_range(objective)
    if r <= 0 or not isinstance(getattr(space, "search", None), dict):
        return  # nothing drawn, or a free-form polish (bounded by its own [pattern] bound)
    lowest = 0.0
    for end in (0, 1):
        probe = {
            k: (
                p.choices[end * (len(p.choices) - 1)]
                if p.kind == "choice"
                else (p.low, p.high)[end]
            )
            for k, p in space.search.items()
        }
        lowest = min(lowest, float(np.min(space.build(probe).deviations(n_blades))))
    if lowest - r <= -1.0:
        raise ConfigError(
            "objective",
            "range",
            r,
            f"< {1 + lowest:.4g}: the patterns reach {lowest:.4g} and a perturbation of "
            "-range must keep every deviation above -1",
        )


def _check_normal_draws(settings, n_blades) -> None:
    """Normal Monte-Carlo draws are unbounded: every range must keep the (seeded, so
    known in advance) draws above -1."""
    from .config import ConfigError
    from .stats.montecarlo import random_deviations

    if settings.distribution != "normal":
        return
    low = float(random_deviations(settings.n_samples, n_blades, 1.0, settings.seed, "normal").min())
    for r in settings.ranges:
        if r * low <= -1.0:
            raise ConfigError(
                "mc",
                "ranges",
                r,
                f"ranges < {-1 / low:.4g} with distribution = 'normal' and seed "
                f"{settings.seed} (its lowest draw is {low:.3g} x range, a deviation <= -1)",
            )


def _scheduler(cfg, options):
    """The Dask scheduler a command uses (the option wins), probed before any work."""
    from .runners import check_scheduler

    if options.get("scheduler"):
        check_scheduler(options["scheduler"], "--scheduler")
        return options["scheduler"]
    compute = cfg.raw.get("compute") or {}
    if compute.get("scheduler"):
        check_scheduler(compute["scheduler"], "[compute] scheduler")
        return compute["scheduler"]
    return None


# -- evaluate -------------------------------------------------------------------------


def evaluate_result(cfg, names, d, res) -> dict:
    """The ``evaluate`` result: what ``patopt evaluate --json`` writes."""
    model = cfg.model
    eos = [int(e) for e in cfg.engine_orders]
    return {
        "config": str(cfg.path) if cfg.path is not None else None,
        "model": type(model).__name__,
        "n_blades": model.n_blades,
        "engine_orders": eos,
        "tuned_peak": {str(e): float(v) for e, v in zip(eos, res.tuned_peak)},
        "tuned_peak_frequency": {str(e): float(v) for e, v in zip(eos, res.tuned_peak_frequency)},
        "patterns": [
            {
                "name": names[b],
                "deviations": d[b].tolist(),
                "amplification": {
                    str(e): float(res.amplification[b, i]) for i, e in enumerate(eos)
                },
                "peak_frequency": {
                    str(e): float(res.peak_frequency[b, i]) for i, e in enumerate(eos)
                },
                "blade_peaks": {
                    str(e): res.blade_peaks[b, :, i].tolist() for i, e in enumerate(eos)
                },
                "band": res.band[b].tolist(),
            }
            for b in range(len(names))
        ],
    }


@register_command("evaluate")
def _evaluate(cfg, options, base_dir):
    from .io import read_patterns

    model = cfg.model
    from ._validation import as_deviations

    if options.get("deviations"):
        names, d = read_patterns(resolve(base_dir, options["deviations"]), model.n_blades)
    else:
        names, d = ["tuned"], np.zeros((1, model.n_blades))
    as_deviations(d, model.n_blades)  # finite, in (-1, MAX_DEVIATION]: fails before any work
    _guard(model, len(d), len(cfg.engine_orders), "--deviations")

    def run(job, out_dir, progress, cancel):
        from ._validation import check_finite_result
        from .io import write_json_atomic
        from .response import forced_response

        if out_dir is not None:
            _check_out(job, out_dir)
        res = forced_response(model, d, cfg.engine_orders, band=cfg.band)
        check_finite_result("response", res.blade_peaks, names)
        result = evaluate_result(cfg, names, d, res)
        if out_dir is not None:
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            write_json_atomic(out / "evaluate.json", result)
        return result

    return run


# -- run ------------------------------------------------------------------------------


@register_command("run")
def _run(cfg, options, base_dir):
    from .run import parse_search
    from .search.space import parse_objective, parse_pattern

    search = parse_search(cfg.raw.get("search"))
    space = parse_pattern(cfg.raw.get("pattern"), cfg.model.n_blades)
    objective = parse_objective(cfg.raw.get("objective"), default_seed=search.seed)
    _guard(cfg.model, _draws(objective), len(cfg.engine_orders), "[objective] n")
    _check_perturbation(space, objective, cfg.model.n_blades)

    def run(job, out_dir, progress, cancel):
        from .run import run_config

        _check_out(job, out_dir)

        res = run_config(
            cfg,
            out_dir=out_dir,
            workers=options.get("workers"),
            n_trials=options.get("n_trials"),
            log=_log(progress),
            progress=progress,
            cancel=cancel,
            new=bool(options.get("new")),
        )
        return {**(res["best"] or {}), "complete": res["complete"], "saved": res["saved"]}

    return run


# -- study ----------------------------------------------------------------------------


@register_command("study")
def _study(cfg, options, base_dir):
    from .run import parse_study

    patterns = parse_study(cfg.raw.get("study"), cfg.model.n_blades, base_dir, cfg.raw)
    n = cfg.raw["study"].get("n", 100)
    _guard(cfg.model, len(patterns) * (n + 1), len(cfg.engine_orders), "[study] n")

    def run(job, out_dir, progress, cancel):
        from .run import study_config

        _check_out(job, out_dir)
        table = study_config(cfg, out_dir=out_dir, log=_log(progress), cancel=cancel)
        if table is None:
            return {"complete": False, "saved": "nothing (study writes its tables at the end)"}
        return {"patterns": table.to_dict("records"), "complete": True}

    return run


# -- pareto ---------------------------------------------------------------------------


@register_command("pareto")
def _pareto(cfg, options, base_dir):
    from .pareto_run import parse_pareto
    from .search.space import parse_objective

    kw = parse_pareto(cfg.raw, cfg.model.n_blades)
    objective = parse_objective(cfg.raw.get("objective"), default_seed=kw["seed"])
    _scheduler(cfg, options)
    pop = kw.get("pop_size", 40)
    _guard(cfg.model, pop * _draws(objective), len(cfg.engine_orders), "[pareto] pop_size")

    def run(job, out_dir, progress, cancel):
        from .pareto_run import run_pareto

        _check_out(job, out_dir)

        res = run_pareto(
            cfg,
            out_dir=out_dir,
            workers=options.get("workers"),
            scheduler=options.get("scheduler"),
            log=_log(progress),
            cancel=cancel,
            new=bool(options.get("new")),
            checkpoints=job.checkpoints,
        )
        return {
            "front": res["front"].to_dict("records"),
            "complete": res["complete"],
            "saved": res["saved"],
        }

    return run


# -- mc -------------------------------------------------------------------------------


@register_command("mc")
def _mc(cfg, options, base_dir):
    from .mc import parse_mc

    settings = parse_mc(cfg.raw)
    _scheduler(cfg, options)
    for key in ("scheduler", "workers"):
        if options.get(key) is not None:
            settings = type(settings)(**{**settings.__dict__, key: options[key]})
    n_values = len(settings.ranges) * len(cfg.engine_orders) * settings.n_samples
    _guard(
        cfg.model,
        min(settings.batch_size, settings.n_samples),
        len(cfg.engine_orders),
        "[mc] n_samples",
        results=4 * 8 * n_values * (cfg.model.n_blades + 3),  # AFs, tables and their copies
    )
    _check_normal_draws(settings, cfg.model.n_blades)
    variants = {"with": cfg}
    from .config import ConfigError

    if settings.coriolis != "with":
        if not getattr(cfg.model, "omega_rotation", 0):
            raise ConfigError(
                "mc", "coriolis", settings.coriolis, '"with" (the model does not rotate)'
            )
        import dataclasses

        still = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, omega_rotation=0.0))
        variants = (
            {"without": still}
            if settings.coriolis == "without"
            else {"with": cfg, "without": still}
        )

    def run(job, out_dir, progress, cancel):
        from .mc import run_mc

        out = _check_out(job, out_dir, "mc")
        new = bool(options.get("new"))
        if len(variants) == 1:
            (config,) = variants.values()
            res = run_mc(
                config,
                settings,
                out,
                log=_log(progress),
                cancel=cancel,
                new=new,
                checkpoints=job.checkpoints,
            )
            return {
                "summary": res["summary"].to_dict("records"),
                "reduction": res["reduction"].to_dict("records"),
                "complete": res["complete"],
                "saved": res["saved"],
            }
        return _mc_both(variants, settings, out, progress, cancel, new, job.checkpoints)

    return run


def _mc_both(variants, settings, out, progress, cancel, new, checkpoints=None) -> dict:
    """``[mc] coriolis = "both"``: the study with and without Coriolis forces (same draws),
    in ``with_coriolis/`` and ``without_coriolis/``, and ``coriolis_comparison.csv``."""
    from .io import write_text_atomic
    from .mc import run_mc

    results = {}
    for name, config in variants.items():
        progress(None, f"patopt mc: {name} Coriolis forces")
        res = run_mc(
            config,
            settings,
            out / f"{name}_coriolis",
            log=_log(progress),
            cancel=cancel,
            new=new,
            checkpoints=checkpoints,
            checkpoint_name=f"mc.{name}_coriolis",
        )
        results[name] = res
        if not res["complete"]:
            return {"complete": False, "saved": res["saved"], "variants": list(results)}
    keys = ["range", "engine_order"]
    w = results["with"]["summary"][keys + ["max", "mean"]]
    wo = results["without"]["summary"][keys + ["max", "mean"]]
    table = w.merge(wo, on=keys, suffixes=("_with", "_without"))
    table["max_ratio"] = table["max_with"] / table["max_without"]
    write_text_atomic(out / "coriolis_comparison.csv", table.to_csv(index=False))
    progress(None, f"wrote {out / 'coriolis_comparison.csv'}")
    return {
        "comparison": table.to_dict("records"),
        "summary_with": results["with"]["summary"].to_dict("records"),
        "summary_without": results["without"]["summary"].to_dict("records"),
        "complete": True,
        "saved": f"both studies and {out / 'coriolis_comparison.csv'}",
        "summary": results["with"]["summary"].to_dict("records"),
        "reduction": results["with"]["reduction"].to_dict("records"),
    }


from . import campbell, robust_jobs  # noqa: E402, F401  (campbell; sensitivity, tolerance)
from .sequencing import job as _sequence_job  # noqa: E402, F401  (registers "sequence")
