"""``patopt run`` and ``patopt study``: config-driven pattern optimisation and comparison.

``run``: an optuna study over one pattern family under a robust objective; writes
``trials.csv``, ``best.json`` and plots (``history.png``, ``best_pattern.png``,
``envelope.png``) into ``[output] directory``.

``study``: a list of named patterns under the nominal, perturbed and permuted
objectives (thesis Tables 6-10 to 6-15); writes ``study.csv`` and ``study.md``.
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

from .config import ConfigError, is_int, is_number
from .io import write_json_atomic, write_text_atomic
from .patterns import FAMILIES, make_pattern
from .response import forced_response, frequency_response
from .search.optuna_run import SAMPLERS, run_study
from .search.space import check_deviations, check_pattern_params, parse_objective, parse_pattern
from .settings import Rule, check_value, parse_section, setting
from .storage import sqlite_url


def _storage_check(value, context):
    from .storage import storage_problem

    return storage_problem(value)


@dataclass(frozen=True)
class SearchSettings:
    """``[search]`` (``patopt run``); each field's rule is its validation."""

    sampler: str = setting("tpe", choices=SAMPLERS)
    n_trials: int = setting(
        100,
        kind="int",
        ge=1,
        allowed="an integer >= 1 (total finished trials; a rerun adds the missing ones)",
    )
    timeout: float | None = setting(None, kind="float", gt=0, optional=True)
    seed: int = setting(0, kind="int", ge=0)
    storage: str | None = setting(
        None,
        kind="str",
        optional=True,
        check=_storage_check,
        allowed="an optuna storage URL such as sqlite:////abs/path/study.db (its directory "
        "must exist) or postgresql+psycopg2://user@host/db",
    )
    study_name: str = setting("patopt", kind="str", nonempty=True)
    workers: int = setting(1, kind="int", ge=1)
    grid_points: int = setting(5, kind="int", ge=2)


#: The ``[search]`` keys and what each allows.
SEARCH_KEYS = {f.name: f.metadata["rule"].describe() for f in fields(SearchSettings)}


def parse_search(section) -> SearchSettings:
    """Validate ``[search]``."""
    return parse_section(SearchSettings, section, "search")


def _plots_run(out: Path, model, eos, band, trials: pd.DataFrame, best_d: np.ndarray) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    ax.plot(trials["trial"], trials["value"], ".", alpha=0.6, label="trial")
    ax.plot(trials["trial"], trials["value"].cummin(), "-", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.set_title("Optimisation history")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "history.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    ax.bar(np.arange(best_d.size), 100 * best_d, color="tab:blue")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("slot")
    ax.set_ylabel("frequency deviation (%)")
    ax.set_title("Best pattern by slot")
    fig.tight_layout()
    fig.savefig(out / "best_pattern.png", dpi=120)
    plt.close(fig)

    res = forced_response(model, best_d, eos, band=band)
    tuned = forced_response(model, np.zeros(model.n_blades), eos, band=band)
    lo = min(res.band[0], tuned.band[0])
    hi = max(res.band[1], tuned.band[1])
    w = np.linspace(lo, hi, 1500)
    fig, axes = plt.subplots(1, len(eos), figsize=(4.5 * len(eos), 3.5), squeeze=False, sharey=True)
    for k, e in enumerate(eos):
        ax = axes[0, k]
        env = frequency_response(model, best_d, e, w).max(axis=1) / res.tuned_peak[k]
        env_t = frequency_response(model, np.zeros(model.n_blades), e, w).max(axis=1)
        ax.plot(w, env, label=f"best pattern (AF {res.amplification[k]:.3f})")
        ax.plot(w, env_t / res.tuned_peak[k], "k--", lw=1, label="tuned")
        ax.set_title(f"{e}EO")
        ax.set_xlabel("frequency")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("max blade amplitude / tuned peak")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "envelope.png", dpi=120)
    plt.close(fig)
    return ["history.png", "best_pattern.png", "envelope.png"]


def trials_table(study) -> pd.DataFrame:
    """One row per finished trial: parameters, value and every objective component."""
    import optuna

    rows = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        row = {"trial": t.number, "value": t.value}
        row.update({f"param_{k}": v for k, v in t.params.items()})
        row["blade_types"] = t.user_attrs.get("blade_types")
        row["tolerance_range"] = t.user_attrs.get("tolerance_range")
        for name, val in t.user_attrs.get("components", {}).items():
            if isinstance(val, dict):
                row.update({f"{name}_{e}EO": v for e, v in val.items()})
            else:
                row[name] = val
        row["duration_s"] = t.duration.total_seconds() if t.duration else None
        rows.append(row)
    return pd.DataFrame(rows)


def run_config(
    cfg,
    out_dir: Path | None = None,
    workers: int | None = None,
    n_trials: int | None = None,
    log=None,
) -> dict:
    """Run the optimisation a config describes and write its outputs."""
    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    raw = cfg.raw
    model = cfg.model
    search = parse_search(raw.get("search"))
    if workers is not None:
        search = SearchSettings(**{**search.__dict__, "workers": workers})
    if n_trials is not None:
        search = SearchSettings(**{**search.__dict__, "n_trials": n_trials})
    space = parse_pattern(raw.get("pattern"), model.n_blades)
    objective = parse_objective(raw.get("objective"), default_seed=search.seed)
    resolution = raw.get("pattern", {}).get("resolution", 1e-4)
    out = Path(out_dir) if out_dir is not None else cfg.output_directory
    out.mkdir(parents=True, exist_ok=True)
    if space.family == "free":  # all N deviations polished from a start pattern
        from .search.polish import polish_config

        best = polish_config(cfg, space, objective, out, log)
        return {"best": best, "trials": pd.DataFrame(), "plots": [], "seconds": None}
    storage = search.storage or sqlite_url(out / "study.db")
    eos = [int(e) for e in cfg.engine_orders]
    log(
        f"patopt run: family {space.family}, objective {objective.name}, sampler "
        f"{search.sampler}, {search.n_trials} trials, storage {storage}"
    )
    t0 = time.perf_counter()
    study = None
    try:
        study = run_study(
            space=space,
            objective=objective,
            model=model,
            engine_orders=eos,
            band=cfg.band,
            storage=storage,
            study_name=search.study_name,
            sampler_name=search.sampler,
            seed=search.seed,
            n_trials=search.n_trials,
            timeout=search.timeout,
            workers=search.workers,
            grid_points=search.grid_points,
            resolution=resolution,
        )
    finally:
        # an interruption loses nothing: finished trials are in the storage, and the
        # tables are written from what is there
        if study is None:
            from .search.optuna_run import make_sampler, open_study

            study = open_study(
                storage, search.study_name, make_sampler(search.sampler, search.seed, space)
            )
        trials = trials_table(study)
        if len(trials):
            write_text_atomic(out / "trials.csv", trials.to_csv(index=False))
    elapsed = time.perf_counter() - t0
    best = study.best_trial
    best_d = np.array(best.user_attrs["deviations"])
    nominal = obj_mod.Nominal().evaluate(model, best_d, eos, cfg.band).per_eo[0]
    fresh = objective.fresh().evaluate(model, best_d, eos, cfg.band)
    oos = {
        "objective": float(fresh.value[0]),
        "in_sample": float(best.value),
        "change_pct": 100 * (float(fresh.value[0]) / float(best.value) - 1),
    }
    if fresh.per_eo is not None:
        oos["per_eo"] = {str(e): float(v) for e, v in zip(eos, fresh.per_eo[0])}
    params = {**space.fixed, **best.params}
    result = {
        "family": space.family,
        "params": params,
        "description": space.build(best.params).describe(),
        "deviations": best_d.tolist(),
        "blade_types": best.user_attrs["blade_types"],
        "tolerance_range": best.user_attrs["tolerance_range"],
        "objective": float(best.value),
        "objective_kind": raw.get("objective", {}).get("kind", "perturbed"),
        "breakdown": best.user_attrs["components"],
        "nominal_amplification": {str(e): float(v) for e, v in zip(eos, nominal)},
        "out_of_sample": oos,
        "engine_orders": eos,
        "trial": best.number,
        "n_trials": int(len(trials)),
        "study_name": search.study_name,
        "storage": storage,
        "seed": search.seed,
    }
    write_json_atomic(out / "best.json", result)
    plots = _plots_run(out, model, eos, cfg.band, trials, best_d)
    log(
        f"{len(trials)} trials in the study ({elapsed:.1f} s this run); best {best.value:.4f} "
        f"(trial {best.number}), out-of-sample {oos['objective']:.4f}; wrote {out}"
    )
    return {"best": result, "trials": trials, "plots": plots, "seconds": elapsed}


# -- patopt study ---------------------------------------------------------------------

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


STUDY_KEYS = tuple(f.name for f in fields(StudySettings))


def parse_study(section, n_blades):
    """Validate ``[study]``: ``patterns`` (tables with ``family``, optional ``name``,
    parameters and a ``sweep`` table of lists expanded as a cartesian product), ``n``,
    ``range``, ``seed`` and ``permutations``. Returns ``[(label, deviations), ...]``."""
    settings = parse_section(StudySettings, section, "study", required="needs patterns")
    out = []
    for i, p in enumerate(settings.patterns):
        where = f"patterns[{i}]"
        family = p.get("family")
        if family is None:
            raise ConfigError("study", where, p, "a table with a family", problem="no family")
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


def study_config(cfg, out_dir: Path | None = None, log=None) -> pd.DataFrame:
    """Evaluate the config's named patterns: nominal, perturbed, % diff, permuted per EO."""
    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    section = cfg.raw.get("study")
    pats = parse_study(section, cfg.model.n_blades)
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
    eos = [int(e) for e in cfg.engine_orders]
    names = [p[0] for p in pats]
    d = np.array([p[1] for p in pats])
    t0 = time.perf_counter()
    nominal = obj_mod.Nominal().evaluate(cfg.model, d, eos, cfg.band).per_eo
    perturbed = obj_mod.Perturbed(n=n, range=rng_, seed=seed).evaluate(cfg.model, d, eos, cfg.band)
    cols = {"pattern": names}
    for k, e in enumerate(eos):
        cols[f"{e}EO perturbed"] = perturbed.per_eo[:, k]
        cols[f"{e}EO nominal"] = nominal[:, k]
        cols[f"{e}EO % diff"] = 100 * (perturbed.per_eo[:, k] / nominal[:, k] - 1)
    if section.get("permutations", True):
        permuted = obj_mod.Permuted(n=n, seed=seed).evaluate(cfg.model, d, eos, cfg.band).per_eo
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
    table = pd.DataFrame(cols)
    out = Path(out_dir) if out_dir is not None else cfg.output_directory
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "study.csv", table.to_csv(index=False))
    md = ["| " + " | ".join(table.columns) + " |", "|---" * len(table.columns) + "|"]
    for _, row in table.iterrows():
        cells = [row["pattern"]] + [
            f"{v:.1f}%" if "diff" in c else f"{v:.3f}" for c, v in row.items() if c != "pattern"
        ]
        md.append("| " + " | ".join(cells) + " |")
    write_text_atomic(out / "study.md", "\n".join(md) + "\n")
    log(
        f"{len(names)} patterns x {len(eos)} EOs, {n} draws each: {time.perf_counter() - t0:.1f} s;"
        f" wrote {out / 'study.csv'} and study.md"
    )
    return table
