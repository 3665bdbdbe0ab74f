"""Static balance of a blade order: unbalance, O(1) swap updates, repair, balance-only search.

An order is an integer array ``order`` of shape (N,): slot j holds blade ``order[j]``
(slots numbered 0..N-1 as everywhere in patopt, slot j at angle ``2 pi j / N``). The
residual static unbalance is the complex number::

    U = sum_j w[order[j]] z_j + U_disc,     z_j = exp(i 2 pi j / N)

and its magnitude ``|U|`` is what a balance limit bounds. Swapping the blades in slots
a and b changes U by ``(w[order[b]] - w[order[a]]) (z_a - z_b)``: O(1) per move, so
every pairwise swap of an order is scored in one (N, N) array operation.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "slot_phasors",
    "unbalance",
    "swap_deltas",
    "repair",
    "balance_search",
    "fixed_opposition",
    "weight_margin",
]


@lru_cache(maxsize=64)
def _phasors(n_blades: int) -> np.ndarray:
    z = np.exp(2j * np.pi * np.arange(n_blades) / n_blades)
    z.setflags(write=False)
    return z


def slot_phasors(n_blades: int) -> np.ndarray:
    """``z_j = exp(i 2 pi j / N)``, shape (N,) complex (read-only)."""
    return _phasors(int(n_blades))


def unbalance(weights, order, disc=0j) -> np.ndarray:
    """Complex residual unbalance of one order (N,) or a batch (B, N) of orders.

    Parameters
    ----------
    weights : array_like, shape (N,)
        Moment weight of each blade (canonical blade index).
    order : array_like of int, shape (N,) or (B, N)
        Slot j holds blade ``order[..., j]``.
    disc : complex
        The disc's own unbalance, same unit.

    Returns
    -------
    complex or ndarray of complex, shape (B,)
    """
    w = np.asarray(weights, dtype=float)
    order = np.asarray(order)
    z = slot_phasors(order.shape[-1])
    return w[order] @ z + disc


def swap_deltas(weights, order) -> np.ndarray:
    """Change of U for swapping every pair of slots: ``D[a, b]``, shape (N, N) complex."""
    w = np.asarray(weights, dtype=float)[np.asarray(order)]
    z = slot_phasors(len(w))
    return (w[None, :] - w[:, None]) * (z[:, None] - z[None, :])


def repair(weights, order, limit, disc=0j, movable=None, deviations=None, max_swaps=None):
    """Greedy swaps until ``|U| <= limit``; the order is returned unchanged if it complies.

    Each step takes, among the swaps of two movable slots that reach the limit, the one
    that exchanges the two most similar blades (smallest ``|d_a - d_b|``, so the forced
    response changes least); when no single swap reaches it, the swap that lowers |U|
    most. Deterministic.

    Parameters
    ----------
    weights : ndarray, shape (N,)
    order : ndarray of int, shape (N,)
    limit : float
    disc : complex
    movable : ndarray of bool, shape (N,), optional
        Slots whose blade may move (default: all).
    deviations : ndarray, shape (N,), optional
        Blade deviations (canonical index), for the tie-break; default: none.
    max_swaps : int, optional
        Default N.

    Returns
    -------
    order : ndarray of int, shape (N,)
    ok : bool
        Whether the limit is met.
    """
    order = np.array(order)
    n = len(order)
    u = unbalance(weights, order, disc)
    if abs(u) <= limit:
        return order, True
    if movable is None:
        movable = np.ones(n, bool)
    pair_ok = movable[:, None] & movable[None, :]
    np.fill_diagonal(pair_ok, False)
    for _ in range(max_swaps or n):
        new = np.abs(u + swap_deltas(weights, order))
        new = np.where(pair_ok, new, np.inf)
        hits = new <= limit
        if hits.any():
            if deviations is None:
                cost = np.where(hits, new, np.inf)
            else:
                d = np.asarray(deviations)[order]
                cost = np.where(hits, np.abs(d[:, None] - d[None, :]), np.inf)
            a, b = np.unravel_index(np.argmin(cost), cost.shape)
        else:
            a, b = np.unravel_index(np.argmin(new), new.shape)
            if new[a, b] >= abs(u):
                return order, False
        u = u + swap_deltas(weights, order)[a, b]
        order[[a, b]] = order[[b, a]]
        if abs(u) <= limit:
            return order, True
    return order, abs(u) <= limit


def _double_swap(weights, order, u, ia, ib):
    """The best pair of disjoint swaps (a nearest-neighbour query on the swap deltas).

    Returns ``(value, (a, b), (c, d))`` or None; ``value`` is the new |U|.
    """

    d = swap_deltas(weights, order)[ia, ib]
    pts = np.column_stack([d.real, d.imag])
    tree = cKDTree(pts)
    target = -(u + d)
    dist, idx = tree.query(np.column_stack([target.real, target.imag]), k=min(8, len(d)))
    dist, idx = np.atleast_2d(dist), np.atleast_2d(idx)
    best = None
    for i in np.argsort(dist[:, 0]):
        if best is not None and dist[i, 0] >= best[0]:
            break
        for dj, j in zip(dist[i], idx[i]):
            if {ia[i], ib[i]} & {ia[j], ib[j]}:
                continue
            if best is None or dj < best[0]:
                best = (float(dj), (ia[i], ib[i]), (ia[j], ib[j]))
            break
    return best


def _descend(weights, order, disc, pair_ok):
    """Pairwise-swap descent of |U| to a local minimum, then pairs of disjoint swaps."""
    u = unbalance(weights, order, disc)
    ia, ib = np.nonzero(np.triu(pair_ok, 1))
    while True:
        d = swap_deltas(weights, order)
        new = np.where(pair_ok, np.abs(u + d), np.inf)
        a, b = np.unravel_index(np.argmin(new), new.shape)
        if new[a, b] < abs(u) * (1 - 1e-12):
            u = u + d[a, b]
            order[[a, b]] = order[[b, a]]
            continue
        two = _double_swap(weights, order, u, ia, ib) if len(ia) > 1 else None
        if two is None or not two[0] < abs(u) * (1 - 1e-12):
            return order, abs(u)
        for a, b in two[1:]:
            u = u + swap_deltas(weights, order)[a, b]
            order[[a, b]] = order[[b, a]]


def balance_search(weights, start, disc=0j, movable=None, restarts=8, seed=0):
    """The best-balanced order found by multi-start steepest pairwise-swap descent.

    Parameters
    ----------
    weights : ndarray, shape (N,)
    start : ndarray of int, shape (N,)
        A first order (its fixed slots define the fixed blades).
    disc : complex
    movable : ndarray of bool, shape (N,), optional
    restarts : int
        Random restarts after the descent from ``start``.
    seed : int or numpy.random.SeedSequence

    Returns
    -------
    order : ndarray of int, shape (N,)
    residual : float
        Its |U|.
    """
    start = np.array(start)
    n = len(start)
    if movable is None:
        movable = np.ones(n, bool)
    pair_ok = movable[:, None] & movable[None, :]
    np.fill_diagonal(pair_ok, False)
    rng = np.random.default_rng(seed)
    free = np.flatnonzero(movable)
    if len(free) < 2:
        return start, float(abs(unbalance(weights, start, disc)))
    best, best_u = _descend(weights, start.copy(), disc, pair_ok)
    for _ in range(restarts):
        o = start.copy()
        o[free] = rng.permutation(o[free])
        o, r = _descend(weights, o, disc, pair_ok)
        if r < best_u:
            best, best_u = o, r
    return best, float(best_u)


def fixed_opposition(weights) -> np.ndarray:
    """The classic hand method: heaviest blade in slot 0, the next opposite, then at 90
    degrees and 270 degrees, and so on (pairs of consecutive weights in opposite slots,
    the pairs spread around the disc in bit-reversal order).

    Parameters
    ----------
    weights : ndarray, shape (N,)

    Returns
    -------
    ndarray of int, shape (N,)
        The order (slot j holds blade ``order[j]``).
    """
    w = np.asarray(weights, dtype=float)
    n = len(w)
    half = n // 2
    # the pairs' first slots in a spreading order: 0, then 1/2, 1/4, 3/4, ... of the
    # half circle (van der Corput), i.e. 0, 90, 45, 135 degrees ...
    spread, k = [], 0
    while len(spread) < half and k < 64 * (half + 1):
        x, f, v = k, 0.5, 0.0
        while x:
            v += f * (x & 1)
            x >>= 1
            f /= 2
        s = int(v * half)
        if s not in spread:
            spread.append(s)
        k += 1
    spread += [s for s in range(half) if s not in spread]
    slots = []
    for s in spread:
        slots += [s, s + half]
    if n % 2:
        slots.append(n - 1)
    heavy = np.argsort(-w, kind="stable")
    order = np.empty(n, dtype=int)
    order[np.array(slots)] = heavy
    return order


def weight_margin(weights, uncertainty: float, quantile: float = 0.95) -> float:
    """Margin for relative moment-weight errors ``U(-u, u)`` per blade.

    The unbalance error ``sum_j e_j w_j z_j`` with independent ``e_j ~ U(-u, u)`` is
    nearly circular normal with ``sigma^2 = u^2 / 6 * sum w_j^2``; its ``quantile``
    magnitude is ``sigma sqrt(-2 ln(1 - quantile))`` (Rayleigh). A limit met with this
    margin holds with at least that probability under the weight errors.
    """
    w = np.asarray(weights, dtype=float)
    sigma = uncertainty * np.sqrt(np.sum(w**2) / 6.0)
    return float(sigma * np.sqrt(-2.0 * np.log(1.0 - quantile)))
