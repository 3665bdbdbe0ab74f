"""FanDisc (a disc stiffness per nodal diameter) and the shipped default fan."""

import numpy as np
import pytest
from conftest import ROOT, lumped
from reference import dense_peaks

import objectives
import patopt
from patopt.config import ConfigError, build_model, load_config
from patopt.models.fan import disc_stiffness_curve

CURVE = disc_stiffness_curve(12, 4.0, 40.0, 2.0, 4.0)


def fan(n=12, kd=CURVE, kind="mass", md=0.3):
    return patopt.FanDisc(
        n_blades=n,
        blade_mass=1.0,
        disc_mass=md,
        blade_stiffness=1.0,
        disc_stiffness=kd,
        loss_factor=0.003,
        mistuning=kind,
    )


def dense_fan_matrices(n, md, kd, d, kind):
    """Blade DOFs 0..n-1, disc DOFs n..2n-1; the disc a cosine sum over nodal diameters."""
    j = np.arange(n)
    nd = np.minimum(j, n - j)
    lag = j[:, None] - j[None, :]
    disc = sum(kd[nd[m]] * np.cos(2 * np.pi * m * lag / n) for m in range(n)) / n
    kb = (1 + d) ** 2 if kind == "stiffness" else np.ones(n)
    mb = (1 + d) ** -2.0 if kind == "mass" else np.ones(n)
    K = np.block([[np.diag(kb), -np.diag(kb)], [-np.diag(kb), np.diag(kb) + disc]])
    M = np.diag(np.concatenate([mb, np.full(n, md)]))
    return K, M


@pytest.mark.parametrize("n", [7, 12])
def test_tuned_family_is_the_two_by_two_problem_per_nodal_diameter(n):
    curve = disc_stiffness_curve(n, 4.0, 40.0, 2.0, 4.0)
    model = fan(n, curve)
    for nd, k in enumerate(curve):
        lam = np.linalg.eigvals(np.linalg.solve(np.diag([1, 0.3]), [[1, -1], [-1, 1 + k]]))
        assert model.tuned_family_frequencies()[nd] == pytest.approx(np.sqrt(lam.real.min()))
    # the assembled tuned disc has exactly these frequencies, doubled for 0 < nd < N/2
    K, M = dense_fan_matrices(n, 0.3, curve, np.zeros(n), "mass")
    w = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real))[:n]
    f = model.tuned_family_frequencies()
    pairs = f[1:-1] if n % 2 == 0 else f[1:]
    np.testing.assert_allclose(w, np.sort(np.concatenate([f, pairs])), rtol=1e-10)
    K2, _ = model.matrices(np.zeros(n))  # the model's own assembly (sector-major order)
    order = np.concatenate([2 * np.arange(n), 2 * np.arange(n) + 1])
    np.testing.assert_allclose(K2[0][np.ix_(order, order)], K, atol=1e-12)


def test_a_ring_curve_is_the_lumped_disc():
    """k_d(n) = k_d + 2 k_c (1 - cos theta) is LumpedDisc's nearest-neighbour ring."""
    kc = 0.05
    ring = 1.0 + 2 * kc * (1 - np.cos(2 * np.pi * np.arange(14) / 26))
    model = fan(26, ring, md=1.0)
    c = model.interblade_coupling()
    assert c[1] == pytest.approx(-kc) and np.abs(c[2:]).max() < 1e-12
    d = np.random.default_rng(1).uniform(-0.1, 0.1, (5, 26))
    for kind in ("mass", "stiffness"):
        a = patopt.forced_response(fan(26, ring, kind, 1.0), d, [3, 13]).amplification
        b = patopt.forced_response(lumped(26, kc, kind), d, [3, 13]).amplification
        np.testing.assert_allclose(a, b, rtol=1e-9)


@pytest.mark.parametrize("kind,amp", [("mass", 0.02), ("mass", 0.4), ("stiffness", 0.05)])
def test_matches_dense_direct_solve(kind, amp):
    n = 12
    model = fan(n, kind=kind)
    d = np.random.default_rng([7, amp > 0.1]).uniform(-amp, amp, n)
    eo = 3
    res = patopt.forced_response(model, d, eo)
    tuned = patopt.forced_response(model, np.zeros(n), eo)
    f = np.zeros(2 * n, complex)
    f[:n] = np.exp(2j * np.pi * eo * np.arange(n) / n)
    out = np.eye(n, 2 * n)
    K, M = dense_fan_matrices(n, 0.3, CURVE, d, kind)
    Kt, Mt = dense_fan_matrices(n, 0.3, CURVE, np.zeros(n), kind)
    ref_tuned = dense_peaks(Kt, Mt, 0.003, f, out, tuned.band).max()
    ref = dense_peaks(K, M, 0.003, f, out, res.band) / ref_tuned
    np.testing.assert_allclose(res.blade_peaks, ref, rtol=1e-6)


def test_tuned_af_and_rotation():
    model = fan()
    tuned = patopt.forced_response(model, np.zeros(12), [0, 1, 3, 6, -2])
    np.testing.assert_allclose(tuned.amplification, 1.0, atol=1e-9)
    d = np.random.default_rng(3).uniform(-0.05, 0.05, 12)
    a = patopt.forced_response(model, d, [2, 3])
    b = patopt.forced_response(model, np.roll(d, 5), [2, 3])
    np.testing.assert_allclose(a.amplification, b.amplification, rtol=1e-9)


@pytest.mark.parametrize(
    "change,match",
    [
        ({"disc_stiffness": [1.0, 2.0]}, "disc_stiffness must hold 7 values"),
        ({"disc_stiffness": [1.0] * 6 + [-1.0]}, "disc_stiffness must be finite and > 0"),
        ({"disc_mass": 0.0}, "disc_mass must be > 0"),
        ({"family": 2}, "family must be 0 or 1"),
    ],
)
def test_bad_parameters(change, match):
    kwargs = dict(
        n_blades=12, blade_mass=1.0, disc_mass=0.3, blade_stiffness=1.0,
        disc_stiffness=CURVE, loss_factor=0.003,
    )  # fmt: skip
    kwargs.update(change)
    with pytest.raises(ValueError, match=match):
        patopt.FanDisc(**kwargs)


def test_config_errors_name_the_key():
    table = {"type": "fan", "n_blades": 12, "blade_mass": 1.0, "disc_mass": 0.3}
    table.update(blade_stiffness=1.0, disc_stiffness=[1.0, 2.0], loss_factor=0.003)
    with pytest.raises(ConfigError, match=r"\[model\] disc_stiffness: must hold 7 values"):
        build_model(table)


def test_every_shipped_default_config_takes_the_one_model_file():
    ref = build_model({"file": "models/fan26.toml"}, ROOT / "configs")
    assert isinstance(ref, patopt.FanDisc)
    for name in ("fan26.toml", "quickstart.toml", "pareto.toml", "thesis_table6_14.toml"):
        text = (ROOT / "configs" / name).read_text()
        assert 'file = "models/fan26.toml"' in text and "disc_stiffness" not in text
        model = load_config(ROOT / "configs" / name).model
        np.testing.assert_array_equal(model.disc_stiffness, ref.disc_stiffness)
    weak = build_model({"file": "models/fan26_weak.toml"}, ROOT / "configs")
    assert isinstance(weak, patopt.LumpedDisc) and weak.coupling_stiffness == 0.02


def test_default_fan_couples_far_blades_and_its_family_is_flat_beyond_low_nd():
    default = build_model({"file": "models/fan26.toml"}, ROOT / "configs")
    c = default.interblade_coupling()
    assert abs(c[2] / c[1]) > 0.3  # blades two slots apart: a third of the neighbour coupling
    f = default.tuned_family_frequencies()
    assert np.all(np.diff(f) >= 0)  # rises with the nodal diameter ...
    assert f[-1] - f[4] < 0.15 * (f[-1] - f[0])  # ... and is nearly flat beyond ND 4


def test_alternate_40_is_fragile_on_the_default_fan_and_robust_on_the_weak_one():
    """Issue 12's finding, Table 6-14: +-40 % alternate, worst of 100 +-0.5 % perturbations."""
    rob = objectives.Robustness(objectives.Perturbed(n=100, range=0.005, seed=614))
    d = patopt.make_pattern("alternate", high=0.4).deviations(26)
    default = build_model({"file": "models/fan26.toml"}, ROOT / "configs")
    weak = build_model({"file": "models/fan26_weak.toml"}, ROOT / "configs")
    assert rob.evaluate(default, d, [3]).value[0] >= 0.40  # thesis: 57 %
    assert rob.evaluate(weak, d, [3]).value[0] < 0.15
