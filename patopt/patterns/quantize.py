"""Optimal quantisation of a pattern to k blade types (an exact 1-D dynamic programme)."""

from __future__ import annotations

import numpy as np

__all__ = ["quantize", "count_blade_types"]

ERRORS = ("l2", "max")


def count_blade_types(deviations, resolution: float = 1e-4) -> int:
    """Number of distinct blade types: distinct deviations at a manufacturing resolution.

    Deviations are rounded to multiples of ``resolution`` (a fraction; 1e-4 = 0.01 %).
    """
    d = np.asarray(deviations, dtype=float)
    if resolution <= 0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    return int(np.unique(np.round(d / resolution)).size)


def quantize(deviations, k: int, error: str = "l2") -> np.ndarray:
    """Quantise a pattern to at most ``k`` blade types, optimally.

    Chooses k levels and assigns every blade to one of them so that the error between
    the pattern and its quantised version is minimal: the sum of squared differences
    (``error="l2"``, optimal levels are cluster means) or the largest absolute
    difference (``"max"``, optimal levels are cluster mid-ranges). In one dimension an
    optimal clustering consists of contiguous runs of the sorted values, so an exact
    dynamic programme over the sorted values finds it in O(k n^2).

    Parameters
    ----------
    deviations : array_like, shape (N,)
    k : int
        Number of blade types, >= 1.
    error : {"l2", "max"}

    Returns
    -------
    ndarray, shape (N,)
        The quantised deviations, in slot order, with at most k distinct values.
    """
    d = np.asarray(deviations, dtype=float)
    if d.ndim != 1 or d.size == 0:
        raise ValueError(f"deviations must be a non-empty 1-D pattern, got shape {d.shape}")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"k (blade types) must be an integer >= 1, got {k!r}")
    if error not in ERRORS:
        raise ValueError(f"error must be one of {ERRORS}, got {error!r}")
    order = np.argsort(d, kind="stable")
    x = d[order]
    n = x.size
    k = min(int(k), int(np.unique(x).size))
    # cost[i, j]: error of one level for the sorted run x[i..j] inclusive
    c1 = np.r_[0.0, np.cumsum(x)]
    c2 = np.r_[0.0, np.cumsum(x * x)]
    i, j = np.triu_indices(n)
    cost = np.full((n, n), np.inf)
    if error == "l2":
        cnt = j - i + 1
        s = c1[j + 1] - c1[i]
        cost[i, j] = np.maximum(c2[j + 1] - c2[i] - s * s / cnt, 0.0)
    else:
        cost[i, j] = (x[j] - x[i]) / 2.0
    combine = np.add if error == "l2" else np.maximum
    # best[m, j]: optimal error of x[0..j] with m+1 levels; arg: start of the last run
    best = np.full((k, n), np.inf)
    arg = np.zeros((k, n), dtype=int)
    best[0] = cost[0]
    for m in range(1, k):
        # last run x[s..j] for s in 1..j, previous runs x[0..s-1] with m levels
        cand = combine(best[m - 1][None, :-1], cost[1:, :].T)  # (j, s-1)
        cand = np.where(np.tril(np.ones((n, n - 1), dtype=bool), -1), cand, np.inf)
        arg[m] = np.argmin(cand, axis=1) + 1
        best[m] = cand[np.arange(n), arg[m] - 1]
        best[m, 0] = np.inf
    m = int(np.argmin(best[:, n - 1]))  # fewer levels can tie (duplicates)
    q = np.empty(n)
    end = n - 1
    while m >= 0:
        start = arg[m, end] if m > 0 else 0
        run = x[start : end + 1]
        q[start : end + 1] = run.mean() if error == "l2" else (run[0] + run[-1]) / 2.0
        end = start - 1
        m -= 1
    out = np.empty(n)
    out[order] = q
    return out
