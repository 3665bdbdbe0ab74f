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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

import objectives as obj_mod

from .config import ConfigError, is_int, is_number
from .config import section as config_section
from .io import write_json_atomic, write_text_atomic
from .patterns import make_pattern
from .response import forced_response, frequency_response
from .search.optuna_run import SAMPLERS, run_study
from .search.space import parse_objective, parse_pattern

SEARCH_KEYS = {
    "sampler": f"one of {', '.join(SAMPLERS)}",
    "n_trials": "an integer >= 1 (total finished trials; a rerun adds the missing ones)",
    "timeout": "a number of seconds > 0",
    "seed": "an integer >= 0",
    "storage": "an optuna storage URL (sqlite:///..., postgresql+psycopg2://...)",
    "study_name": "a non-empty string",
    "workers": "an integer >= 1",
    "grid_points": "an integer >= 2",
}


@dataclass(frozen=True)
class SearchSettings:
    sampler: str = "tpe"
    n_trials: int = 100
    timeout: float | None = None
    seed: int = 0
    storage: str | None = None
    study_name: str = "patopt"
    workers: int = 1
    grid_points: int = 5


def parse_search(section) -> SearchSettings:
    """Validate ``[search]``."""
    section = config_section({"search": section}, "search", SEARCH_KEYS)
    checks = {
        "sampler": lambda v: v in SAMPLERS,
        "n_trials": lambda v: is_int(v, 1),
        "timeout": lambda v: is_number(v) and v > 0,
        "seed": lambda v: is_int(v, 0),
        "storage": lambda v: isinstance(v, str) and "://" in v,
        "study_name": lambda v: isinstance(v, str) and bool(v),
        "workers": lambda v: is_int(v, 1),
        "grid_points": lambda v: is_int(v, 2),
    }
    for key, ok in checks.items():
        if key in section and not ok(section[key]):
            raise ConfigError(f"[search] {key}: must be {SEARCH_KEYS[key]}, got {section[key]!r}")
    return SearchSettings(**section)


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
    storage = search.storage or f"sqlite:///{(out / 'study.db').resolve()}"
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

STUDY_KEYS = ("patterns", "n", "range", "seed", "permutations")


def parse_study(section, n_blades, base=None, raw=None):
    """Validate ``[study]``: ``patterns`` (tables with ``family``, optional ``name``,
    parameters and a ``sweep`` table of lists expanded as a cartesian product).

    An ``arrangement`` with ``blades = "file.csv"`` and ``order = "best" | "worst"`` is
    the best or worst arrangement of that blade set (:mod:`patopt.sequencing.study`;
    ``base`` resolves the file, ``raw`` gives its ``[sequence]``); its entry holds an
    ``ArrangementSpec`` instead of the deviations until :func:`study_config` resolves it.
    """
    section = config_section({"study": section}, "study", STUDY_KEYS, missing="needs patterns")
    pats = section.get("patterns")
    if not isinstance(pats, list) or not pats:
        raise ConfigError("[study] patterns: must be a non-empty list of tables [[study.patterns]]")
    out = []
    for i, p in enumerate(pats):
        where = f"[study] patterns[{i}]"
        if not isinstance(p, dict) or "family" not in p:
            raise ConfigError(f"{where}: must be a table with a family")
        if p.get("family") == "arrangement" and isinstance(p.get("blades"), str):
            from .sequencing.study import arrangement_spec

            spec = arrangement_spec(p, where, n_blades, base, raw)
            out.append((p.get("name") or f"arrangement {spec.order}", spec))
            continue
        p = dict(p)
        family = p.pop("family")
        name = p.pop("name", None)
        sweep = p.pop("sweep", {})
        if not isinstance(sweep, dict) or not all(
            isinstance(v, list) and v for v in sweep.values()
        ):
            raise ConfigError(f"{where} sweep: must be a table of non-empty lists")
        keys = list(sweep)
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
                raise ConfigError(f"{where}: {exc}") from None
            out.append((label, d))
    return out


def study_config(cfg, out_dir: Path | None = None, log=None) -> pd.DataFrame:
    """Evaluate the config's named patterns: nominal, perturbed, % diff, permuted per EO."""
    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    section = cfg.raw.get("study")
    base = cfg.path.parent if cfg.path is not None else None
    pats = parse_study(section, cfg.model.n_blades, base, cfg.raw)
    specs = [p[1] for p in pats if not isinstance(p[1], np.ndarray)]
    if specs:
        from .sequencing.study import resolve_arrangements

        resolved = iter(resolve_arrangements(specs, cfg, log))
        pats = [(k, v if isinstance(v, np.ndarray) else next(resolved)) for k, v in pats]
    n = section.get("n", 100)
    rng_ = section.get("range", 0.005)
    seed = section.get("seed", 0)
    if not (is_int(n, 1) and is_number(rng_) and 0 <= rng_ < 1 and is_int(seed, 0)):
        raise ConfigError(
            f"[study]: n must be an integer >= 1, range in [0, 1), seed >= 0; got "
            f"n={n!r}, range={rng_!r}, seed={seed!r}"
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
