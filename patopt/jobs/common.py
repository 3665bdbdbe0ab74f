"""What several jobs share: output directories, progress lines, up-front memory and draw checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from patopt.config import ConfigError
from patopt.engine.checks import check_memory
from patopt.engine.response import _chunk_size
from patopt.io.files import check_output_directory
from patopt.search.runners import check_scheduler
from patopt.stats.montecarlo import random_deviations


def output_dir(job, out_dir, default_sub=None) -> Path:
    if out_dir is not None:
        return Path(out_dir)
    base = job.config.output_directory
    return base / default_sub if default_sub else base


def log_lines(progress):
    return lambda message: progress(None, message)


def check_out(job, out_dir, default_sub=None) -> Path:
    """The output directory, checked writable before any computing."""

    where = "output directory" if out_dir is not None else "[output] directory"
    return check_output_directory(output_dir(job, out_dir, default_sub), where)


def guard_memory(model, n_patterns: int, n_eo: int, name: str, results: int = 0) -> None:
    """Estimate, before any computing, the memory ``n_patterns`` evaluations at once need.

    ``results`` adds the bytes of what the command keeps (e.g. every Monte-Carlo AF).
    """

    n = int(model.n_blades)
    hook = getattr(model, "_bytes_per_pattern", None)
    per = hook() if hook is not None else 6 * 8 * n**2
    n_patterns = int(n_patterns)
    chunk = _chunk_size(n, int(n_eo))  # the engine's chunk (fewer patterns at large N)
    need = (
        min(n_patterns, chunk) * per  # the dense modal problem of one chunk
        + n_patterns * n * (8 + 2 * 8 * n_eo)  # deviations, blade peaks and frequencies
        + int(results)
    )
    check_memory(name, need, f"evaluating {n_patterns:,} patterns of {n} blades at once")


def draws_per_candidate(objective) -> int:
    """Patterns one candidate costs an objective (its random draws; 1 for nominal)."""
    n = getattr(objective, "n", None)
    if n is None:
        base = getattr(objective, "base", None)
        n = getattr(base, "n", 1)
    parts = getattr(objective, "components", None) or getattr(objective, "objectives", None)
    if parts:
        n = max([n] + [draws_per_candidate(o[0] if isinstance(o, tuple) else o) for o in parts])
    return int(n) + 1


def perturbation_range(objective) -> float:
    r = getattr(objective, "range", None)
    if r is None:
        r = getattr(getattr(objective, "base", None), "range", 0.0)
    parts = getattr(objective, "components", None) or getattr(objective, "objectives", None)
    for o in parts or ():
        r = max(r, perturbation_range(o[0] if isinstance(o, tuple) else o))
    return float(r or 0.0)


def check_perturbation(space, objective, n_blades) -> None:
    """A pattern plus its largest perturbation must stay a deviation > -1 (else trial 1
    would fail): checked at the corners of the space, where the extremes are."""

    r = perturbation_range(objective)
    if r <= 0 or not isinstance(getattr(space, "search", None), dict):
        return  # nothing drawn, or a free-form polish (bounded by its own [pattern] bound)
    lowest = 0.0
    for probe in space.corners():
        lowest = min(lowest, float(np.min(space.build(probe).deviations(n_blades))))
    if lowest - r <= -1.0:
        raise ConfigError(
            "objective",
            "range",
            r,
            f"< {1 + lowest:.4g}: the patterns reach {lowest:.4g} and a perturbation of "
            "-range must keep every deviation above -1",
        )


def check_normal_draws(settings, n_blades) -> None:
    """Normal Monte-Carlo draws are unbounded: every range must keep the (seeded, so
    known in advance) draws above -1."""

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


def scheduler_of(cfg, options):
    """The Dask scheduler a command uses (the option wins), probed before any work."""

    if options.get("scheduler"):
        check_scheduler(options["scheduler"], "--scheduler")
        return options["scheduler"]
    compute = cfg.raw.get("compute") or {}
    if compute.get("scheduler"):
        check_scheduler(compute["scheduler"], "[compute] scheduler")
        return compute["scheduler"]
    return None
