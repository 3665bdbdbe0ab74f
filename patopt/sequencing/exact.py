"""Exact sequencing: every distinct order of a small blade set, batched.

Orders equal under the exploited symmetries are one order: with rotation, blade 0 sits
in slot 0, so the distinct orders are the ``(N - 1)!`` permutations of the other blades;
with reflection too, only those with ``order[1] < order[N - 1]`` (the lexicographically
smaller of an order and its reflection, :func:`patopt.sequencing.search.canonical`), so
``(N - 1)! / 2``. With fixed slots (no symmetry) they are the permutations of the free
blades over the free slots. A balance limit keeps only the orders within it.

The orders are generated in batches of at most ``8!`` rows (a table of the permutations
of the last free slots under every prefix), so memory stays bounded at any N; whether
enumeration is used at all is decided by :func:`plan` from the counts and the budget.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from patopt.sequencing.balance import unbalance

__all__ = [
    "ExactPlan",
    "n_distinct",
    "distinct_orders",
    "feasible_count",
    "plan",
    "enumerate_extremes",
]

#: At most this many orders (before the balance filter) are generated to count the
#: feasible ones; beyond it the search runs (N = 11 with reflection is 1,814,400).
GENERATE_CAP = 4_000_000
#: Random orders drawn to estimate the feasible share before generating them all.
SHARE_SAMPLE = 4000
#: Rows of the suffix table (the permutations of the last ``min(m, 8)`` free slots).
_SUFFIX = 8


@dataclass(frozen=True)
class ExactPlan:
    """Whether the problem is enumerated, and the counts behind the decision.

    Attributes
    ----------
    enumerate : bool
    n_distinct : int
        Distinct orders before the balance limit.
    n_feasible : int or None
        Distinct orders within the limit (None when not counted).
    budget : int
        Order evaluations the enumeration may spend.
    reason : str
    """

    enumerate: bool
    n_distinct: int
    n_feasible: int | None
    budget: int
    reason: str


def n_distinct(n_free: int, symmetries) -> int:
    """Number of distinct orders of ``n_free`` free blades under the symmetries."""
    if "rotation" not in symmetries:
        return math.factorial(n_free)
    count = math.factorial(n_free - 1)
    if "reflection" in symmetries and n_free >= 3:
        count //= 2
    return count


@lru_cache(maxsize=8)
def _perm_table(m: int) -> np.ndarray:
    t = np.array(list(itertools.permutations(range(m))), dtype=np.int64).reshape(-1, m)
    t.setflags(write=False)
    return t


def distinct_orders(base, free, symmetries):
    """Every distinct order, in batches of canonical orders.

    Parameters
    ----------
    base : ndarray of int, shape (N,)
        An order: the blades of the fixed slots are kept, those of ``free`` permuted.
    free : ndarray of int
        The free slots (all slots when ``symmetries`` is not empty).
    symmetries : set of str

    Yields
    ------
    ndarray of int, shape (B, N)
        Canonical orders (no two equal under the symmetries), each exactly once.
    """
    base = np.asarray(base)
    free = np.asarray(free)
    n = len(base)
    items = np.sort(base[free])
    slots = free
    if "rotation" in symmetries:
        # blade 0 in slot 0: permute the other blades over slots 1..N-1
        items, slots = items[1:], np.arange(1, n)
    m = len(items)
    s = min(m, _SUFFIX)
    table = _perm_table(s)
    reflect = "reflection" in symmetries and n >= 3
    for prefix in itertools.permutations(range(m), m - s):
        rest = np.delete(np.arange(m), list(prefix))
        block = np.empty((len(table), m), dtype=np.int64)
        block[:, : m - s] = prefix
        block[:, m - s :] = rest[table]
        out = np.tile(base, (len(block), 1))
        out[:, slots] = items[block]
        if reflect:
            out = out[out[:, 1] < out[:, n - 1]]
        yield out


def _feasible(batch, weights, limit, disc):
    if not math.isfinite(limit):
        return batch
    return batch[np.abs(unbalance(weights, batch, disc)) <= limit]


def feasible_count(p) -> int:
    """Distinct orders of a sequencing problem within its balance limit.

    Counted by generating them all in blocks (:func:`patopt.sequencing.exact.distinct_orders`),
    so the memory stays bounded; without a limit, :func:`patopt.sequencing.exact.n_distinct`.

    Parameters
    ----------
    p : patopt.sequencing.search._Problem
        The problem: ``base``, ``free``, ``symmetries``, moment weights ``w``, the
        enforced limit ``eff`` (moment-weight unit; ``inf`` for none) and ``disc``.

    Returns
    -------
    int
    """
    if not math.isfinite(p.eff):
        return n_distinct(len(p.free), p.symmetries)
    return sum(
        len(_feasible(b, p.w, p.eff, p.disc)) for b in distinct_orders(p.base, p.free, p.symmetries)
    )


def plan(p, budget: int, rng) -> ExactPlan:
    """Decide whether to enumerate ``p`` (a sequencing problem) within ``budget`` evaluations.

    Without a binding limit the count is ``n_distinct``; with one, the feasible share is
    first estimated from random orders, and the orders are generated and counted only
    when the estimate is within twice the budget and generation stays below
    :data:`GENERATE_CAP`.
    """
    total = n_distinct(len(p.free), p.symmetries)
    if budget <= 0:
        return ExactPlan(False, total, None, 0, "enumeration not asked for")
    if total <= budget:
        if not math.isfinite(p.eff):
            return ExactPlan(True, total, total, budget, "every distinct order fits the budget")
    if total > GENERATE_CAP:
        return ExactPlan(False, total, None, budget, "too many orders to enumerate")
    if total > budget:
        if not math.isfinite(p.eff):
            return ExactPlan(False, total, total, budget, "more distinct orders than the budget")
        sample = np.array([p.random_order(rng) for _ in range(SHARE_SAMPLE)])
        share = float(np.mean(np.abs(unbalance(p.w, sample, p.disc)) <= p.eff))
        if share * total > 2 * budget:
            return ExactPlan(
                False, total, None, budget, f"about {share * total:.0f} feasible orders"
            )
    count = feasible_count(p)
    if count <= budget:
        return ExactPlan(True, total, count, budget, "every feasible order fits the budget")
    return ExactPlan(False, total, count, budget, "more feasible orders than the budget")


def enumerate_extremes(p, progress=None, cancel=None, chunk: int = 4096):
    """The best and worst feasible order of ``p`` by evaluating every one.

    Returns
    -------
    best, worst : ndarray of int, shape (N,)
        Canonical orders (the first in generation order on ties).
    best_value, worst_value : float
    n : int
        Orders evaluated.
    complete : bool
        False when cancelled.
    """
    f = p.f
    best = worst = None
    best_v, worst_v = math.inf, -math.inf
    n_done = 0
    for batch in distinct_orders(p.base, p.free, p.symmetries):
        batch = _feasible(batch, p.w, p.eff, p.disc)
        for k in range(0, len(batch), chunk):
            if cancel is not None and cancel.is_set():
                return best, worst, best_v, worst_v, n_done, False
            part = batch[k : k + chunk]
            vals = f.aggregate(f.per_eo(part))
            f.n_evaluations += len(part)
            i, j = int(np.argmin(vals)), int(np.argmax(vals))
            if vals[i] < best_v:
                best, best_v = part[i].copy(), float(vals[i])
            if vals[j] > worst_v:
                worst, worst_v = part[j].copy(), float(vals[j])
            n_done += len(part)
            if progress is not None:
                progress(None, f"sequence (exact): {n_done} orders evaluated")
    return best, worst, best_v, worst_v, n_done, True
