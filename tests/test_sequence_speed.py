"""The cheaper out-of-sample re-scoring: fewer random orders, with the median's interval."""

import numpy as np
from scipy import stats

from patopt.sequencing.validation import N_RANDOM_FRESH, median_interval


def test_median_interval_covers_the_population_median():
    """Coverage of the order-statistic interval by simulation (an exponential population,
    median log 2): for n = 50 the exact coverage is 1 - 2 P(Bin(50, 1/2) <= 17) = 0.967."""
    rng = np.random.default_rng(np.random.SeedSequence([21, 5]))
    n, sims = N_RANDOM_FRESH, 4000
    hits = 0
    for _ in range(sims):
        lo, hi = median_interval(rng.exponential(size=n))
        hits += lo <= np.log(2.0) <= hi
    exact = 1.0 - 2.0 * stats.binom.cdf(17, 50, 0.5)
    assert abs(exact - 0.967) < 1e-3
    assert abs(hits / sims - exact) < 4 * np.sqrt(exact * (1 - exact) / sims)


def test_median_interval_small_and_sorted():
    assert median_interval([3.0, 1.0, 2.0]) == [1.0, 3.0]  # too few: the range
    lo, hi = median_interval(np.arange(100.0))
    assert lo < 49.5 < hi and lo == 39.0 and hi == 60.0  # binomial(100, 1/2) 2.5 %: 40
    assert np.isnan(median_interval([])[0])


def test_binomial_quantile_matches_scipy_stats():
    """The median interval's order statistic (from scipy.special, so that the command does
    not import scipy.stats) equals scipy.stats' binomial quantile, and the t quantile of
    the sets' interval equals Student's."""
    from scipy import special

    from patopt.sequencing.validation import _binomial_half_quantile

    for n in range(0, 801):
        for q in (0.005, 0.025, 0.05):
            assert _binomial_half_quantile(q, n) == int(stats.binom.ppf(q, n, 0.5)), (n, q)
    for df in (1, 2, 9, 49, 199):
        assert abs(special.stdtrit(df, 0.975) - stats.t.ppf(0.975, df)) < 1e-12
