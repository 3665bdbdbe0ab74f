"""Statistics: fits, goodness of fit, confidence intervals, Monte Carlo and `patopt mc`."""

import numpy as np
import pandas as pd
import pytest
import scipy.stats as st
from conftest import ROOT, lumped, shipped_config_text

import patopt
from patopt.cli import main
from patopt.stats import (
    chi_square_test,
    exceedance,
    fit_all,
    fit_distribution,
    ks_test,
    moments,
    monte_carlo,
    sturges_bins,
)

KNOWN = {
    "gaussian": (st.norm, (1.2, 0.1)),
    "rayleigh": (st.rayleigh, (0.5, 0.3)),
    "gamma": (st.gamma, (4.0, 0.5, 0.2)),
    "beta": (st.beta, (2.0, 5.0, 0.5, 1.5)),
    "uniform": (st.uniform, (0.8, 0.6)),
    "weibull": (st.weibull_min, (2.5, 0.2, 0.5)),
    "gumbel_max": (st.gumbel_r, (1.5, 0.1)),
    "gumbel_min": (st.gumbel_l, (0.4, 0.05)),
}


@pytest.mark.parametrize("name", list(KNOWN))
def test_fits_recover_known_parameters(name):
    family, params = KNOWN[name]
    x = family(*params).rvs(20000, random_state=np.random.default_rng(len(name)))
    fit = fit_distribution(x, name)
    np.testing.assert_allclose(fit.params, params, rtol=0.08, atol=0.02)
    assert fit.ks_accept  # a sample of the distribution itself passes
    best = fit_all(x)[0]
    # the generating family (or one that contains it) fits best
    assert best.ks_statistic <= fit.ks_statistic + 1e-12


def test_ks_statistic_equals_scipy():
    rng = np.random.default_rng(0)
    x = rng.gamma(3.0, 0.2, 500)
    dist = st.norm(0.6, 0.35)
    d, lam, crit, ok = ks_test(x, dist, alpha=0.01)
    ref = st.kstest(x, dist.cdf)
    assert d == pytest.approx(ref.statistic, rel=1e-12)
    assert lam == pytest.approx(ref.statistic * np.sqrt(500))
    assert crit == pytest.approx(1.6276, abs=1e-3)  # lambda_0.01 of the thesis (1.63)
    assert ok == (lam <= crit)


def test_chi_square_hand_computed():
    """10 values, Sturges: round(1 + 3.3) = 4 bins on [0, 1] against U(0, 1)."""
    x = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.45, 0.6, 0.7, 0.9, 1.0])
    assert sturges_bins(10) == 4
    stat, dof, crit, ok, observed, expected = chi_square_test(x, st.uniform(0, 1), n_params=2)
    # bins [0,.25) [.25,.5) [.5,.75) [.75,1]: counts 3, 3, 2, 2; expected 2.5 each
    np.testing.assert_array_equal(observed, [3, 3, 2, 2])
    np.testing.assert_allclose(expected, [2.5, 2.5, 2.5, 2.5])
    assert stat == pytest.approx(4 * 0.25 / 2.5)
    assert dof == 4 - 1 - 2
    assert crit == pytest.approx(st.chi2.ppf(0.99, 1))
    # an empty bin is dropped from the statistic and the degrees of freedom
    # counts 5, 0, 1, 4 against 2.5 each
    y = np.array([0.0, 0.05, 0.1, 0.2, 0.6, 0.8, 0.9, 0.95, 1.0, 0.15])
    stat_y, dof_y, _, _, obs_y, _ = chi_square_test(y, st.uniform(0, 1), n_params=0)
    np.testing.assert_array_equal(obs_y, [5, 0, 1, 4])
    assert dof_y == 3 - 1
    assert stat_y == pytest.approx((2.5**2 + 1.5**2 + 1.5**2) / 2.5)


def test_mean_confidence_interval_covers_about_95_percent():
    rng = np.random.default_rng(7)
    hits = 0
    trials = 2000
    for _ in range(trials):
        x = rng.normal(1.3, 0.2, 30)
        lo, hi = moments(x, 0.95)["mean_ci"]
        hits += lo <= 1.3 <= hi
    assert 0.935 <= hits / trials <= 0.965


def test_moments_match_the_thesis_formulas():
    x = np.array([1.0, 2.0, 4.0, 7.0, 11.0])
    m = moments(x, 0.95)
    n, mean = 5, 5.0
    var = ((x - mean) ** 2).sum() / (n - 1)
    assert m["variance"] == pytest.approx(var)
    assert m["skewness"] == pytest.approx(((x - mean) ** 3).sum() / ((n - 1) * var**1.5))
    assert m["kurtosis"] == pytest.approx(((x - mean) ** 4).sum() / ((n - 1) * var**2) - 3)
    d_a = 6 * (n - 1) / ((n + 1) * (n + 3))
    assert m["skewness_ci"][1] - m["skewness"] == pytest.approx(np.sqrt(d_a / 0.05))
    lo, hi = m["variance_ci"]
    assert lo == pytest.approx(4 * var / st.chi2.ppf(0.975, 4))
    assert hi == pytest.approx(4 * var / st.chi2.ppf(0.025, 4))


def test_exceedance_interval():
    x = np.r_[np.zeros(90), np.ones(10)]
    ex = exceedance(x, 0.5, 0.95)
    assert ex["empirical"] == 0.1
    assert ex["ci"][0] < 0.1 < ex["ci"][1]
    ref = st.binomtest(10, 100).proportion_ci(0.95, method="exact")
    assert ex["ci"] == pytest.approx((ref.low, ref.high))


def test_monte_carlo_is_deterministic_and_batch_size_independent():
    model = lumped(12, 0.05)
    a = monte_carlo(model, [0.01, 0.2], [2, 3], 37, seed=4, batch_size=500)
    b = monte_carlo(model, [0.01, 0.2], [2, 3], 37, seed=4, batch_size=5)
    c = monte_carlo(model, [0.2], [2, 3], 37, seed=4, batch_size=16)
    np.testing.assert_array_equal(a.blade_af, b.blade_af)
    np.testing.assert_array_equal(a.blade_af[1], c.blade_af[0])  # ranges are independent
    d = monte_carlo(model, [0.01, 0.2], [2, 3], 37, seed=5)
    assert not np.allclose(a.blade_af, d.blade_af)
    # the numbers are the engine's: one disc re-evaluated directly
    dev = patopt.stats.random_deviations(37, 12, 0.2, 4)
    direct = patopt.forced_response(model, dev[3], [2, 3]).blade_peaks
    np.testing.assert_allclose(a.blade_af[1, :, 3, :], direct.T, rtol=1e-12)


def test_fan26_follows_the_thesis_trend():
    """Max AF peaks at a small range and falls at large ones; the mean rises towards 1."""
    from patopt.config import load_config

    cfg = load_config(ROOT / "configs" / "fan26.toml")
    ranges = [0.005, 0.01, 0.02, 0.05, 0.2, 0.4]
    res = monte_carlo(cfg.model, ranges, [3], 300, seed=11)
    mx = res.disc_max[:, 0].max(axis=1)
    mean = res.disc_mean[:, 0].mean(axis=1)
    peak = int(np.argmax(mx))
    assert ranges[peak] <= 0.02
    assert mx[-1] < 0.85 * mx.max()
    assert mean[-1] > mean[peak] and mean[-1] > 0.9


SMALL_MC = """
[mc]
ranges = [0.01, 0.4]
n_samples = 60
seed = 3
sample_sizes = [100, 1000]
exceedance = [1.2]
distributions = ["gaussian", "gumbel_max", "weibull"]
"""


def _small_config(tmp_path, extra=""):
    text = shipped_config_text("quickstart.toml").replace(
        'directory = "results/quickstart"', f'directory = "{tmp_path / "out"}"'
    )
    cfg = tmp_path / "mc.toml"
    cfg.write_text(text + SMALL_MC + extra)
    return cfg


def test_cli_mc_writes_every_output(tmp_path, capsys):
    cfg = _small_config(tmp_path)
    assert main(["mc", str(cfg)]) == 0
    out = tmp_path / "out" / "mc"
    summary = pd.read_csv(out / "summary.csv")
    assert {"range", "engine_order", "max", "mean", "min"} <= set(summary.columns)
    assert len(summary) == 2 * 3
    samples = pd.read_csv(out / "samples.csv")
    assert len(samples) == 2 * 3 * 60 and "b_25" in samples.columns
    g = samples[(samples.range == 0.4) & (samples.engine_order == 6)]
    row = summary[(summary.range == 0.4) & (summary.engine_order == 6)].iloc[0]
    assert row["max"] == pytest.approx(g["max"].max())
    assert row["min"] == pytest.approx(g["min"].min())
    assert row["mean"] == pytest.approx(g["mean"].mean())
    fits = pd.read_csv(out / "fits.csv")
    assert set(fits.distribution) <= {"gaussian", "gumbel_max", "weibull"}
    assert fits.groupby(["range", "engine_order", "statistic"]).best.sum().eq(1).all()
    for name in (
        "summary.md",
        "moments.csv",
        "sample_size.csv",
        "exceedance.csv",
        "af_vs_range.png",
        "histograms_max.png",
        "cdf_max.png",
    ):
        assert (out / name).stat().st_size > 0
    assert "reduction" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra,match",
    [
        ("ranges = [0.01, 1.5]\n", "[mc] ranges"),
        ("n_samples = 3\n", "[mc] n_samples"),
        ('distribution = "cauchy"\n', "[mc] distribution"),
        ("colour = 1\n", "[mc] colour: unknown key"),
    ],
)
def test_cli_mc_bad_config(tmp_path, capsys, extra, match):
    text = SMALL_MC
    key = extra.split("=")[0].strip()
    lines = [ln for ln in text.splitlines() if not ln.startswith(key + " ")]
    cfg = tmp_path / "bad.toml"
    cfg.write_text(shipped_config_text("quickstart.toml") + "\n".join(lines) + "\n" + extra)
    assert main(["mc", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("kind", ["dask", "processes"])
def test_runners_give_the_same_numbers(kind):
    from patopt.search.runners import make_runner

    if kind == "dask":
        pytest.importorskip("dask.distributed")
    model = lumped(12, 0.05)
    with make_runner(2, "local" if kind == "dask" else None) as runner:
        dist = monte_carlo(model, [0.01, 0.3], [2, 3], 40, seed=8, batch_size=7, runner=runner)
    local = monte_carlo(model, [0.01, 0.3], [2, 3], 40, seed=8)
    np.testing.assert_array_equal(dist.blade_af, local.blade_af)
