"""Tolerance design: the widest manufacturing tolerance that keeps the AF under a target.

For a pattern ``d`` the worst case over the box ``|delta_j| <= t`` grows with ``t``
(the boxes are nested). It is estimated as in :class:`objectives.WorstCase`: seeded unit
draws ``U`` (those of ``Perturbed(n, range=1, seed)``) scaled by ``t``, so every ``t``
sees the same draws, then a gradient search from the worst of them. The estimate
``w(t)`` is made monotone by ``worst(t) = max over evaluated t' <= t of w(t')`` (a point
found in a smaller box lies in every larger one), then the crossing of the target is
bracketed on a geometric grid and bisected.

For random mistuning (no pattern) the AF is not monotone in the range: it rises from 1,
peaks at a small range and falls. :func:`random_tolerance` reports every interval of a
grid of ranges whose probability of exceeding the target (from
:func:`patopt.stats.monte_carlo`) is at most the allowed exceedance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from objectives.response import Perturbed
from objectives.worst_case import box_search
from patopt.engine.response import forced_response
from patopt.stats import monte_carlo

__all__ = [
    "ToleranceResult",
    "RandomToleranceResult",
    "worst_over_ranges",
    "pattern_tolerance",
    "random_tolerance",
]


def worst_over_ranges(
    model, deviations, engine_orders, ranges, unit, starts=4, budget=60, band=None
):
    """Sampled and searched worst AF of one pattern for several box half-widths.

    Parameters
    ----------
    model : bladed-disc model
    deviations : ndarray, shape (N,)
    engine_orders : sequence of int
    ranges : ndarray, shape (T,)
        Box half-widths t (fractions, >= 0).
    unit : ndarray, shape (n, N)
        Unit draws in [-1, 1]; box t uses ``t * unit``.
    starts, budget : int
        As in :class:`objectives.WorstCase` (per range and engine order).
    band : (float, float), optional

    Returns
    -------
    sampled, searched : ndarray, shape (T, n_eo)
        Worst AF of the draws and of the search, per engine order.
    """
    d = np.asarray(deviations, dtype=float)
    ts = np.asarray(ranges, dtype=float)
    eos = [int(e) for e in engine_orders]
    n, nb = unit.shape
    draws = ts[:, None, None] * unit[None]  # (T, n, N)
    af = forced_response(model, (d + draws).reshape(-1, nb), eos, band=band).amplification
    af = af.reshape(len(ts), n, len(eos))
    sampled = af.max(axis=1)
    center = np.broadcast_to(d, (len(ts), nb))
    top = np.moveaxis(np.argsort(-af, axis=1, kind="stable")[:, :starts], 2, 1)  # (T, E, S)
    start = draws[np.arange(len(ts))[:, None, None], top]  # (T, E, S, N)
    searched, _, _ = box_search(model, center, start, eos, ts, budget, band)
    return sampled, np.maximum(searched, sampled)


@dataclass
class ToleranceResult:
    """The widest tolerance of a pattern under a target AF.

    Attributes
    ----------
    tolerance : float
        Widest t (fraction) found whose monotone worst case is <= ``target``; 0 when
        even ``min_range`` exceeds it.
    target : float
    holds_to_max : bool
        The target holds up to ``max_range``, the largest t searched.
    exceeded_at : float or None
        The smallest evaluated t whose worst case exceeds the target (the bracket's top).
    nominal : float
        The pattern's own AF (max over engine orders).
    ranges, sampled, searched, worst : ndarray, shape (T,)
        Every evaluated t (ascending), the sampled and searched worst AF there (max over
        engine orders) and the monotone envelope ``worst``.
    per_eo : ndarray, shape (T, n_eo)
        The searched worst per engine order.
    """

    tolerance: float
    target: float
    holds_to_max: bool
    exceeded_at: float | None
    nominal: float
    max_range: float
    ranges: np.ndarray
    sampled: np.ndarray
    searched: np.ndarray
    worst: np.ndarray
    per_eo: np.ndarray
    engine_orders: list = field(default_factory=list)


def pattern_tolerance(
    model,
    deviations,
    engine_orders,
    target,
    *,
    max_range=0.4,
    min_range=1e-4,
    grid_points=12,
    rtol=1e-3,
    n=100,
    starts=4,
    budget=60,
    seed=0,
    band=None,
    progress=None,
    cancel=None,
) -> ToleranceResult:
    """Widest tolerance t keeping the worst case over ``|delta| <= t`` under ``target``.

    Parameters
    ----------
    model : bladed-disc model
    deviations : array_like, shape (N,)
    engine_orders : sequence of int
    target : float
        Target AF (max over engine orders).
    max_range, min_range : float
        The searched interval of t (fractions); the grid is geometric between them.
    grid_points : int
        Points of the bracketing grid.
    rtol : float
        Bisection stops when ``hi / lo - 1 <= rtol``.
    n, starts, budget, seed : int
        Draws, search starts and search budget per t and EO, seed (as
        :class:`objectives.WorstCase`).
    band : (float, float), optional
    progress : callable(fraction, message), optional
    cancel : threading.Event-like, optional

    Returns
    -------
    ToleranceResult

    Raises
    ------
    ValueError
        A target that is not a number > 0, ranges not ``0 < min_range < max_range < 1``,
        or a pattern whose nominal AF already exceeds the target.
    """
    if not (np.isfinite(target) and target > 0):
        raise ValueError(f"--target: must be a number > 0 (an AF), got {target!r}")
    if not (0 < min_range < max_range < 1):
        raise ValueError(
            f"--max-range: must satisfy {min_range:g} < max_range < 1 (a fraction), got "
            f"{max_range!r}"
        )
    d = np.asarray(deviations, dtype=float)
    eos = [int(e) for e in engine_orders]
    nominal = float(forced_response(model, d, eos, band=band).amplification.max())
    if nominal > target:
        raise ValueError(
            f"--target: the pattern's own AF {nominal:.4f} exceeds the target {target:g}; "
            "no tolerance can meet it"
        )
    unit = Perturbed(n=n, range=1.0, seed=seed).draws(d.size)
    say = progress or (lambda f, m: None)
    evaluated = {}

    def evaluate(ts):
        s, w = worst_over_ranges(model, d, eos, ts, unit, starts, budget, band)
        for t, si, wi in zip(ts, s, w):
            evaluated[float(t)] = (si, wi)

    def envelope(t):
        return max(evaluated[u][1].max() for u in evaluated if u <= t)

    grid = np.geomspace(min_range, max_range, grid_points)
    say(0.0, f"patopt tolerance: worst case at {grid_points} ranges up to {max_range:g}")
    evaluate(grid)
    over = [t for t in grid if envelope(t) > target]
    lo, hi = (max(grid), None) if not over else (None, over[0])
    if hi is not None:
        below = [t for t in grid if t < hi]
        lo = below[-1] if below else 0.0
        step = 0
        while lo > 0 and hi / lo - 1 > rtol:
            if cancel is not None and cancel.is_set():
                break
            mid = float(np.sqrt(lo * hi))
            evaluate(np.array([mid]))
            if envelope(mid) > target:
                hi = mid
            else:
                lo = mid
            step += 1
            say(None, f"bisection {step}: [{lo:.5g}, {hi:.5g}]")
    ts = np.array(sorted(evaluated))
    sampled = np.array([evaluated[t][0].max() for t in ts])
    per_eo = np.array([evaluated[t][1] for t in ts])
    searched = per_eo.max(axis=1)
    worst = np.maximum.accumulate(searched)
    return ToleranceResult(
        tolerance=float(lo),
        target=float(target),
        holds_to_max=hi is None,
        exceeded_at=None if hi is None else float(hi),
        nominal=nominal,
        max_range=float(max_range),
        ranges=ts,
        sampled=sampled,
        searched=searched,
        worst=worst,
        per_eo=per_eo,
        engine_orders=eos,
    )


@dataclass
class RandomToleranceResult:
    """Ranges of random mistuning that meet a target AF at an exceedance probability.

    Attributes
    ----------
    ranges : ndarray, shape (R,)
        The grid of tolerance ranges A (fractions).
    exceedance : ndarray, shape (R,)
        Fraction of random discs whose AF (max over engine orders) exceeds the target.
    max_af, quantile_af : ndarray, shape (R,)
        Largest AF of the samples and its ``1 - allowed`` quantile.
    meets : ndarray of bool, shape (R,)
        ``exceedance <= allowed``.
    intervals : list of (float, float)
        Runs of consecutive grid ranges that meet the target (their first and last
        range; between grid points nothing is known).
    """

    target: float
    allowed: float
    n_samples: int
    ranges: np.ndarray
    exceedance: np.ndarray
    max_af: np.ndarray
    quantile_af: np.ndarray
    meets: np.ndarray
    intervals: list


def random_tolerance(
    model,
    engine_orders,
    target,
    *,
    allowed=0.01,
    ranges=None,
    n_samples=500,
    seed=0,
    distribution="uniform",
    band=None,
    progress=None,
) -> RandomToleranceResult:
    """Every interval of random-mistuning ranges whose P(AF > target) <= ``allowed``.

    Parameters
    ----------
    model : bladed-disc model
    engine_orders : sequence of int
    target : float
        Target AF (> 1: as the range goes to 0 the AF goes to 1).
    allowed : float
        Allowed exceedance probability, in (0, 1).
    ranges : array_like, optional
        Grid of ranges (default 24 geometric points from 0.05 % to 40 %).
    n_samples, seed, distribution, band
        As :func:`patopt.stats.monte_carlo`.
    progress : callable(done, total), optional

    Returns
    -------
    RandomToleranceResult
    """

    if not (np.isfinite(target) and target >= 1):
        raise ValueError(
            f"--target: must be >= 1 for random mistuning (its AF tends to 1 as the range "
            f"goes to 0 and no range can meet a target below), got {target!r}"
        )
    if not 0 < allowed < 1:
        raise ValueError(f"--exceedance: must be a probability in (0, 1), got {allowed!r}")
    ranges = np.geomspace(5e-4, 0.4, 24) if ranges is None else np.asarray(ranges, dtype=float)
    mc = monte_carlo(
        model, ranges, engine_orders, n_samples, seed, distribution, band, progress=progress
    )
    disc = mc.disc_max.max(axis=1)  # (R, n_samples): max over engine orders
    exceed = (disc > target).mean(axis=1)
    meets = exceed <= allowed
    intervals, start = [], None
    for i, ok in enumerate(meets):
        if ok and start is None:
            start = i
        if start is not None and (not ok or i == len(meets) - 1):
            end = i if ok else i - 1
            intervals.append((float(ranges[start]), float(ranges[end])))
            start = None
    return RandomToleranceResult(
        target=float(target),
        allowed=float(allowed),
        n_samples=int(n_samples),
        ranges=ranges,
        exceedance=exceed,
        max_af=disc.max(axis=1),
        quantile_af=np.quantile(disc, 1 - allowed, axis=1),
        meets=meets,
        intervals=intervals,
    )
