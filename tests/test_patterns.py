"""Pattern families and quantisation match their definitions."""

import itertools

import numpy as np
import pytest

from patopt.patterns import (
    FAMILIES,
    Alternate,
    Arrangement,
    Damaged,
    Harmonic,
    Linear,
    NPeriodic,
    PseudoHarmonic,
    PseudoLinear,
    Random,
    count_blade_types,
    make_pattern,
    quantize,
)


@pytest.mark.parametrize("n,h", [(26, 1), (26, 3), (26, 13), (12, 5), (7, 2)])
def test_harmonic_energy_only_at_n_and_N_minus_n(n, h):
    d = Harmonic(amplitude=0.1, harmonic=h, phase=0.7).deviations(n)
    spec = np.abs(np.fft.fft(d)) ** 2
    allowed = {h % n, (n - h) % n}
    others = [k for k in range(n) if k not in allowed]
    assert spec[others].max() < 1e-20 * spec.max()
    assert np.abs(d).max() <= 0.1 + 1e-15


def test_linear_is_monotone_from_minus_a_to_plus_a():
    d = Linear(amplitude=0.3).deviations(26)
    assert d[0] == pytest.approx(-0.3) and d[-1] == pytest.approx(0.3)
    assert np.all(np.diff(d) > 0)


def test_alternate_even_and_odd():
    d = Alternate(high=0.05, low=0.02).deviations(26)
    assert np.all(d[::2] == 0.05) and np.all(d[1::2] == -0.02)
    odd = Alternate(high=0.05).deviations(7)
    assert odd[0] == odd[-1] == 0.05  # odd N: two highs meet at the wrap
    assert count_blade_types(odd) == 2


def test_random_is_seeded_and_bounded():
    a = Random(amplitude=0.02, seed=3).deviations(26)
    b = Random(amplitude=0.02, seed=3).deviations(26)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a).max() <= 0.02
    assert not np.array_equal(a, Random(amplitude=0.02, seed=4).deviations(26))


def test_n_periodic_repeats_its_block():
    d = NPeriodic(amplitude=0.05, period=4).deviations(26)
    np.testing.assert_allclose(d[:4], np.linspace(-0.05, 0.05, 4))
    np.testing.assert_allclose(d[4:8], d[:4])
    assert count_blade_types(d) == 4


def test_damaged_blades():
    d = Damaged(deviation=0.3, n_damaged=3, base=0.05, seed=1).deviations(26)
    assert (d == 0.3).sum() == 3
    assert np.abs(d[d != 0.3]).max() <= 0.05
    explicit = Damaged(deviation=-0.2, positions=(2, 9), base=0.05).deviations(26)
    assert explicit[2] == explicit[9] == -0.2


def test_arrangement_is_a_permutation_of_the_blades():
    blades = np.linspace(-0.1, 0.1, 8)
    order = (3, 1, 0, 7, 2, 5, 4, 6)
    d = Arrangement(blades=tuple(blades), order=order).deviations(8)
    np.testing.assert_array_equal(np.sort(d), np.sort(blades))
    assert d[0] == blades[3]
    with pytest.raises(ValueError, match="permutation"):
        Arrangement(blades=tuple(blades), order=(0,) * 8).deviations(8)


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_pseudo_patterns_have_at_most_k_types(k):
    for p in (
        PseudoHarmonic(amplitude=0.2, harmonic=2, levels=k),
        PseudoLinear(amplitude=0.4, levels=k),
    ):
        d = p.deviations(26)
        assert p.blade_types(26) <= k
        assert len(np.unique(d)) <= k


def _brute(d, k, err):
    best = np.inf
    for labels in itertools.product(range(k), repeat=len(d)):
        lab = np.array(labels)
        q = np.empty(len(d))
        for c in range(k):
            m = lab == c
            if m.any():
                q[m] = d[m].mean() if err == "l2" else (d[m].max() + d[m].min()) / 2
        e = ((d - q) ** 2).sum() if err == "l2" else np.abs(d - q).max()
        best = min(best, e)
    return best


@pytest.mark.parametrize("err", ["l2", "max"])
def test_quantize_is_optimal_against_brute_force(err):
    rng = np.random.default_rng(0)
    for _ in range(25):
        n = int(rng.integers(2, 8))
        k = int(rng.integers(1, 4))
        d = rng.uniform(-1, 1, n)
        q = quantize(d, k, err)
        e = ((d - q) ** 2).sum() if err == "l2" else np.abs(d - q).max()
        assert len(np.unique(q)) <= k
        assert e == pytest.approx(_brute(d, k, err), abs=1e-12)


def test_quantize_any_family_and_edge_cases():
    d = Harmonic(amplitude=0.1, harmonic=3).deviations(26)
    np.testing.assert_allclose(quantize(d, 26), d, rtol=0, atol=1e-15)  # k >= N: unchanged
    assert len(np.unique(quantize(d, 1))) == 1
    with pytest.raises(ValueError, match="k .blade types. must be an integer >= 1"):
        quantize(d, 0)


def test_every_family_is_described_and_buildable():
    for name, cls in FAMILIES.items():
        assert cls.DESCRIPTION and cls.FAMILY == name
    p = make_pattern("harmonic", amplitude=0.1, harmonic=2)
    assert "harmonic(" in p.describe()
    with pytest.raises(ValueError, match="family must be one of"):
        make_pattern("spiral")
    with pytest.raises(ValueError, match="not a parameter"):
        make_pattern("linear", harmonic=2)
    with pytest.raises(ValueError, match="levels"):
        make_pattern("pseudo_linear", levels=0)
