"""``patopt study``: named patterns under the nominal, perturbed and permuted objectives.

The thesis' Tables 6-10 to 6-15; writes ``study.csv`` and ``study.md``.
"""

from __future__ import annotations

import itertools
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd

import objectives as obj_mod
from patopt.config import ConfigError, is_int, is_number
from patopt.config.settings import Rule, check_value, parse_section, setting
from patopt.config.space import (
    check_deviations,
    check_pattern_params,
)
from patopt.io.outputs import OutputSet, config_hash, recover
from patopt.jobs.arrangements import arrangement_spec, resolve_arrangements
from patopt.jobs.common import check_out, guard_memory, log_lines
from patopt.patterns import FAMILIES, make_pattern
from patopt.reports import study as study_report
from patopt.sequencing.search import worst_arrangement

#: Most random draws of ``[study] n``.
MAX_STUDY_DRAWS = 10**6
#: Most patterns one ``[[study.patterns]]`` sweep may expand to.
MAX_STUDY_PATTERNS = 100_000


@dataclass(frozen=True)
class StudySettings:
    """``[study]`` (``patopt study``)."""

    patterns: list = setting(
        kind="list",
        nonempty=True,
        items=Rule("table"),
        allowed="a non-empty list of tables [[study.patterns]] with a family",
    )
    n: int = setting(100, kind="int", ge=1, le=MAX_STUDY_DRAWS)
    range: float = setting(0.005, kind="float", ge=0.0, lt=1.0)
    seed: int = setting(0, kind="int", ge=0)
    permutations: bool = setting(True, kind="bool")
    # the searched worst case over the same box (objectives.WorstCase)
    worst_case: bool = setting(True, kind="bool")
    starts: int = setting(4, kind="int", ge=1)
    budget: int = setting(60, kind="int", ge=0)
    # order evaluations of the worst-rearrangement search per pattern and EO (default 10 N)
    permutation_budget: int = setting(None, kind="int", ge=0, optional=True)


STUDY_KEYS = tuple(f.name for f in fields(StudySettings))


def parse_study(section, n_blades, base=None, raw=None):
    """Validate ``[study]``: ``patterns`` (tables with ``family``, optional ``name``,
    parameters and a ``sweep`` table of lists expanded as a cartesian product), ``n``,
    ``range``, ``seed`` and ``permutations``. Returns ``[(label, deviations), ...]``.

    An ``arrangement`` with ``blades = "file.csv"`` and ``order = "best" | "worst"`` is
    the best or worst arrangement of that blade set (:mod:`patopt.jobs.arrangements`;
    ``base`` resolves the file, ``raw`` gives its ``[sequence]``); its entry holds an
    ``ArrangementSpec`` instead of the deviations until :func:`study_config` resolves it.
    """
    settings = parse_section(StudySettings, section, "study", required="needs patterns")
    out = []
    for i, p in enumerate(settings.patterns):
        where = f"patterns[{i}]"
        family = p.get("family")
        if family is None:
            raise ConfigError("study", where, p, "a table with a family", problem="no family")
        if family == "arrangement" and isinstance(p.get("blades"), str):
            spec = arrangement_spec(p, f"[study] {where}", n_blades, base, raw)
            out.append((p.get("name") or f"arrangement {spec.order}", spec))
            continue
        check_value("study", f"{where}.family", family, Rule(choices=tuple(FAMILIES)))
        p = dict(p)
        p.pop("family")
        name = p.pop("name", None)
        if name is not None:
            check_value("study", f"{where}.name", name, Rule("str", nonempty=True))
        sweep = p.pop("sweep", {})
        check_value(
            "study",
            f"{where}.sweep",
            sweep,
            Rule(
                "table",
                check=lambda v, c: (
                    None if all(isinstance(x, list) and x for x in v.values()) else ""
                ),
                allowed="a table of non-empty lists",
            ),
        )
        keys = list(sweep)
        combos = int(np.prod([len(sweep[k]) for k in keys], dtype=object)) if keys else 1
        if combos > MAX_STUDY_PATTERNS:
            raise ConfigError(
                "study",
                f"{where}.sweep",
                sweep,
                f"at most {MAX_STUDY_PATTERNS:,} combinations (this sweep gives {combos:,})",
            )
        check_pattern_params(family, p, n_blades, "study", prefix=f"{where}.")
        for key in keys:
            for v in sweep[key]:
                check_pattern_params(family, {key: v}, n_blades, "study", f"{where}.sweep.")
        for combo in itertools.product(*[sweep[k] for k in keys]) if keys else [()]:
            params = {**p, **dict(zip(keys, combo))}
            label = name or family
            if combo:
                label += " " + ", ".join(
                    f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                    for k, v in zip(keys, combo)
                )
            try:
                pattern = make_pattern(family, **params)
                d = pattern.deviations(n_blades)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"[study] {where}: {exc}") from None
            check_deviations(d, f"study] {where}", label)
            out.append((label, d))
    return out


def study_config(cfg, out_dir: Path | None = None, log=None, cancel=None) -> pd.DataFrame | None:
    """Evaluate the config's named patterns: nominal, perturbed, % diff, permuted per EO.

    Writes ``study.csv``, ``study.md`` and ``study.manifest.json`` as one set. When
    ``cancel`` is set before the tables are complete, nothing is written and None is
    returned (the old set, if any, stays).
    """

    def cancelled():
        return cancel is not None and cancel.is_set()

    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    section = cfg.raw.get("study")
    names, d = _study_patterns(cfg, section, log)
    n, rng_, seed, starts, budget = _study_numbers(section)
    eos = [int(e) for e in cfg.engine_orders]
    t0 = time.perf_counter()
    nominal = obj_mod.Nominal().evaluate(cfg.model, d, eos, cfg.band).per_eo
    if cancelled():
        return None
    perturbed = obj_mod.Perturbed(n=n, range=rng_, seed=seed).evaluate(cfg.model, d, eos, cfg.band)
    if cancelled():
        return None
    cols = {"pattern": names}
    for k, e in enumerate(eos):
        cols[f"{e}EO perturbed"] = perturbed.per_eo[:, k]
        cols[f"{e}EO nominal"] = nominal[:, k]
        cols[f"{e}EO % diff"] = 100 * (perturbed.per_eo[:, k] / nominal[:, k] - 1)
    if section.get("permutations", True):
        permuted = obj_mod.Permuted(n=n, seed=seed).evaluate(cfg.model, d, eos, cfg.band).per_eo
        if cancelled():
            return None
        for k, e in enumerate(eos):
            cols[f"{e}EO permuted"] = permuted[:, k]
            cols[f"{e}EO permuted % diff"] = 100 * (permuted[:, k] / nominal[:, k] - 1)
    if section.get("worst_case", True):
        wc = obj_mod.WorstCase(range=rng_, starts=min(starts, n), budget=budget, n=n, seed=seed)
        worst = wc.search(cfg.model, d, eos, cfg.band)
        for k, e in enumerate(eos):
            # the sampled worst is the "perturbed" column (same draws)
            cols[f"{e}EO searched worst"] = worst.worst[:, k]
            cols[f"{e}EO searched/sampled"] = worst.worst[:, k] / worst.sampled[:, k]
    if section.get("worst_case", True) and section.get("permutations", True):
        budget_p = section.get("permutation_budget", 10 * cfg.model.n_blades)
        searched = _worst_arrangements(cfg, d, eos, permuted, n, seed, starts, budget_p, cancelled)
        if searched is None:
            return None
        for k, e in enumerate(eos):
            cols[f"{e}EO permuted searched"] = searched[:, k]
            cols[f"{e}EO permuted searched/sampled"] = searched[:, k] / permuted[:, k]
    table = pd.DataFrame(cols)
    out = Path(out_dir) if out_dir is not None else cfg.output_directory
    out.mkdir(parents=True, exist_ok=True)
    recover(out, "study")
    outset = OutputSet(out, "study")
    outset.text("study.csv", table.to_csv(index=False))
    outset.text("study.md", study_report.markdown(table))
    outset.commit(complete=True, config_hash=config_hash(cfg), seed=seed)
    log(
        f"{len(names)} patterns x {len(eos)} EOs, {n} draws each: {time.perf_counter() - t0:.1f} s;"
        f" wrote {out / 'study.csv'} and study.md"
    )
    return table


def _study_patterns(cfg, section, log):
    """The names and (n_patterns, N) deviations of ``[study] patterns``, with blade
    arrangements (best, worst, listed orders of measured blades) resolved."""
    base = cfg.path.parent if cfg.path is not None else None
    pats = parse_study(section, cfg.model.n_blades, base, cfg.raw)
    specs = [p[1] for p in pats if not isinstance(p[1], np.ndarray)]
    if specs:
        resolved = iter(resolve_arrangements(specs, cfg, log))
        pats = [(k, v if isinstance(v, np.ndarray) else next(resolved)) for k, v in pats]
    return [p[0] for p in pats], np.array([p[1] for p in pats])


def _study_numbers(section):
    """``n, range, seed, starts, budget`` of ``[study]``, checked."""
    n = section.get("n", 100)
    rng_ = section.get("range", 0.005)
    seed = section.get("seed", 0)
    if not (is_int(n, 1) and is_number(rng_) and 0 <= rng_ < 1 and is_int(seed, 0)):
        raise ConfigError(
            f"[study]: n must be an integer >= 1, range in [0, 1), seed >= 0; got "
            f"n={n!r}, range={rng_!r}, seed={seed!r}"
        )
    if not isinstance(section.get("worst_case", True), bool):
        raise ConfigError(
            f"[study] worst_case: must be true or false, got {section['worst_case']!r}"
        )
    starts, budget = section.get("starts", 4), section.get("budget", 60)
    if not (is_int(starts, 1) and is_int(budget, 0)):
        raise ConfigError(
            f"[study]: starts must be an integer >= 1 and budget >= 0; got "
            f"starts={starts!r}, budget={budget!r}"
        )
    return n, rng_, seed, starts, budget


def _worst_arrangements(cfg, d, eos, permuted, n, seed, starts, budget, cancelled):
    """(n_patterns, n_eo): the worst rearrangement of each pattern's blades, searched
    from the worst of the same draws as the "permuted" column (sequencing's order
    search); None when cancelled."""
    searched = np.empty((len(d), len(eos)))
    for k, e in enumerate(eos):
        for b in range(len(d)):
            if cancelled():
                return None
            w, _, _ = worst_arrangement(
                cfg.model,
                d[b],
                e,
                n=n,
                seed=seed,
                starts=min(starts, n),
                budget=budget,
                band=cfg.band,
            )
            searched[b, k] = max(w, permuted[b, k])
    return searched


# -- the job -----------------------------------------------------------------------------


def prepare(cfg, options, base_dir):

    patterns = parse_study(cfg.raw.get("study"), cfg.model.n_blades, base_dir, cfg.raw)
    n = cfg.raw["study"].get("n", 100)
    guard_memory(cfg.model, len(patterns) * (n + 1), len(cfg.engine_orders), "[study] n")

    def run(job, out_dir, progress, cancel):

        check_out(job, out_dir)
        table = study_config(cfg, out_dir=out_dir, log=log_lines(progress), cancel=cancel)
        if table is None:
            return {"complete": False, "saved": "nothing (study writes its tables at the end)"}
        return {"patterns": table.to_dict("records"), "complete": True}

    return run
