"""Multi-objective search: blade types against robust response (pymoo NSGA-II).

The design space is mixed: the family (categorical), the number of blade types k
(integer), the amplitude (real, or a list of choices), and the harmonic number, phase
and damaged-blade positions where a chosen family has them. Objectives, all minimised:
the robust response (any objective of ``objectives/``; default the worst of 100 ±0.5 %
perturbations, max over the EOs), the number of distinct blade types actually produced
and, optionally, minus the tolerance range (wider is cheaper). Constraints (``<= 0``):
nominal AF below a limit, tolerance range above a floor.

NSGA-II's survival (rank and crowding) runs on pymoo's mixed-variable GA. Evaluations
are batched through the engine and split into deterministic chunks for a runner, so the
front is the same serially, in processes or on Dask. The returned front is the
non-dominated set of *every* feasible design evaluated (an archive).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
from pymoo.algorithms.moo.nsga2 import RankAndCrowdingSurvival
from pymoo.core.callback import Callback
from pymoo.core.mixed import MixedVariableGA
from pymoo.core.problem import Problem
from pymoo.core.variable import Choice, Integer, Real
from pymoo.indicators.hv import HV
from pymoo.optimize import minimize

from objectives import Perturbed
from patopt.engine.response import forced_response
from patopt.patterns import (
    Alternate,
    Damaged,
    Harmonic,
    Linear,
    NPeriodic,
    PseudoHarmonic,
    PseudoLinear,
    Random,
    count_blade_types,
)
from patopt.search.runners import SerialRunner
from patopt.stats.montecarlo import random_deviations

__all__ = [
    "PARETO_FAMILIES",
    "ParetoSpace",
    "ParetoResult",
    "pareto_search",
    "non_dominated",
    "design_deviations",
    "score_batch",
]

#: The variables each family reads (others are ignored for that family).
PARETO_FAMILIES = {
    "pseudo_harmonic": ("amplitude", "blade_types", "harmonic", "phase"),
    "pseudo_linear": ("amplitude", "blade_types"),
    "n_periodic": ("amplitude", "blade_types"),
    "harmonic": ("amplitude", "harmonic", "phase"),
    "linear": ("amplitude",),
    "alternate": ("amplitude",),
    "damaged": ("amplitude", "n_damaged", "first_position"),
    "random": ("amplitude",),
}


@dataclass(frozen=True)
class ParetoSpace:
    """The mixed design space.

    Attributes
    ----------
    families : tuple of str
    blade_types : (int, int)
        Range of k.
    amplitude : (float, float) or tuple of choices
    harmonic : (int, int)
    phase : (float, float)
    n_damaged : (int, int)
    damaged_base : float
        Random ±base under damaged blades.
    seed : int
        Seed of random and damaged bases.
    amplitude_choices : bool
        True when ``amplitude`` lists discrete choices.
    """

    families: tuple
    blade_types: tuple = (1, 8)
    amplitude: tuple = (0.005, 0.4)
    harmonic: tuple = (1, 13)
    phase: tuple = (0.0, 2 * np.pi)
    n_damaged: tuple = (1, 3)
    damaged_base: float = 0.05
    seed: int = 0
    amplitude_choices: bool = False

    def variables(self, n_blades: int) -> dict:
        """pymoo variables of the families' union."""

        used = {v for f in self.families for v in PARETO_FAMILIES[f]}
        out = {"family": Choice(options=list(self.families))}
        if self.amplitude_choices:
            out["amplitude"] = Choice(options=list(self.amplitude))
        else:
            out["amplitude"] = Real(bounds=tuple(self.amplitude))
        if "blade_types" in used:
            out["blade_types"] = Integer(bounds=tuple(self.blade_types))
        if "harmonic" in used:
            out["harmonic"] = Integer(bounds=tuple(self.harmonic))
        if "phase" in used:
            out["phase"] = Real(bounds=tuple(self.phase))
        if "n_damaged" in used:
            out["n_damaged"] = Integer(bounds=tuple(self.n_damaged))
            out["first_position"] = Integer(bounds=(0, n_blades - 1))
        return out


def _pattern(x: dict, space: ParetoSpace):
    fam, a = str(x["family"]), float(x["amplitude"])
    k = int(x.get("blade_types", 1))
    if fam == "pseudo_harmonic":
        return PseudoHarmonic(
            amplitude=a, harmonic=int(x["harmonic"]), phase=float(x["phase"]), levels=k
        )
    if fam == "pseudo_linear":
        return PseudoLinear(amplitude=a, levels=k)
    if fam == "n_periodic":
        return NPeriodic(amplitude=a, period=k)
    if fam == "harmonic":
        return Harmonic(amplitude=a, harmonic=int(x["harmonic"]), phase=float(x["phase"]))
    if fam == "linear":
        return Linear(amplitude=a)
    if fam == "alternate":
        return Alternate(high=a)
    if fam == "damaged":
        return Damaged(
            deviation=a,
            n_damaged=int(x["n_damaged"]),
            first_position=int(x["first_position"]),
            base=space.damaged_base,
            seed=space.seed,
        )
    return Random(amplitude=a, seed=space.seed)


def design_params(x: dict) -> dict:
    """The variables a design's family uses, as plain Python values."""
    fam = str(x["family"])
    out = {"family": fam}
    for v in PARETO_FAMILIES[fam]:
        val = x[v]
        out[v] = float(val) if isinstance(val, (float, np.floating)) else int(val)
    return out


def design_deviations(x: dict, space: ParetoSpace, n_blades: int) -> np.ndarray:
    """Blade deviations of one design, shape (N,)."""
    return _pattern(x, space).deviations(n_blades)


def score_batch(model, objective, deviations, engine_orders, band):
    """Robust value (B,), robust per EO (B, E) and nominal AF per EO (B, E) of a batch."""
    score = objective.evaluate(model, deviations, engine_orders, band)
    nominal = np.atleast_2d(forced_response(model, deviations, engine_orders, band).amplification)
    per_eo = score.per_eo if score.per_eo is not None else np.full_like(nominal, np.nan)
    return score.value, per_eo, nominal


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of F (minimisation), duplicates kept once."""
    F = np.asarray(F, dtype=float)
    keep = []
    for i in range(len(F)):
        dominated = np.any(np.all(F <= F[i], axis=1) & np.any(F < F[i], axis=1))
        if not dominated:
            keep.append(i)
    keep = np.array(keep, dtype=int)
    _, first = np.unique(np.round(F[keep], 12), axis=0, return_index=True)
    return np.sort(keep[first])


@dataclass
class ParetoResult:
    """The front, the per-generation history and every evaluated design.

    Attributes
    ----------
    front : pandas.DataFrame
        One row per non-dominated design: ``family``, ``blade_types``, ``objective``,
        ``tolerance_range``, the robust and nominal values per EO, the design's parameters
        and ``d_0`` ... ``d_{N-1}``.
    history : pandas.DataFrame
        ``generation``, ``evaluations``, ``front_size``, ``hypervolume``,
        ``best_objective``, ``min_blade_types``.
    evaluations : pandas.DataFrame
        Every distinct design evaluated (same columns as ``front`` plus ``feasible``).
    seconds : float
    complete : bool
        False when the search was cancelled: the result holds the finished generations.
    """

    front: pd.DataFrame
    history: pd.DataFrame
    evaluations: pd.DataFrame
    seconds: float
    complete: bool = True


def pareto_search(
    model,
    engine_orders,
    space: ParetoSpace,
    *,
    objective=None,
    pop_size=40,
    n_generations=30,
    seed=0,
    maximize_tolerance_range=False,
    max_nominal_af=None,
    min_tolerance_range=None,
    hv_reference=None,
    band=None,
    runner=None,
    chunks=4,
    resolution=1e-4,
    progress=True,
    cancel=None,
    resume=None,
    on_generation=None,
):
    """NSGA-II over a mixed pattern space; see the module docstring.

    Parameters
    ----------
    model : bladed-disc model
    engine_orders : sequence of int
    space : ParetoSpace
    objective : objectives.Objective, optional
        The robust response (default ``Perturbed(n=100, range=0.005, seed=seed)``).
    pop_size, n_generations, seed : int
    maximize_tolerance_range : bool
        Add ``-tolerance range`` as a third objective.
    max_nominal_af, min_tolerance_range : float, optional
        Constraints.
    hv_reference : sequence of float, optional
        Hypervolume reference point (default: robust 3.0, k_max + 1, and 0).
    runner : runner, optional
        Where chunks run (:mod:`patopt.search.runners`); default serial.
    chunks : int
        Chunks per generation given to the runner (fixed, so results do not depend on
        the runner).
    cancel : threading.Event-like, optional
        When set, the search stops before its next generation and returns what the
        finished generations found (``complete=False``).
    resume : list of dict, optional
        The evaluation records of an earlier run of the same search (``rows`` given to
        ``on_generation``): the search replays from the start with the same seed,
        taking these designs' scores instead of computing them, so it continues
        exactly where that run stopped and gives the numbers of an uninterrupted run.
    on_generation : callable(generation, rows), optional
        Called after every finished generation with every evaluation record so far
        (plain JSON-able dicts): the checkpoint hook.

    Returns
    -------
    ParetoResult
    """

    if objective is None:  # the thesis' robust objective; any Objective-like works
        objective = Perturbed(n=100, range=0.005, seed=seed)
    search = _ParetoRun(
        model,
        engine_orders,
        space,
        objective=objective,
        n_obj=3 if maximize_tolerance_range else 2,
        max_nominal_af=max_nominal_af,
        min_tolerance_range=min_tolerance_range,
        band=band,
        runner=runner or SerialRunner(),
        chunks=chunks,
        resolution=resolution,
        cancel=cancel,
        resume=resume,
    )
    ref = np.array(
        hv_reference
        if hv_reference is not None
        else [3.0, space.blade_types[1] + 1.0] + ([0.0] if search.n_obj == 3 else []),
        float,
    )
    callback = _Progress(search, HV(ref_point=ref), n_generations, progress, on_generation)
    algorithm = MixedVariableGA(pop_size=pop_size, survival=RankAndCrowdingSurvival())
    complete = True
    try:
        minimize(
            _Problem(search),
            algorithm,
            ("n_gen", n_generations),
            seed=seed,
            callback=callback,
            verbose=False,
        )
    except _Cancelled:
        complete = False
    return search.result(callback.history, time.perf_counter() - callback.t0, complete)


class _Cancelled(Exception):
    """Raised inside pymoo's loop when the caller's cancel event is set."""


class _ParetoRun:
    """The state of one Pareto search: the cache of scored designs (replayed from a
    resumed run where it has them), the constraints, and the result tables."""

    def __init__(
        self,
        model,
        engine_orders,
        space,
        *,
        objective,
        n_obj,
        max_nominal_af,
        min_tolerance_range,
        band,
        runner,
        chunks,
        resolution,
        cancel,
        resume,
    ):
        self.model, self.space, self.objective = model, space, objective
        self.eos = [int(e) for e in engine_orders]
        self.n = model.n_blades
        self.n_obj = n_obj
        self.max_nominal_af, self.min_tolerance_range = max_nominal_af, min_tolerance_range
        self.constraints = [c for c in (max_nominal_af, min_tolerance_range) if c is not None]
        self.band, self.runner, self.chunks, self.resolution = band, runner, chunks, resolution
        self.cancel = cancel
        self.cache: dict = {}
        self.rows: list = []
        self.replay = {}
        for rec in resume or ():
            d = np.array([rec[f"d_{b}"] for b in range(self.n)], dtype=float)
            self.replay[np.round(d, 12).tobytes()] = rec

    def evaluate(self, designs) -> list:
        """The records of ``designs``, computing only those neither cached nor replayed."""
        if self.cancel is not None and self.cancel.is_set():
            raise _Cancelled
        devs = [design_deviations(x, self.space, self.n) for x in designs]
        keys = [np.round(d, 12).tobytes() for d in devs]
        uniq = {}
        for i, k in enumerate(keys):
            if k not in self.cache:
                uniq.setdefault(k, i)
        idx = list(uniq.values())
        fresh = [i for i in idx if keys[i] not in self.replay]
        computed = self._score(fresh, designs, devs) if fresh else {}
        for i in idx:  # in the order of a run from scratch, replayed or computed
            rec = self.replay[keys[i]] if keys[i] in self.replay else computed[i]
            self.cache[keys[i]] = rec
            self.rows.append(rec)
        return [self.cache[k] for k in keys]

    def _score(self, fresh, designs, devs) -> dict:
        batch = np.array([devs[i] for i in fresh])
        parts = np.array_split(np.arange(len(fresh)), min(self.chunks, len(fresh)))
        tasks = [(self.model, self.objective, batch[p], self.eos, self.band) for p in parts]
        out = self.runner.map(score_batch, tasks)
        value = np.concatenate([o[0] for o in out])
        per_eo = np.concatenate([o[1] for o in out])
        nominal = np.concatenate([o[2] for o in out])
        computed = {}
        for j, i in enumerate(fresh):
            d = devs[i]
            computed[i] = {
                **design_params(designs[i]),
                "blade_types": count_blade_types(d, self.resolution),
                "objective": float(value[j]),
                "tolerance_range": float(d.max() - d.min()),
                "nominal": float(nominal[j].max()),
                **{f"robust_{e}EO": float(per_eo[j, k]) for k, e in enumerate(self.eos)},
                **{f"nominal_{e}EO": float(nominal[j, k]) for k, e in enumerate(self.eos)},
                **{f"d_{b}": float(d[b]) for b in range(self.n)},
            }
        return computed

    def objectives_of(self, recs) -> np.ndarray:
        """(len(recs), n_obj): robust response, blade types (and -tolerance range)."""
        return np.array(
            [
                [r["objective"], r["blade_types"]]
                + ([-r["tolerance_range"]] if self.n_obj == 3 else [])
                for r in recs
            ],
            float,
        )

    def violations(self, recs) -> np.ndarray:
        """(len(recs), n_constraints): pymoo's G (<= 0 is feasible)."""
        g = []
        for r in recs:
            row = []
            if self.max_nominal_af is not None:
                row.append(r["nominal"] - self.max_nominal_af)
            if self.min_tolerance_range is not None:
                row.append(self.min_tolerance_range - r["tolerance_range"])
            g.append(row)
        return np.array(g, dtype=float)

    def feasible(self, r) -> bool:
        ok = True
        if self.max_nominal_af is not None:
            ok &= r["nominal"] <= self.max_nominal_af
        if self.min_tolerance_range is not None:
            ok &= r["tolerance_range"] >= self.min_tolerance_range
        return bool(ok)

    def front_of_rows(self):
        """The feasible records' objectives and their non-dominated front."""
        ok = [r for r in self.rows if self.feasible(r)]
        F = self.objectives_of(ok) if ok else np.zeros((0, self.n_obj))
        return F, (F[non_dominated(F)] if len(F) else F)

    def result(self, history, seconds, complete) -> ParetoResult:
        if not self.rows:
            return ParetoResult(
                front=pd.DataFrame(),
                history=pd.DataFrame(history),
                evaluations=pd.DataFrame(),
                seconds=seconds,
                complete=complete,
            )
        evals = pd.DataFrame(self.rows)
        evals["feasible"] = [self.feasible(r) for r in self.rows]
        ok = evals[evals["feasible"]].reset_index(drop=True)
        F = self.objectives_of(ok.to_dict("records")) if len(ok) else np.zeros((0, self.n_obj))
        front = ok.iloc[non_dominated(F)] if len(ok) else ok
        front = front.sort_values(["blade_types", "objective"]).reset_index(drop=True)
        lead = ["family", "blade_types", "objective", "tolerance_range", "nominal"]
        cols = lead + [c for c in front.columns if c not in lead]
        return ParetoResult(
            front=front[cols],
            history=pd.DataFrame(history),
            evaluations=evals,
            seconds=seconds,
            complete=complete,
        )


class _Problem(Problem):
    """pymoo's view of a :class:`_ParetoRun`."""

    def __init__(self, search: _ParetoRun):
        self.search = search
        super().__init__(
            vars=search.space.variables(search.n),
            n_obj=search.n_obj,
            n_ieq_constr=len(search.constraints),
        )

    def _evaluate(self, X, out, *args, **kwargs):
        recs = self.search.evaluate(list(X))
        out["F"] = self.search.objectives_of(recs)
        if self.search.constraints:
            out["G"] = self.search.violations(recs)


class _Progress(Callback):
    """After each generation: the history row, the checkpoint hook, a progress line."""

    def __init__(self, search: _ParetoRun, hv, n_generations, progress, on_generation):
        super().__init__()
        self.search, self.hv, self.n_generations = search, hv, n_generations
        self.progress, self.on_generation = progress, on_generation
        self.history: list = []
        self.t0 = time.perf_counter()

    def notify(self, algorithm):
        F, front = self.search.front_of_rows()
        vol = float(self.hv(front)) if len(front) else 0.0
        self.history.append(
            {
                "generation": algorithm.n_gen,
                "evaluations": algorithm.evaluator.n_eval,
                "distinct_designs": len(self.search.rows),
                "front_size": len(front),
                "hypervolume": vol,
                "best_objective": float(F[:, 0].min()) if len(F) else np.nan,
                "min_blade_types": float(F[:, 1].min()) if len(F) else np.nan,
            }
        )
        if self.on_generation is not None:
            self.on_generation(algorithm.n_gen, self.search.rows)
        if self.progress:
            el = time.perf_counter() - self.t0
            eta = el / algorithm.n_gen * (self.n_generations - algorithm.n_gen)
            print(
                f"  generation {algorithm.n_gen}/{self.n_generations}: "
                f"{algorithm.evaluator.n_eval} evaluations, front {len(front)}, "
                f"hypervolume {vol:.4f}, ETA {eta:.0f} s",
                file=sys.stderr,
                flush=True,
            )


def random_reference(
    model, engine_orders, tolerance_ranges, n_samples=200, seed=0, band=None, scatter=0.0
):
    """Worst nominal AF of ``n_samples`` random discs for each tolerance range T.

    The discs are U(-h, h) with ``h = max(T/2, scatter)``: a disc made to a tolerance
    band T, but never with less scatter than ``scatter`` (the robust objective's
    perturbation range), which every real disc has.

    Parameters
    ----------
    model : bladed-disc model
    engine_orders : sequence of int
    tolerance_ranges : sequence of float
        T = max - min deviation of each design (fractions).
    n_samples, seed : int
        Random discs per range and their seed (common random numbers across ranges).
    band : (float, float), optional
    scatter : float
        Least half-range of the random discs.

    Returns
    -------
    ndarray, shape (len(tolerance_ranges),)
    """

    unit = random_deviations(n_samples, model.n_blades, 1.0, seed)
    out = []
    for t in tolerance_ranges:
        h = max(float(t) / 2.0, scatter)
        if h <= 0:
            out.append(1.0)
            continue
        af = forced_response(model, unit * h, list(engine_orders), band=band).amplification
        out.append(float(af.max()))
    return np.array(out)
