"""Physics checks: reduced model vs full model, Whitehead's bound, isolated blades."""

import numpy as np
import pytest
from conftest import family, lumped

import patopt

EOS = [3, 6, 13]


def _fmm_error(kc, amp, kind="mass", n_patterns=200):
    full = lumped(26, kc, kind)
    fmm = patopt.FamilyModel.from_cyclic(full)
    d = np.random.default_rng([int(kc * 1000), int(amp * 1000)]).uniform(
        -amp, amp, (n_patterns, 26)
    )
    a = patopt.forced_response(full, d, EOS).amplification
    b = patopt.forced_response(fmm, d, EOS).amplification
    return np.abs(b / a - 1)


def test_from_cyclic_reproduces_tuned_frequencies_exactly():
    full = lumped(26, 0.05)
    fmm = patopt.FamilyModel.from_cyclic(full)
    np.testing.assert_allclose(fmm.tuned_frequencies, full.tuned_family_frequencies(), rtol=1e-12)
    # blade share of the modal mass of the lower (in-phase) family of the 2-DOF sector
    assert np.all((fmm.participation > 0.5) & (fmm.participation < 1))


@pytest.mark.parametrize("kc", [0.01, 0.02, 0.05])
def test_family_model_tracks_full_model_at_small_mistuning(kc):
    err_1 = _fmm_error(kc, 0.01)
    assert err_1.max() < 0.01
    err_5 = _fmm_error(kc, 0.05)
    # measured: mean 0.4 %, worst 0.85-0.96 % (README, "Reduced-model accuracy")
    assert err_5.max() < 0.01


def test_sector_calibration_is_what_brings_the_worst_case_under_one_percent():
    full = lumped(26, 0.05)
    plain = patopt.FamilyModel.from_cyclic(full, calibrate=False)
    calibrated = patopt.FamilyModel.from_cyclic(full)
    assert plain.calibration is None and calibrated.calibration is not None
    d = np.random.default_rng(8).uniform(-0.05, 0.05, (300, 26))
    exact = patopt.forced_response(full, d, EOS).amplification
    err_plain = np.abs(patopt.forced_response(plain, d, EOS).amplification / exact - 1).max()
    err_cal = np.abs(patopt.forced_response(calibrated, d, EOS).amplification / exact - 1).max()
    assert err_cal < 0.01 < err_plain
    # the calibrated u(d) is the exact one to first order
    np.testing.assert_allclose(
        calibrated.mistuning_values(np.array([1e-4])), (1 + 1e-4) ** -2 - 1, rtol=2e-3
    )


def test_family_model_error_grows_with_large_mistuning():
    small = _fmm_error(0.02, 0.05, n_patterns=100).mean()
    large = _fmm_error(0.02, 0.4, n_patterns=100).mean()
    assert large > 3 * small


def test_whitehead_bound_holds_for_random_mass_mistuning():
    bound = patopt.whitehead_bound(26)
    model = family(26, "mass")
    rng = np.random.default_rng(5)
    worst = 0.0
    for amp in (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.4):
        d = rng.uniform(-amp, amp, (300, 26))
        worst = max(worst, patopt.forced_response(model, d, EOS).amplification.max())
    assert 1.3 < worst <= bound


def _worst_case_search(model, amp, eo, rng, n_iter=60, n_candidates=64):
    """Batched stochastic hill climb on the AF, deviations kept inside +-amp."""
    n = model.n_blades
    best = rng.uniform(-amp, amp, n)
    best_af = patopt.forced_response(model, best, eo).amplification
    step = amp
    for _ in range(n_iter):
        cand = np.clip(best + rng.normal(0, step, (n_candidates, n)), -amp, amp)
        af = patopt.forced_response(model, cand, eo).amplification
        k = af.argmax()
        if af[k] > best_af:
            best, best_af = cand[k], af[k]
        else:
            step *= 0.8
    return best_af


@pytest.mark.parametrize("amp", [0.01, 0.02])
def test_whitehead_bound_holds_for_worst_case_search(amp):
    model = family(26, "mass")
    rng = np.random.default_rng(int(amp * 1000))
    random_max = patopt.forced_response(
        model, rng.uniform(-amp, amp, (64, 26)), 3
    ).amplification.max()
    found = _worst_case_search(model, amp, 3, rng)
    assert found > random_max  # the search does climb
    assert found <= patopt.whitehead_bound(26)


def test_stiffness_mistuning_can_exceed_whitehead_mass_cannot():
    """A far-detuned soft blade responds alone, as 1/(1+d)^2 with stiffness mistuning."""
    d = np.zeros(26)
    d[4] = -0.45
    bound = patopt.whitehead_bound(26)
    stiff = patopt.forced_response(family(26, "stiffness"), d, EOS).amplification
    mass = patopt.forced_response(family(26, "mass"), d, EOS).amplification
    assert stiff.max() > bound
    assert mass.max() <= bound
    # random large-range stiffness patterns exceed it too
    rng = np.random.default_rng(9)
    big = rng.uniform(-0.5, 0.5, (200, 26))
    assert patopt.forced_response(family(26, "stiffness"), big, 3).amplification.max() > bound


def _nearly_uncoupled_family(kind):
    nd = np.arange(14)
    return patopt.FamilyModel(
        n_blades=26, tuned_frequencies=100.0 * (1 + 1e-6 * nd), loss_factor=0.003, mistuning=kind
    )


@pytest.mark.parametrize("model_kind", ["family", "lumped"])
def test_isolated_blade_limit(model_kind):
    rng = np.random.default_rng(21)
    d = rng.uniform(-0.4, 0.4, 26)
    if model_kind == "family":
        mass_model, stiff_model = (
            _nearly_uncoupled_family("mass"),
            _nearly_uncoupled_family("stiffness"),
        )
    else:  # a clamped-like disc (very stiff to ground) and tiny coupling

        def mk(kind):
            return patopt.LumpedDisc(
                n_blades=26,
                blade_mass=1.0,
                disc_mass=1.0,
                blade_stiffness=1.0,
                disc_stiffness=1e6,
                coupling_stiffness=1e-7,
                loss_factor=0.003,
                mistuning=kind,
            )

        mass_model, stiff_model = mk("mass"), mk("stiffness")
    mass = patopt.forced_response(mass_model, d, 3)
    stiff = patopt.forced_response(stiff_model, d, 3)
    np.testing.assert_allclose(mass.blade_peaks, 1.0, atol=5e-3)
    np.testing.assert_allclose(stiff.blade_peaks, 1.0 / (1.0 + d) ** 2, rtol=5e-3)
    softest = np.argmin(d)
    assert stiff.amplification == pytest.approx(1.0 / (1.0 + d[softest]) ** 2, rel=5e-3)
