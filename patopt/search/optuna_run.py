"""A thin optuna adapter: a pattern space + an objective -> a resumable study.

The study lives in its storage (SQLite by default), so a rerun continues it: ``n_trials``
is the total number of finished trials wanted, and only the missing ones run. Every
trial stores its deviations and every objective component as user attributes.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time

import numpy as np

__all__ = ["SAMPLERS", "make_sampler", "open_study", "run_study", "trial_objective"]

SAMPLERS = ("tpe", "random", "grid", "cmaes")


def make_sampler(name: str, seed: int, space=None, grid_points: int = 5):
    """An optuna sampler by name; ``cmaes`` needs the ``cmaes`` package (lazy)."""
    import optuna

    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if name == "grid":
        return optuna.samplers.GridSampler(space.grid(grid_points), seed=seed)
    if name == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise ValueError(
                "sampler 'cmaes' needs the cmaes package: pip install 'patopt[cmaes]'"
            ) from None
        return optuna.samplers.CmaEsSampler(seed=seed)
    raise ValueError(f"sampler must be one of {SAMPLERS}, got {name!r}")


def open_study(storage: str, study_name: str, sampler):
    """Create the study, or load it if it exists (direction: minimise)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna.create_study(
        storage=storage,
        study_name=study_name,
        sampler=sampler,
        direction="minimize",
        load_if_exists=True,
    )


def _suggest(trial, name, p):
    if p.kind == "choice":
        return trial.suggest_categorical(name, list(p.choices))
    if p.kind == "int":
        return trial.suggest_int(name, int(p.low), int(p.high))
    return trial.suggest_float(name, float(p.low), float(p.high), log=p.log)


def trial_objective(space, objective, model, engine_orders, band, resolution=1e-4):
    """The optuna objective: build the pattern, score it, record every component."""
    from patopt.patterns import count_blade_types

    eos = [int(e) for e in engine_orders]

    def run(trial):
        params = {name: _suggest(trial, name, p) for name, p in space.search.items()}
        d = space.build(params).deviations(model.n_blades)
        score = objective.evaluate(model, d, eos, band)
        trial.set_user_attr("deviations", [float(v) for v in d])
        trial.set_user_attr("blade_types", count_blade_types(d, resolution))
        trial.set_user_attr("tolerance_range", float(d.max() - d.min()))
        comps = {}
        for name, val in score.components.items():
            val = np.asarray(val)
            if val.ndim == 2:
                comps[name] = {str(e): float(v) for e, v in zip(eos, val[0])}
            else:
                comps[name] = float(val[0])
        trial.set_user_attr("components", comps)
        return float(score.value[0])

    return run


def _completed(study):
    import optuna

    return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))


class _Progress:
    def __init__(self, total, start_count, out=None, every=1.0):  # None: sys.stderr now
        self.total, self.start, self.out, self.every = total, start_count, out, every
        self.t0 = time.perf_counter()
        self.last = 0.0

    def __call__(self, study, trial):
        now = time.perf_counter()
        done = _completed(study)
        if now - self.last < self.every and done < self.total:
            return
        self.last = now
        ran = max(done - self.start, 1)
        eta = (now - self.t0) / ran * max(self.total - done, 0)
        try:
            best = f"{study.best_value:.4f}"
        except ValueError:
            best = "-"
        print(
            f"  trials {done}/{self.total}, best {best}, ETA {eta:.0f} s",
            file=self.out or sys.stderr,
            flush=True,
        )


def _worker(args):
    (storage, study_name, sampler_name, seed, grid_points, share, payload, timeout) = args
    import numba

    numba.set_num_threads(1)
    space, objective, model, eos, band, resolution = payload
    sampler = make_sampler(sampler_name, seed, space, grid_points)
    study = open_study(storage, study_name, sampler)
    study.optimize(
        trial_objective(space, objective, model, eos, band, resolution),
        n_trials=share,
        timeout=timeout,
        catch=(),
        gc_after_trial=False,
    )


def _optimize(study, space, objective, model, eos, band, resolution, n_total, timeout, progress):
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    remaining = n_total - _completed(study)
    if remaining <= 0:
        return
    callbacks = [MaxTrialsCallback(n_total, states=(TrialState.COMPLETE,))]
    if progress is not None:
        callbacks.append(progress)
    study.optimize(
        trial_objective(space, objective, model, eos, band, resolution),
        n_trials=remaining,
        timeout=timeout,
        callbacks=callbacks,
        catch=(),
        gc_after_trial=False,
    )


def run_study(
    *,
    space,
    objective,
    model,
    engine_orders,
    band,
    storage,
    study_name,
    sampler_name="tpe",
    seed=0,
    n_trials=100,
    timeout=None,
    workers=1,
    grid_points=5,
    resolution=1e-4,
    progress=True,
):
    """Run (or continue) a study until it has ``n_trials`` finished trials.

    With ``workers > 1``, that many processes share the storage, each with its own
    sampler seed (``seed + worker``); the study is created once before they start.
    A serial run with a seeded sampler is reproducible; a parallel one is not exactly
    (trial order depends on timing).

    Returns
    -------
    optuna.Study
    """
    sampler = make_sampler(sampler_name, seed, space, grid_points)
    study = open_study(storage, study_name, sampler)
    start = _completed(study)
    prog = _Progress(n_trials, start) if progress else None
    if start >= n_trials:
        return study
    if workers <= 1:
        _optimize(
            study, space, objective, model, engine_orders, band, resolution, n_trials, timeout, prog
        )
        return study
    payload = (space, objective, model, list(engine_orders), band, resolution)
    # split the missing trials exactly, so the workers cannot overshoot the total
    remaining = n_trials - start
    shares = [remaining // workers + (w < remaining % workers) for w in range(workers)]
    jobs = [
        (storage, study_name, sampler_name, seed + w, grid_points, share, payload, timeout)
        for w, share in enumerate(shares)
        if share > 0
    ]
    ctx = mp.get_context("spawn")
    with ctx.Pool(len(jobs)) as pool:
        result = pool.map_async(_worker, jobs)
        while not result.ready():
            result.wait(1.0)
            if prog is not None:
                prog(study, None)
        result.get()
    return study
