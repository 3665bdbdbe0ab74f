"""Out-of-sample validation of a recommended order, on draws the search never saw.

The search scores orders on the objective's draws (stream 0). Here the recommended
order, the balance-only order and a sample of the random balanced orders are scored
again on :data:`N_SETS` fresh draw sets (streams ``FRESH_STREAM + i`` of the same
objective, each of the objective's ``n`` draws):

- per set, the objective's statistic (e.g. the worst of 20 draws, max over EOs): the
  fresh figure of each order, its mean over the sets with a 95 % confidence interval
  (Student t over the sets), and the recommendation's percentile among the random
  orders per set;
- per draw, as one possible true disc (the measured deviations plus the measurement
  error, which follows the blade): the nominal response of each order built from the
  measured values. The probability that the recommendation responds less than
  balance-only (and than the median random balanced order) on the true disc is the
  share of the ``N_SETS * n`` draws where it does (ties count one half), with a 95 %
  Wilson interval. Below :data:`P_BETTER` the recommendation is not better than
  balance-only, and balance-only is what the sheet gives.

A nominal objective has no measurement uncertainty: the one "true disc" is the
measured one and the probabilities are 0, 1/2 or 1.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special

import objectives as _objectives
from patopt.engine.response import amplification

__all__ = [
    "validate",
    "N_SETS",
    "N_RANDOM_FRESH",
    "N_RANDOM_FRESH_LARGE",
    "LARGE_DISC",
    "n_random_fresh",
    "P_BETTER",
    "FRESH_STREAM",
    "wilson",
    "median_interval",
]

#: Fresh draw sets (like 10 fresh seeds of the objective).
N_SETS = 10
#: Random balanced orders (the first of the random baseline) scored on the fresh draws.
#: 50, not 100: at 100 they were a quarter of the 26-blade example's engine solves (each is
#: scored on every fresh draw); the median of the random orders' fresh figure carries its
#: distribution-free 95 % interval over the orders (``random_median_orders_ci95``).
N_RANDOM_FRESH = 50
#: Above this many blades the figures outside the search score fewer random orders
#: (:data:`N_RANDOM_FRESH_LARGE` here, ``N_RANDOM_LARGE`` in the random baseline): each
#: (order, draw) costs the engine about 0.4 ms of CPU at 26 blades and 6.5 ms at 92, so at
#: 92 blades the 52 orders x 200 fresh draws of the validation alone took about 70 s of
#: CPU. Up to this size nothing changes.
LARGE_DISC = 26
#: Random orders re-scored on the fresh draws above :data:`LARGE_DISC` blades (the first
#: of the random baseline): their median's distribution-free 95 % interval goes from the
#: 18th..33rd of 50 sorted values (coverage 0.967) to the 8th..18th of 25 (0.957): 1.9
#: times wider on an untuned 60-blade set (0.0177 -> 0.0330 around 1.59), for half the
#: validation's CPU; the per-set percentile moves in steps of 4 points instead of 2.
N_RANDOM_FRESH_LARGE = 25
#: The recommendation must beat balance-only on the true disc with this probability.
P_BETTER = 0.8
#: First fresh stream of the objective's draws (the search uses 0, spares 1).
FRESH_STREAM = 100


def n_random_fresh(n_blades: int) -> int:
    """Random orders :func:`validate` re-scores for a disc of ``n_blades`` blades:
    :data:`N_RANDOM_FRESH` up to :data:`LARGE_DISC` blades, else
    :data:`N_RANDOM_FRESH_LARGE`."""
    return N_RANDOM_FRESH if int(n_blades) <= LARGE_DISC else N_RANDOM_FRESH_LARGE


def wilson(k: float, n: int, z: float = 1.959963984540054) -> list:
    """95 % Wilson score interval of a proportion ``k / n``, as ``[low, high]``."""
    if n == 0:
        return [0.0, 1.0]
    ph = k / n
    den = 1 + z * z / n
    mid = (ph + z * z / (2 * n)) / den
    half = z * math.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n)) / den
    return [max(0.0, mid - half), min(1.0, mid + half)]


def _mean_ci(x) -> dict:
    x = np.asarray(x, dtype=float)
    m = float(x.mean())
    if len(x) < 2:
        return {"mean": m, "ci95": [m, m]}
    half = float(special.stdtrit(len(x) - 1, 0.975) * x.std(ddof=1) / math.sqrt(len(x)))
    return {"mean": m, "ci95": [m - half, m + half]}


def _fresh_draws(objective, n_blades):
    """The fresh draws, shape (n_sets, n_draws, N), or None for a nominal objective."""
    if not isinstance(objective, _objectives.Perturbed):
        return None
    return np.stack([objective.fresh(FRESH_STREAM + i).draws(n_blades) for i in range(N_SETS)])


def _true_response(p, orders, delta, chunk=8192):
    """Nominal AF per EO of each order on each true disc, shape (O, R, n_eo)."""
    n_o, n = orders.shape
    r = delta.shape[0]
    batch = p.d[orders][:, None, :] + delta[:, orders].transpose(1, 0, 2)  # (O, R, N)
    batch = batch.reshape(-1, n)
    out = []
    for k in range(0, len(batch), chunk):
        af = amplification(p.model, batch[k : k + chunk], p.eos, band=p.f.band)
        out.append(np.atleast_2d(af).reshape(-1, len(p.eos)))
    return np.concatenate(out).reshape(n_o, r, len(p.eos))


def _binomial_half_quantile(q: float, n: int) -> int:
    """The ``q`` quantile of binomial(n, 1/2): the smallest k with P(X <= k) >= q
    (``scipy.stats.binom.ppf(q, n, 0.5)``, from :func:`scipy.special.bdtr`: scipy.stats
    costs a third of a second of the command's start-up)."""
    cdf = special.bdtr(np.arange(n + 1), n, 0.5)
    return int(np.searchsorted(cdf, q * (1.0 - 1e-12), side="left"))


def median_interval(x, level=0.95) -> list:
    """Distribution-free interval of the population median from the sample ``x``
    (order statistics ``k`` and ``n + 1 - k`` with ``k`` the binomial(n, 1/2) quantile),
    as ``[low, high]``; the sample's range below 6 values."""
    x = np.sort(np.asarray(x, dtype=float))
    n = len(x)
    if n == 0:
        return [math.nan, math.nan]
    k = _binomial_half_quantile((1.0 - level) / 2.0, n)  # 0-based: x[k - 1] ... x[n - k]
    if k < 1:
        return [float(x[0]), float(x[-1])]
    return [float(x[k - 1]), float(x[n - k])]


def _probability(a, b) -> dict:
    """P(a < b) over paired draws (ties one half) and its Wilson interval."""
    k = float(np.sum(a < b - 1e-12) + 0.5 * np.sum(np.abs(a - b) <= 1e-12))
    return {"p": k / len(a), "ci95": wilson(k, len(a)), "n": int(len(a))}


def validate(p, recommended, balance_only, random_orders, objective, seed, n_blades=None) -> dict:
    """The out-of-sample figures of sequence.json's ``validation`` (module docstring).

    Parameters
    ----------
    p : sequencing problem (``patopt.sequencing.search._Problem``)
    recommended, balance_only : ndarray of int, shape (N,)
    random_orders : ndarray of int, shape (K, N)
        The random baseline's balanced orders; the first :func:`n_random_fresh` (of
        ``p.n``) are used.
    objective : objectives.Nominal or objectives.Perturbed
    seed : int
        Recorded only (the fresh draws come from the objective's own seed).
    n_blades : int, optional
        Blades the orders index (default ``p.n``; more when spares join the pool).

    Returns
    -------
    dict
    """
    n = p.n
    rnd = np.asarray(random_orders, dtype=int).reshape(-1, n)[: n_random_fresh(n)]
    orders = np.vstack([recommended, balance_only, rnd])
    draws = _fresh_draws(objective, n if n_blades is None else int(n_blades))
    if draws is None:
        n_sets, n_draws = 1, 1
        delta = np.zeros((1, len(p.d)))
    else:
        n_sets, n_draws = draws.shape[:2]
        delta = draws.reshape(-1, n)
    af = _true_response(p, orders, delta)  # (O, R, n_eo)
    if draws is None:
        stat = af[:, :, :]  # (O, 1, n_eo): the nominal AF is the statistic
    else:
        per = af.reshape(len(orders) * n_sets, n_draws, len(p.eos))
        stat = objective._statistic_of(per).reshape(len(orders), n_sets, len(p.eos))
    stat = p.f.aggregate(stat.reshape(-1, len(p.eos))).reshape(len(orders), n_sets)
    true = p.f.aggregate(af.reshape(-1, len(p.eos))).reshape(len(orders), -1)  # (O, R)
    rec, bal = stat[0], stat[1]
    has_random = len(rnd) > 0
    med = np.median(stat[2:], axis=0) if has_random else np.full(n_sets, np.nan)
    pct = (
        [100.0 * float(np.mean(stat[2:, i] < rec[i])) for i in range(n_sets)] if has_random else []
    )
    p_bal = _probability(true[0], true[1])
    out = {
        "n_sets": int(n_sets),
        "n_draws": int(n_draws),
        "frequency_uncertainty": float(objective.range) if draws is not None else 0.0,
        "n_random": int(len(rnd)),
        "streams": f"objective streams {FRESH_STREAM}..{FRESH_STREAM + n_sets - 1} "
        "(the search used stream 0)",
        "recommended": _mean_ci(rec),
        "balance_only": _mean_ci(bal),
        "random_median": _mean_ci(med) if has_random else None,
        "random_median_orders_ci95": (
            median_interval(stat[2:].mean(axis=1)) if has_random else None
        ),
        "gain_vs_balance_only": _mean_ci((bal - rec) / bal),
        "percentile": _mean_ci(pct) if pct else None,
        "percentile_sets": pct,
        "p_beats_balance_only": p_bal,
        "p_beats_random_median": (
            _probability(true[0], np.median(true[2:], axis=0)) if has_random else None
        ),
        "sets_beating_balance_only": int(np.sum(rec < bal)),
        "better_than_balance_only": bool(p_bal["p"] >= P_BETTER),
        "threshold": P_BETTER,
        "seed": int(seed),
    }
    if not out["better_than_balance_only"]:
        out["label"] = (
            f"not better than balance-only with {100 * P_BETTER:g} % probability "
            f"(P = {100 * p_bal['p']:.0f} %): balance-only is recommended"
        )
    return out
