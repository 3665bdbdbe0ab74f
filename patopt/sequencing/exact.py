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

import numba
import numpy as np

from patopt.engine.response import forced_response
from patopt.sequencing.balance import unbalance

__all__ = [
    "ExactPlan",
    "pruned_best",
    "bound_grid",
    "PRUNED_PER_BLADE",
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
        Order evaluations the enumeration may spend (with ``pruned``: feasible orders
        the pruned scan may bound).
    reason : str
    pruned : bool
        True: a bound-pruned enumeration (:func:`pruned_best`: the best proven, the
        worst not); False: every feasible order evaluated (best and worst proven).
    """

    enumerate: bool
    n_distinct: int
    n_feasible: int | None
    budget: int
    reason: str
    pruned: bool = False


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


def plan(p, budget: int, rng, pruned_budget: int = 0, prefer_pruned: bool = False) -> ExactPlan:
    """Decide whether to enumerate ``p`` (a sequencing problem) within ``budget`` evaluations.

    Without a binding limit the count is ``n_distinct``; with one, the feasible share is
    first estimated from random orders, and the orders are generated and counted only
    when the estimate is within twice the budget and generation stays below
    :data:`GENERATE_CAP`. When that says no, a bound-pruned enumeration
    (:func:`pruned_best`) is planned if the problem allows one (the incremental
    evaluator's model, a nominal objective aggregated by the max over the EOs, at most
    :data:`PRUNED_GENERATE_CAP` distinct orders) and its estimated feasible orders are
    at most ``pruned_budget``. With
    ``prefer_pruned`` (no worst order asked for), the pruned enumeration is planned first
    when it applies to at least :data:`PRUNED_PREFER` estimated feasible orders (it costs
    a few percent of the plain one there: 0.8 s of CPU against 11-16 s at N = 11 tight).
    """
    if prefer_pruned and pruned_budget > 0:
        first = _pruned_plan(p, pruned_budget, rng, PRUNED_PREFER)
        if first is not None and first.enumerate:
            return first
    out = _plain_plan(p, budget, rng)
    if out.enumerate or pruned_budget <= 0:
        return out
    pruned = _pruned_plan(p, pruned_budget, rng)
    if pruned is None:
        return out
    if pruned.enumerate:
        return pruned
    return ExactPlan(
        False, out.n_distinct, out.n_feasible, out.budget, f"{out.reason}; {pruned.reason}"
    )


def _pruned_plan(p, budget, rng, at_least=0):
    """The plan of a bound-pruned enumeration (``enumerate`` False, with how many times
    its budget it would need in ``reason``, when its estimated feasible orders exceed
    ``budget`` or are fewer than ``at_least``), or None when it does not apply."""
    total = n_distinct(len(p.free), p.symmetries)
    small = len(p.free) < 4  # nothing to prune
    if small or p.bounds is None or p.f.delta is not None or total > PRUNED_GENERATE_CAP:
        return None
    if p.f.objective.aggregate != "max":  # the bound is a max over the EOs: not one of a mean
        return None
    est = float(total)
    if math.isfinite(p.eff):
        sample = np.array([p.random_order(rng) for _ in range(SHARE_SAMPLE)])
        est = total * float(np.mean(np.abs(unbalance(p.w, sample, p.disc)) <= p.eff))
    if est > budget or est < at_least:
        why = f"about {est:.0f} feasible orders: {est / budget:.2g} times what a bound-pruned"
        why += f" enumeration may bound at this effort ({budget})"
        return ExactPlan(False, total, None, budget, why)
    reason = f"about {est:.0f} feasible orders: bound-pruned enumeration (best proven)"
    return ExactPlan(True, total, None, budget, reason, pruned=True)


def _plain_plan(p, budget, rng) -> ExactPlan:
    """:func:`plan` without the pruned enumeration."""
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


# -- bound-pruned enumeration ---------------------------------------------------------

#: Feasible orders per blade at ``effort = 1`` that a bound-pruned enumeration
#: (:func:`pruned_best`) may scan: each is bounded (about 4 us of CPU at N = 12) and only
#: the few whose bound is below the incumbent are evaluated exactly. 200,000 per blade
#: takes the 1.2-1.4 M feasible orders of a tight 12-blade disc (3 % of 39.9 M).
PRUNED_PER_BLADE = 200_000
#: At most this many distinct orders (before the balance limit) are generated by the
#: pruned scan (11! = 39,916,800: N = 12 under rotation); beyond it the search runs.
PRUNED_GENERATE_CAP = 40_000_000
#: Without a worst order to prove, the pruned enumeration replaces the plain one from
#: this many estimated feasible orders on (below, the plain one costs under about 5 s).
PRUNED_PREFER = 50_000
#: Frequencies of the bound grid (spread over the range of the peak frequencies of random
#: orders): a 12-blade sample lost at most 2.3 % of the AF at 16, 0.5 % at 32.
BOUND_FREQUENCIES = 32
#: Random orders whose peak frequencies span the bound grid.
GRID_SAMPLE = 128
#: A bound counts as above the incumbent only beyond this relative margin (the exact
#: engine's peak accuracy is a few 1e-10).
BOUND_MARGIN = 1e-8
#: Survivors (bound below the incumbent) evaluated exactly per engine call, best bound first.
SURVIVOR_BATCH = 64


@numba.njit(cache=True)
def _leaf_bound(order, k0, cols, zm, uval, force, tuned2, thr2, a, x):
    """``(max |x|^2 / tuned^2, k)`` of one order over the grid frequencies, stopping at
    the first frequency ``k`` whose value exceeds ``thr2`` (starting at ``k0``)."""
    n = order.shape[0]
    kk_n, n_e = cols.shape[0], force.shape[0]
    best = 0.0
    for kk in range(kk_n):
        k = (k0 + kk) % kk_n
        for i in range(n):
            for j in range(n):
                a[i, j] = cols[k, i - j + n]  # circulant: cols[k, q + n] = column q mod n
            a[i, i] -= zm[k] * uval[order[i]]
        for e in range(n_e):
            for i in range(n):
                x[e, i] = force[e, i]
        for c in range(n):  # LU with partial pivoting, applied to the right-hand sides
            piv, pm = c, a[c, c].real ** 2 + a[c, c].imag ** 2
            for r in range(c + 1, n):
                v = a[r, c].real ** 2 + a[r, c].imag ** 2
                if v > pm:
                    piv, pm = r, v
            if piv != c:
                for j in range(c, n):
                    t = a[c, j]
                    a[c, j] = a[piv, j]
                    a[piv, j] = t
                for e in range(n_e):
                    t = x[e, c]
                    x[e, c] = x[e, piv]
                    x[e, piv] = t
            inv = 1.0 / a[c, c]
            for r in range(c + 1, n):
                g = a[r, c] * inv
                for j in range(c + 1, n):
                    a[r, j] -= g * a[c, j]
                for e in range(n_e):
                    x[e, r] -= g * x[e, c]
        for e in range(n_e):
            for i in range(n - 1, -1, -1):
                s = x[e, i]
                for j in range(i + 1, n):
                    s -= a[i, j] * x[e, j]
                x[e, i] = s / a[i, i]
                v = (x[e, i].real ** 2 + x[e, i].imag ** 2) / tuned2[e]
                if v > best:
                    best = v
        if best > thr2:
            return best, k
    return best, k0


@numba.njit(cache=True)
def _scan_block(head, u_head, items, slots, table, w, ph, eff, reflect, grid, thr2, k0):
    """Every order ``head`` with ``items`` permuted over ``slots`` (the rows of ``table``):
    those within the balance limit ``eff`` (and, with ``reflect``, canonical) are bounded
    and kept when their bound is at most ``thr2`` (squared, AF units).

    Returns ``(n_feasible, survivors (M, N), bounds (M,) (AF), k0)``."""
    cols, zm, uval, force, tuned2 = grid
    n, s = head.shape[0], slots.shape[0]
    out = np.empty((table.shape[0], n), np.int64)
    lb = np.empty(table.shape[0])
    a = np.empty((n, n), np.complex128)
    x = np.empty((force.shape[0], n), np.complex128)
    order = head.copy()
    part = np.empty(s + 1, np.complex128)  # part[j]: U of the head and suffix slots < j
    part[0] = u_head
    eff2 = eff * eff if eff >= 0 else -1.0
    n_feas, m = 0, 0
    for r in range(table.shape[0]):
        # the rows are in lexicographic order: only the slots from the first change on
        j0 = 0
        if r > 0:
            while table[r, j0] == table[r - 1, j0]:
                j0 += 1
        for j in range(j0, s):
            b = items[table[r, j]]
            order[slots[j]] = b
            part[j + 1] = part[j] + w[b] * ph[slots[j]]
        u = part[s]
        if u.real * u.real + u.imag * u.imag > eff2 or (reflect and order[1] >= order[n - 1]):
            continue
        n_feas += 1
        v, k0 = _leaf_bound(order, k0, cols, zm, uval, force, tuned2, thr2, a, x)
        if v <= thr2:
            out[m] = order
            lb[m] = np.sqrt(v)
            m += 1
    return n_feas, out[:m], lb[:m], k0


def bound_grid(p, rng, n_freq=None):
    """The bound grid of a problem: ``(cols, zm, u, force, tuned2)`` for
    :func:`_scan_block`.

    ``cols`` (K, 2N) complex: the first column of the circulant ``G0(z_k)^-1`` of the
    condensed blade system (:class:`~patopt.sequencing.incremental.SwapEvaluator`),
    written twice so that column ``q mod N`` is ``cols[k, q + N]``; ``zm`` (K,):
    ``z_k m_b`` (``z = w^2``); ``u`` (N,): the mass changes of the blades; ``force``
    (E, N): the engine-order forces; ``tuned2`` (E,): the squared tuned peaks.

    ``n_freq`` frequencies spread evenly over the range of the blade peak frequencies of
    :data:`GRID_SAMPLE` random orders, widened by a half-power width (default: a quarter
    of a half-power width ``eta w`` apart, at least :data:`BOUND_FREQUENCIES` and at
    most 128; the lumped discs of the hit-rate table get 32-36, a fan with loss factor
    0.003 more). Any real frequency gives a valid lower bound (the response there
    is at most the peak); the grid only decides how tight it is.
    """
    ev = p.bounds.ev
    sample = np.array([p.random_order(rng) for _ in range(GRID_SAMPLE)])
    res = forced_response(p.model, p.d[sample], p.eos)
    bw = np.asarray(res.blade_peak_frequency)
    lo, hi = float(bw.min()), float(bw.max())
    eta = float(np.imag(ev.poles).max() / np.real(ev.poles).max())
    lo, hi = lo * (1 - eta / 2), hi * (1 + eta / 2)
    if n_freq is None:  # at least BOUND_FREQUENCIES, a quarter of a half-power width apart
        n_freq = int(np.clip(np.ceil(np.log(hi / lo) / (eta / 4)), BOUND_FREQUENCIES, 128))
    z = np.linspace(lo, hi, int(n_freq)) ** 2
    col = ev._columns(z)[0]  # (K, N): column q of the circulant, q = 0..N-1
    cols = np.ascontiguousarray(np.concatenate([col, col], axis=1))  # q + N for q < 0
    force = np.ascontiguousarray(ev.force.T)
    u = ev.values(p.d)
    return cols, np.ascontiguousarray(z * ev.mbb), u, force, np.asarray(ev.tuned) ** 2


def _survivors(p, surv, lb, best, best_v):
    """Evaluate the survivors of a block exactly, best bound first, until the next bound is
    above the incumbent. Returns ``(best, best_v, n_evaluated)``."""
    f = p.f
    idx = np.argsort(lb, kind="stable")
    n_done = 0
    for k in range(0, len(idx), SURVIVOR_BATCH):
        part = idx[k : k + SURVIVOR_BATCH]
        if lb[part[0]] > best_v * (1.0 + BOUND_MARGIN):
            break
        vals = f.aggregate(f.per_eo(surv[part]))
        f.n_evaluations += len(part)
        n_done += len(part)
        j = int(np.argmin(vals))
        if vals[j] < best_v:
            best, best_v = surv[part[j]].copy(), float(vals[j])
    return best, best_v, n_done


def pruned_best(p, start, start_value, rng, progress=None, cancel=None):
    """The proven best feasible order of ``p`` by a bound-pruned enumeration.

    Every distinct order is generated (blocks of ``8!`` under each prefix, compiled) and
    checked against the balance limit; each feasible one gets the exact lower bound of
    its AF on a frequency grid (:func:`bound_grid`: the largest blade response there,
    over the engine orders, divided by the tuned peak: the peak is at least that). An
    order whose bound is above the incumbent (the best exact value so far, first
    ``start_value`` of ``start``) cannot be the best and is skipped; the others are
    evaluated by the exact engine. The best is therefore the one a full enumeration
    returns (up to ties). Needs the incremental evaluator's model
    (``p.bounds`` not None) and a nominal objective (``p.f.delta`` None).

    Returns
    -------
    best : ndarray of int, shape (N,)
    best_value : float
    n_feasible : int
        Distinct orders within the limit (all generated, all bounded).
    n_exact : int
        Orders evaluated exactly.
    complete : bool
        False when cancelled (the best so far, not proven).
    """
    grid = bound_grid(p, rng)
    n = p.n
    items, slots = np.sort(p.base[p.free]), np.asarray(p.free)
    if "rotation" in p.symmetries:
        items, slots = items[1:], np.arange(1, n)
    m = len(items)
    s = min(m, _SUFFIX)
    table = _perm_table(s)
    reflect = "reflection" in p.symmetries and n >= 3
    w = np.zeros(n) if p.w is None else np.asarray(p.w, dtype=float)
    ph = np.exp(2j * np.pi * np.arange(n) / n)
    eff = float(p.eff)
    best, best_v = np.asarray(start).copy(), float(start_value)
    n_feas = n_exact = k0 = 0
    head_slots = np.setdiff1d(np.arange(n), slots[m - s :])
    for i, prefix in enumerate(itertools.permutations(range(m), m - s)):
        if cancel is not None and cancel.is_set():
            return best, best_v, n_feas, n_exact, False
        head = np.asarray(p.base).copy()
        head[slots[: m - s]] = items[list(prefix)]
        u_head = complex(p.disc) + complex(w[head[head_slots]] @ ph[head_slots])
        rest = items[np.delete(np.arange(m), list(prefix))]
        thr2 = (best_v * (1.0 + BOUND_MARGIN)) ** 2
        nf, surv, lb, k0 = _scan_block(
            head, u_head, rest, slots[m - s :], table, w, ph, eff, reflect, grid, thr2, k0
        )
        n_feas += nf
        if len(surv):
            best, best_v, k = _survivors(p, surv, lb, best, best_v)
            n_exact += k
        if progress is not None and i % 50 == 0:
            progress(None, f"sequence (pruned enumeration): {n_feas} feasible orders bounded")
    return best, best_v, n_feas, n_exact, True
