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
from .outputs import OutputSet, config_hash, fingerprint, recover
from .patterns import FAMILIES, make_pattern
from .reports import run as run_report
from .response import forced_response, frequency_response
from .search.optuna_run import SAMPLERS, make_storage, run_study, trial_result
from .search.space import check_deviations, check_pattern_params, parse_objective, parse_pattern
from .settings import Rule, check_value, parse_section, setting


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


def envelope_data(model, deviations, engine_orders, band, n_points: int = 1500) -> dict:
    """The response envelope of a pattern and of the tuned disc, for the report's plot.

    Returns
    -------
    dict
        ``frequency`` (P,), and per engine order ``pattern`` and ``tuned`` (P,): the
        largest blade amplitude over the band divided by the tuned peak; ``amplification``
        (E,).
    """
    d = np.asarray(deviations, dtype=float)
    res = forced_response(model, d, engine_orders, band=band)
    tuned = forced_response(model, np.zeros(model.n_blades), engine_orders, band=band)
    lo = min(res.band[0], tuned.band[0])
    hi = max(res.band[1], tuned.band[1])
    w = np.linspace(lo, hi, n_points)
    out = {"frequency": w, "amplification": np.atleast_1d(res.amplification), "orders": {}}
    tp = np.atleast_1d(res.tuned_peak)
    for k, e in enumerate(engine_orders):
        env = frequency_response(model, d, e, w).max(axis=1) / tp[k]
        env_t = frequency_response(model, np.zeros(model.n_blades), e, w).max(axis=1) / tp[k]
        out["orders"][int(e)] = {"pattern": env, "tuned": env_t}
    return out


def trials_table(study) -> pd.DataFrame:
    """One row per finished trial: parameters, value and every objective component."""
    import optuna

    rows = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        rec = trial_result(t)
        row = {"trial": t.number, "value": t.value}
        row.update({f"param_{k}": v for k, v in t.params.items()})
        row["blade_types"] = rec.get("blade_types")
        row["tolerance_range"] = rec.get("tolerance_range")
        for name, val in (rec.get("components") or {}).items():
            if isinstance(val, dict):
                row.update({f"{name}_{e}EO": v for e, v in val.items()})
            else:
                row[name] = val
        row["duration_s"] = t.duration.total_seconds() if t.duration else None
        rows.append(row)
    return pd.DataFrame(rows)


def run_fingerprint(cfg, space_section, objective) -> dict:
    """What a study's trials depend on: model, excitation, pattern space and objective."""
    return fingerprint(
        {
            "[model]": cfg.model,
            "[excitation]": {"engine_orders": list(cfg.engine_orders), "band": cfg.band},
            "[pattern]": space_section,
            "[objective]": objective,
        }
    )


def _best_result(cfg, study, objective, space, search, storage_desc, n_done) -> dict:
    model = cfg.model
    eos = [int(e) for e in cfg.engine_orders]
    best = study.best_trial
    rec = trial_result(best)
    best_d = np.array(rec["deviations"])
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
    return {
        "family": space.family,
        "params": params,
        "description": space.build(best.params).describe(),
        "deviations": best_d.tolist(),
        "blade_types": rec["blade_types"],
        "tolerance_range": rec["tolerance_range"],
        "objective": float(best.value),
        "objective_kind": cfg.raw.get("objective", {}).get("kind", "perturbed"),
        "breakdown": rec["components"],
        "nominal_amplification": {str(e): float(v) for e, v in zip(eos, nominal)},
        "out_of_sample": oos,
        "engine_orders": eos,
        "trial": best.number,
        "n_trials": int(n_done),
        "study_name": search.study_name,
        "storage": storage_desc,
        "seed": search.seed,
    }


def run_config(
    cfg,
    out_dir: Path | None = None,
    workers: int | None = None,
    n_trials: int | None = None,
    log=None,
    cancel=None,
    new: bool = False,
    progress=None,
) -> dict:
    """Run the optimisation a config describes and write its outputs.

    ``progress(fraction, message)``, when given, receives the trial progress lines with
    the finished fraction (the job contract's reporter); otherwise they go to stderr.

    Parameters
    ----------
    cfg : patopt.config.Config
    out_dir : path, optional
    workers, n_trials : int, optional
        Override ``[search]``.
    log : callable(str), optional
    cancel : threading.Event-like, optional
        When set, the workers finish their current trials and the finished ones are
        written (``trials.csv``, ``best.json``; no plots), with ``complete: false`` in
        ``run.manifest.json``.
    new : bool
        Start the study again (delete the stored one of the same name) instead of
        resuming it; without it, resuming a study made with a different model,
        excitation, pattern space or objective is a ConfigError naming them.

    Returns
    -------
    dict
        ``best`` (the best.json content, or None when no trial finished), ``trials``
        (DataFrame), ``plots``, ``seconds``, ``complete`` (bool) and ``saved`` (a line
        saying what was written).
    """
    from .config import ConfigError
    from .search.optuna_run import make_sampler, open_study

    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    raw = cfg.raw
    model = cfg.model
    search = parse_search(raw.get("search"))
    compute = raw.get("compute") if isinstance(raw.get("compute"), dict) else {}
    given = raw.get("search") if isinstance(raw.get("search"), dict) else {}
    if workers is None and "workers" not in given and "workers" in compute:
        workers = compute["workers"]  # [compute] workers, as in mc and pareto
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
        return {
            "best": best,
            "trials": pd.DataFrame(),
            "plots": [],
            "seconds": None,
            "complete": True,
            "saved": f"the polished pattern in {out / 'best.json'}",
        }
    recover(out, "run")
    store, storage_desc, lock = make_storage(search.storage, out)
    eos = [int(e) for e in cfg.engine_orders]
    fp = run_fingerprint(cfg, raw.get("pattern"), objective)
    # a study made with another config is an error before anything is printed or run
    sampler = make_sampler(search.sampler, search.seed, space, search.grid_points)
    open_study(store, search.study_name, sampler, lock, fp, new)
    log(
        f"patopt run: family {space.family}, objective {objective.name}, sampler "
        f"{search.sampler}, {search.n_trials} trials, storage {storage_desc}"
    )
    t0 = time.perf_counter()
    try:
        study, status = run_study(
            progress=progress or True,
            space=space,
            objective=objective,
            model=model,
            engine_orders=eos,
            band=cfg.band,
            storage=search.storage,
            out_dir=out,
            study_name=search.study_name,
            sampler_name=search.sampler,
            seed=search.seed,
            n_trials=search.n_trials,
            timeout=search.timeout,
            workers=search.workers,
            grid_points=search.grid_points,
            resolution=resolution,
            cancel=cancel,
            fingerprint=fp,
        )
    except ConfigError:
        raise
    except BaseException:
        # an interruption loses nothing: finished trials are in the storage, and the
        # table is written from what is there
        try:
            study = open_study(store, search.study_name, sampler, lock)
            _write_run_set(cfg, out, study, objective, space, search, storage_desc, False)
        except BaseException:  # noqa: BLE001 - the original error matters more
            pass
        raise
    elapsed = time.perf_counter() - t0
    complete = status != "cancelled"
    res = _write_run_set(cfg, out, study, objective, space, search, storage_desc, complete)
    best = res["best"]
    if best is not None and complete:
        log(
            f"{len(res['trials'])} trials in the study ({elapsed:.1f} s this run); best "
            f"{best['objective']:.4f} (trial {best['trial']}), out-of-sample "
            f"{best['out_of_sample']['objective']:.4f}; wrote {out}"
        )
    return {**res, "seconds": elapsed}


def _write_run_set(cfg, out, study, objective, space, search, storage_desc, complete) -> dict:
    """trials.csv, best.json (and the plots when complete), then run.manifest.json."""
    eos = [int(e) for e in cfg.engine_orders]
    trials = trials_table(study)
    n_done = len(trials)
    where = f"{n_done}/{search.n_trials} trials finished, kept in {storage_desc}"
    if n_done == 0:
        saved = f"no trial finished ({where}); rerun the same command to continue"
        return {"best": None, "trials": trials, "plots": [], "complete": False, "saved": saved}
    best = _best_result(cfg, study, objective, space, search, storage_desc, n_done)
    outset = OutputSet(out, "run")
    try:
        outset.text("trials.csv", trials.to_csv(index=False))
        outset.json("best.json", best)
        plots = []
        if complete:
            best_d = np.array(best["deviations"])
            envelope = envelope_data(cfg.model, best_d, eos, cfg.band)
            plots = run_report.plots(outset, trials, best_d, envelope)
        outset.commit(
            complete=complete,
            config_hash=config_hash(cfg),
            seed=search.seed,
            study_name=search.study_name,
            storage=storage_desc,
            n_trials=n_done,
            n_trials_wanted=search.n_trials,
        )
    except BaseException:
        outset.discard()
        raise
    saved = f"{where}; wrote trials.csv and best.json"
    if not complete:
        saved += " (run.manifest.json: complete false); rerun the same command to continue"
    return {"best": best, "trials": trials, "plots": plots, "complete": complete, "saved": saved}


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
    # order evaluations of the worst-rearrangement search per pattern and EO (default 10 N)
    permutation_budget: int = setting(None, kind="int", ge=0, optional=True)


STUDY_KEYS = tuple(f.name for f in fields(StudySettings))


def parse_study(section, n_blades, base=None, raw=None):
    """Validate ``[study]``: ``patterns`` (tables with ``family``, optional ``name``,
    parameters and a ``sweep`` table of lists expanded as a cartesian product), ``n``,
    ``range``, ``seed`` and ``permutations``. Returns ``[(label, deviations), ...]``.

    An ``arrangement`` with ``blades = "file.csv"`` and ``order = "best" | "worst"`` is
    the best or worst arrangement of that blade set (:mod:`patopt.sequencing.study`;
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
            from .sequencing.study import arrangement_spec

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
        # the worst rearrangement of each pattern's blades, searched from the worst
        # of the same draws as the "permuted" column (sequencing's order search)
        from .sequencing.search import worst_arrangement

        budget_p = section.get("permutation_budget", 10 * cfg.model.n_blades)
        for k, e in enumerate(eos):
            searched = []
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
                    budget=budget_p,
                    band=cfg.band,
                )
                searched.append(max(w, permuted[b, k]))
            searched = np.array(searched)
            cols[f"{e}EO permuted searched"] = searched
            cols[f"{e}EO permuted searched/sampled"] = searched / permuted[:, k]
    table = pd.DataFrame(cols)
    out = Path(out_dir) if out_dir is not None else cfg.output_directory
    out.mkdir(parents=True, exist_ok=True)
    recover(out, "study")
    outset = OutputSet(out, "study")
    outset.text("study.csv", table.to_csv(index=False))
    md = ["| " + " | ".join(table.columns) + " |", "|---" * len(table.columns) + "|"]
    for _, row in table.iterrows():
        cells = [row["pattern"]] + [
            f"{v:.1f}%" if "diff" in c else f"{v:.3f}" for c, v in row.items() if c != "pattern"
        ]
        md.append("| " + " | ".join(cells) + " |")
    outset.text("study.md", "\n".join(md) + "\n")
    outset.commit(complete=True, config_hash=config_hash(cfg), seed=seed)
    log(
        f"{len(names)} patterns x {len(eos)} EOs, {n} draws each: {time.perf_counter() - t0:.1f} s;"
        f" wrote {out / 'study.csv'} and study.md"
    )
    return table
