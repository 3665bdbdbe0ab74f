"""``patopt run``: an optuna study over one pattern family under a robust objective.

Writes ``trials.csv``, ``best.json`` and plots (``history.png``, ``best_pattern.png``,
``envelope.png``) into ``[output] directory``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import optuna
import pandas as pd

import objectives as obj_mod
from patopt.config import ConfigError
from patopt.config.settings import parse_section, setting
from patopt.config.space import FreeSpace, parse_objective, parse_pattern
from patopt.config.storage import storage_problem
from patopt.engine.response import forced_response, frequency_response
from patopt.io.files import write_json_atomic
from patopt.io.outputs import OutputSet, config_hash, fingerprint, recover
from patopt.jobs.common import (
    check_out,
    check_perturbation,
    draws_per_candidate,
    guard_memory,
    log_lines,
)
from patopt.patterns import count_blade_types
from patopt.reports import run as run_report
from patopt.search.optuna_run import (
    SAMPLERS,
    make_sampler,
    make_storage,
    open_study,
    run_study,
    trial_result,
)
from patopt.search.polish import polish_free


def _storage_check(value, context):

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


def _search_settings(raw, workers, n_trials) -> SearchSettings:
    """``[search]`` with the command line's overrides and ``[compute] workers``."""
    search = parse_search(raw.get("search"))
    compute = raw.get("compute") if isinstance(raw.get("compute"), dict) else {}
    given = raw.get("search") if isinstance(raw.get("search"), dict) else {}
    if workers is None and "workers" not in given and "workers" in compute:
        workers = compute["workers"]  # [compute] workers, as in mc and pareto
    if workers is not None:
        search = SearchSettings(**{**search.__dict__, "workers": workers})
    if n_trials is not None:
        search = SearchSettings(**{**search.__dict__, "n_trials": n_trials})
    return search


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

    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    raw = cfg.raw
    model = cfg.model
    search = _search_settings(raw, workers, n_trials)
    space = parse_pattern(raw.get("pattern"), model.n_blades)
    objective = parse_objective(raw.get("objective"), default_seed=search.seed)
    resolution = raw.get("pattern", {}).get("resolution", 1e-4)
    out = Path(out_dir) if out_dir is not None else cfg.output_directory
    out.mkdir(parents=True, exist_ok=True)
    if space.family == "free":  # all N deviations polished from a start pattern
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


def polish_config(cfg, space: FreeSpace, objective, out, log) -> dict:
    """``patopt run`` for family "free": polish, score, write best.json and a plot."""

    model, eos = cfg.model, [int(e) for e in cfg.engine_orders]
    n = model.n_blades
    if isinstance(objective, obj_mod.Nominal):
        pert = np.zeros((1, n))
    elif isinstance(objective, (obj_mod.Perturbed, obj_mod.WorstCase)):
        pert = np.vstack([np.zeros((1, n)), objective.draws(n)[: space.draws]])
    else:
        raise ConfigError(
            "[objective] kind: family 'free' polishes the nominal, perturbed or worst_case "
            f"objective, got {objective.name!r}"
        )
    d0 = space.start.deviations(n)
    log(
        f"patopt run: free polish of {space.start.describe().split(':')[0]} within "
        f"+-{space.bound:g}, smooth max over {len(pert)} perturbation(s) x {len(eos)} EOs"
    )
    res = polish_free(
        model,
        d0,
        eos,
        space.bound,
        perturbations=pert,
        maxiter=space.maxiter,
        keep_types=space.keep_types,
        band=cfg.band,
    )
    before = objective.evaluate(model, d0, eos, cfg.band)
    after = objective.evaluate(model, res.deviations, eos, cfg.band)
    fresh = objective.fresh().evaluate(model, res.deviations, eos, cfg.band)
    nominal = forced_response(model, res.deviations, eos, band=cfg.band).amplification
    result = {
        "family": "free",
        "start": space.start.describe(),
        "description": f"free polish (|d| <= {space.bound:g}) of {space.start.describe()}",
        "bound": space.bound,
        "deviations": res.deviations.tolist(),
        "blade_types": count_blade_types(res.deviations, 1e-4),
        "objective": float(after.value[0]),
        "start_objective": float(before.value[0]),
        "gain_pct": 100 * (1 - float(after.value[0]) / float(before.value[0])),
        "smooth_max_objective": {"start": res.start_value, "polished": res.value},
        "nominal_amplification": {str(e): float(v) for e, v in zip(eos, nominal)},
        "out_of_sample": {"objective": float(fresh.value[0])},
        "evaluations": res.evaluations,
        "engine_orders": eos,
    }
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "best.json", result)
    log(
        f"free polish: objective {result['start_objective']:.4f} -> {result['objective']:.4f}"
        f" ({result['gain_pct']:.1f} % lower; out-of-sample {fresh.value[0]:.4f}); wrote {out}"
    )
    return result


# -- the job -----------------------------------------------------------------------------


def prepare(cfg, options, base_dir):

    search = parse_search(cfg.raw.get("search"))
    space = parse_pattern(cfg.raw.get("pattern"), cfg.model.n_blades)
    objective = parse_objective(cfg.raw.get("objective"), default_seed=search.seed)
    guard_memory(cfg.model, draws_per_candidate(objective), len(cfg.engine_orders), "[objective] n")
    check_perturbation(space, objective, cfg.model.n_blades)

    def run(job, out_dir, progress, cancel):

        check_out(job, out_dir)

        res = run_config(
            cfg,
            out_dir=out_dir,
            workers=options.get("workers"),
            n_trials=options.get("n_trials"),
            log=log_lines(progress),
            progress=progress,
            cancel=cancel,
            new=bool(options.get("new")),
        )
        return {**(res["best"] or {}), "complete": res["complete"], "saved": res["saved"]}

    return run
