"""The cheaper out-of-sample re-scoring: fewer random orders, with the median's interval
(and fewer still above 26 blades)."""

import numpy as np
from scipy import special, stats

import objectives
import patopt
from patopt.sequencing import blade_set
from patopt.sequencing.search import N_RANDOM, N_RANDOM_LARGE
from patopt.sequencing.validation import (
    N_RANDOM_FRESH,
    N_RANDOM_FRESH_LARGE,
    _binomial_half_quantile,
    median_interval,
)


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
    for n in range(0, 801):
        for q in (0.005, 0.025, 0.05):
            assert _binomial_half_quantile(q, n) == int(stats.binom.ppf(q, n, 0.5)), (n, q)
    for df in (1, 2, 9, 49, 199):
        assert abs(special.stdtrit(df, 0.975) - stats.t.ppf(0.975, df)) < 1e-12


def test_median_interval_covers_at_the_large_disc_count():
    """The same coverage by simulation for the 25 random orders re-scored above 26 blades
    (exact: 1 - 2 P(Bin(25, 1/2) <= 7) = 0.957), on a skewed population."""
    rng = np.random.default_rng(np.random.SeedSequence([21, 6]))
    n, sims = N_RANDOM_FRESH_LARGE, 4000
    hits = 0
    for _ in range(sims):
        lo, hi = median_interval(rng.lognormal(0.0, 1.0, size=n))
        hits += lo <= 1.0 <= hi  # the lognormal(0, 1) median is 1
    exact = 1.0 - 2.0 * stats.binom.cdf(7, 25, 0.5)
    assert n == 25 and abs(exact - 0.957) < 1e-3
    assert abs(hits / sims - exact) < 4 * np.sqrt(exact * (1 - exact) / sims)


def test_fewer_random_orders_only_above_26_blades():
    """26 blades keep 200 random orders in the baseline and 50 re-scored on fresh draws;
    27 blades score 100 and 25; on both, the sensitivity of ``why`` (through the AF-only
    engine path) equals central differences of the objective computed here with the full
    engine."""
    got = {}
    for n in (26, 27):
        rng = np.random.default_rng(n)
        rows = [(i + 2, {"serial": f"S{i:02d}", "deviation": repr(float(d))})
                for i, d in enumerate(rng.uniform(-0.02, 0.02, n))]  # fmt: skip
        model = patopt.LumpedDisc(
            n_blades=n, blade_mass=1.0, disc_mass=1.0, blade_stiffness=1.0,
            disc_stiffness=1.0, coupling_stiffness=0.05, loss_factor=0.01,
        )  # fmt: skip
        obj = objectives.Perturbed(n=2, range=0.004, seed=1, statistic="mean")
        res = patopt.sequence(
            model, blade_set(rows, n), [3], objective=obj, effort=0.02, exact=False, seed=1
        )
        got[n] = (res.baselines["random"]["n"], res.validation["n_random"])
        order = [int(x[1:]) for x in res.order]  # serial S07 is blade 7
        d, delta = np.array(res.deviations), obj.draws(n)[:, order]  # draws follow blades
        h = 1e-4 * np.eye(n)

        def objective(dev, delta=delta, model=model, n=n):  # mean of the draws (one EO)
            batch = (dev[:, None, :] + delta[None]).reshape(-1, n)
            af = patopt.forced_response(model, batch, [3]).amplification.reshape(len(dev), -1)
            return af.mean(axis=1)

        central = (objective(d + h) - objective(d - h)) / 2e-4
        sens = np.array(res.why["sensitivity"])
        assert np.abs(sens - central).max() <= 1e-6 * np.abs(central).max(), n
    assert got == {26: (N_RANDOM, N_RANDOM_FRESH), 27: (N_RANDOM_LARGE, N_RANDOM_FRESH_LARGE)}
