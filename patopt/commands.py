"""The built-in commands as jobs (see :mod:`patopt.jobs` for the contract)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import ConfigError
from .jobs import register_command, resolve


def _out(job, out_dir, default_sub=None) -> Path:
    if out_dir is not None:
        return Path(out_dir)
    base = job.config.output_directory
    return base / default_sub if default_sub else base


def _log(progress):
    return lambda message: progress(None, message)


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
    if options.get("deviations"):
        names, d = read_patterns(resolve(base_dir, options["deviations"]), model.n_blades)
    else:
        names, d = ["tuned"], np.zeros((1, model.n_blades))

    def run(job, out_dir, progress, cancel):
        from .io import write_json_atomic
        from .response import forced_response

        res = forced_response(model, d, cfg.engine_orders, band=cfg.band)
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
    parse_pattern(cfg.raw.get("pattern"), cfg.model.n_blades)
    parse_objective(cfg.raw.get("objective"), default_seed=search.seed)
    for key in ("workers", "n_trials"):
        v = options.get(key)
        if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 1):
            raise ConfigError(f"--{key.replace('_', '-')}: must be an integer >= 1, got {v!r}")

    def run(job, out_dir, progress, cancel):
        from .run import run_config

        res = run_config(
            cfg,
            out_dir=out_dir,
            workers=options.get("workers"),
            n_trials=options.get("n_trials"),
            log=_log(progress),
        )
        return res["best"]

    return run


# -- study ----------------------------------------------------------------------------


@register_command("study")
def _study(cfg, options, base_dir):
    from .run import parse_study

    parse_study(cfg.raw.get("study"), cfg.model.n_blades, base_dir, cfg.raw)

    def run(job, out_dir, progress, cancel):
        from .run import study_config

        table = study_config(cfg, out_dir=out_dir, log=_log(progress))
        return {"patterns": table.to_dict("records")}

    return run


# -- pareto ---------------------------------------------------------------------------


@register_command("pareto")
def _pareto(cfg, options, base_dir):
    from .pareto_run import parse_pareto

    parse_pareto(cfg.raw, cfg.model.n_blades)

    def run(job, out_dir, progress, cancel):
        from .pareto_run import run_pareto

        res = run_pareto(
            cfg,
            out_dir=out_dir,
            workers=options.get("workers"),
            scheduler=options.get("scheduler"),
            log=_log(progress),
        )
        return {"front": res["front"].to_dict("records")}

    return run


# -- mc -------------------------------------------------------------------------------


@register_command("mc")
def _mc(cfg, options, base_dir):
    from .mc import parse_mc

    settings = parse_mc(cfg.raw)
    if options.get("scheduler"):
        settings = type(settings)(**{**settings.__dict__, "scheduler": options["scheduler"]})

    def run(job, out_dir, progress, cancel):
        from .mc import run_mc

        out = _out(job, out_dir, "mc")
        res = run_mc(cfg, settings, out, log=_log(progress))
        return {
            "summary": res["summary"].to_dict("records"),
            "reduction": res["reduction"].to_dict("records"),
        }

    return run


from .sequencing import job as _sequence_job  # noqa: E402, F401  (registers "sequence")
