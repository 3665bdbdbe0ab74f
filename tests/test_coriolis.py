"""Rotating discs with Coriolis forces: exactness, validation and the thesis' Table 5-2.

The references are independent of the code under test: a dense direct solve of thesis
eq. 5-6, ``(K (1 + i eta) - w^2 M + i w Omega G) x = f``, on matrices assembled here
spring by spring from Table 5-1 and Appendix A5-1, and the numbers of Table 5-2.
"""

import math

import numpy as np
import pytest
import scipy.optimize
from conftest import ROOT, three_dof_sector

import patopt
from patopt.config import ConfigError, build_model
from patopt.models.coriolis import CALIBRATED_OMEGA, CoriolisDisc
from patopt.models.gyroscopic import (
    evaluate,
    sector_frequencies,
    state_space_modal_system,
)

N = 24


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    """Small dense eigenproblems: one BLAS thread (the engine does the same)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


TABLE_5_2 = {  # gamma: 2ND, 5ND, 10ND split, %
    0.000: (0.00, 0.00, 0.00),
    0.005: (1.04, 0.12, 0.01),
    0.008: (1.81, 0.21, 0.01),
    0.013: (2.86, 0.34, 0.02),
    0.031: (6.65, 0.83, 0.06),
    0.062: (11.03, 1.61, 0.11),
}


def thesis_matrices(gamma, deviations):
    """Full K, M, G (96 x 96) of the thesis model, link by link (Fig. 5-1, A5-1).

    DOF order per sector: disc x, disc y, blade x, blade y; y is the stiff direction.
    """
    md, mb, kdd, kbd, kd, q = 8.0, 3.0, 5.8e6, 15.4e5, 0.9e6, 100.0
    c, s = math.cos(gamma), math.sin(gamma)
    r = -np.array([[c, -s], [s, c]])
    k11_dd = np.array([[kdd, 5.0e3], [5.0e3, q * kdd]])
    k11_bd = np.array([[kbd, 5.0e4], [5.0e4, q * kbd]])
    n = 4 * N
    K, M, G = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    J = np.array([[0.0, -1.0], [1.0, 0.0]])

    def link(a, b, k11):  # a, b: first DOF of the two masses (x, then y)
        ia, ib = slice(a, a + 2), slice(b, b + 2)
        K[ia, ia] += k11
        K[ia, ib] += k11 @ r.T
        K[ib, ia] += r @ k11
        K[ib, ib] += r @ k11 @ r.T

    for j in range(N):
        disc, blade = 4 * j, 4 * j + 2
        link(disc, 4 * ((j + 1) % N), k11_dd)
        link(disc, blade, k11_bd)
        K[disc : disc + 2, disc : disc + 2] += np.diag([kd, q * kd])
        mbj = mb / (1.0 + deviations[j]) ** 2
        for dof, m in ((disc, md), (blade, mbj)):
            M[dof : dof + 2, dof : dof + 2] += m * np.eye(2)
            G[dof : dof + 2, dof : dof + 2] += 2.0 * m * J
    return K, M, G


def direct(K, M, G, omega, eta, eo, w, dof=2):
    """Blade tangential responses (N,) at frequency w for engine order eo (force at dof)."""
    f = np.zeros(4 * N, dtype=complex)
    f[4 * np.arange(N) + dof] = np.exp(2j * np.pi * eo * np.arange(N) / N)
    x = np.linalg.solve(K * (1 + 1j * eta) - w**2 * M + 1j * w * omega * G, f)
    return x[4 * np.arange(N) + 2]


@pytest.mark.parametrize("gamma", [0.0, 0.005, 0.062])
def test_pole_sum_equals_dense_solve_of_eq_5_6(gamma):
    rng = np.random.default_rng(7)
    d = np.vstack([np.zeros(N), rng.uniform(-0.05, 0.05, (2, N))])
    model = CoriolisDisc(gamma=gamma)
    eos = [2, -2, 5]
    ms = model.modal_system(d, eos)
    assert ms.variable == "w" and ms.poles.shape == (3, 8 * N)
    assert np.all(np.diff(ms.poles.real, axis=1) >= 0)
    band = ms.poles[:, ms.band_modes]
    assert band.shape == (3, N) and np.all(band.imag > 0) and np.all(band.real > 0)
    for b in range(3):
        K, M, G = thesis_matrices(gamma, d[b])
        p = band[b].real
        w = np.concatenate([p[::3], p[1::5] * 1.0007, [250.0, 800.0, 1500.0]])
        x = evaluate(ms, w)[b]  # (F, R, E)
        for i, wi in enumerate(w):
            for e, eo in enumerate(eos):
                ref = direct(K, M, G, model.omega_rotation, 0.003, eo, wi)
                assert np.abs(x[i, :, e] - ref).max() <= 1e-8 * np.abs(ref).max()


def test_general_mass_matrix_path_is_exact():
    """A consistent (non-diagonal) mass matrix goes through the Cholesky branch."""
    base = three_dof_sector(n=7)
    g0 = np.array([[0.0, -0.3, 0.1], [0.3, 0.0, -0.2], [-0.1, 0.2, 0.0]])
    kw = {f: getattr(base, f) for f in ("n_blades", "sector_mass", "sector_stiffness")}
    model = patopt.CyclicModel(
        **kw,
        sector_coupling=base.sector_coupling,
        blade_dofs=[0, 1],
        force_dofs=[0],
        response_dofs=[0, 1],
        loss_factor=0.004,
        blade_mass_matrix=base.blade_mass_matrix,
        blade_stiffness_matrix=base.blade_stiffness_matrix,
        sector_gyroscopic=g0,
        omega_rotation=0.4,
    )
    d = np.random.default_rng(3).uniform(-0.1, 0.1, (2, 7))
    ms = model.modal_system(d, [1, -2], blade_vectors=True)
    k, m = model.matrices(d)
    gb = np.zeros((3, 3))
    gb[:2, :2] = g0[:2, :2]
    u = (1 + d) ** -2 - 1
    for b in range(2):
        g = np.kron(np.eye(7), g0) + np.kron(np.diag(u[b]), gb)
        f = model._force(np.array([1, -2]))
        resp = (np.arange(7)[:, None] * 3 + np.array([0, 1])).ravel()
        for w in (0.3, 0.9, 1.3, 2.0):
            ref = np.linalg.solve(k[b] * (1 + 0.004j) - w**2 * m[b] + 1j * w * 0.4 * g, f)
            x = evaluate(ms, [w])[b, 0]
            assert np.abs(x - ref[resp]).max() <= 1e-9 * np.abs(ref).max()
            # the blade vectors carry the same pole sum at the blade DOFs
            xb = np.einsum(
                "rm,m,me->re", ms.blade_right[b], 1 / (ms.poles[b] - w), ms.blade_left[b] @ f[resp]
            )
            assert np.abs(xb - ref[resp]).max() <= 1e-9 * np.abs(ref).max()


def test_zero_rotation_state_space_equals_real_modal_sum():
    """At Omega = 0 the state-space poles give the non-rotating engine's modal sum."""
    model = CoriolisDisc(gamma=0.013, omega_rotation=0.0)
    d = np.random.default_rng(1).uniform(-0.05, 0.05, (2, N))
    k, m = model.matrices(d)
    force = model._force(np.array([2, 5]))
    resp = 4 * np.arange(N) + 2
    ms = state_space_modal_system(k, m, np.zeros_like(k), 0.0, 0.003, force, resp)
    lam, modes = model._eig(d)
    for b in range(2):
        w = np.sqrt(lam[b, ::7]) * 1.0005
        x = evaluate(ms, w)[b]
        h = 1 / (lam[b][None, :] * (1 + 0.003j) - w[:, None] ** 2)
        ref = np.einsum("rm,fm,me->fre", modes[b][resp], h, modes[b].T @ force)
        assert np.abs(x - ref).max() <= 1e-9 * np.abs(ref).max()


def test_zero_rotation_is_exactly_the_non_rotating_model():
    rotating0 = CoriolisDisc(gamma=0.062, omega_rotation=0.0)
    plain = patopt.CyclicModel(
        n_blades=N,
        sector_mass=rotating0.sector_mass,
        sector_stiffness=rotating0.sector_stiffness,
        sector_coupling=rotating0.sector_coupling,
        blade_dofs=[2, 3],
        force_dofs=[2],
        response_dofs=[2],
        loss_factor=0.003,
    )
    assert not rotating0.rotating and CoriolisDisc().rotating
    d = np.random.default_rng(2).uniform(-0.05, 0.05, (4, N))
    a = patopt.forced_response(rotating0, d, [2, 5])
    b = patopt.forced_response(plain, d, [2, 5])
    assert np.array_equal(a.blade_peaks, b.blade_peaks)
    assert np.array_equal(a.peak_frequency, b.peak_frequency)
    if hasattr(patopt.models.BladedDiscModel, "modal_system"):
        ma, mb = rotating0.modal_system(d, [2]), plain.modal_system(d, [2])
        assert ma.variable == mb.variable and np.array_equal(ma.poles, mb.poles)


def test_symmetries_lose_reflection_when_rotating():
    assert CoriolisDisc().symmetries() == frozenset({"rotation"})
    assert CoriolisDisc(gamma=0.0).symmetries() == frozenset({"rotation"})
    # at rest, reflection holds only without radial-tangential coupling (K1 symmetric)
    assert "reflection" in CoriolisDisc(gamma=0.0, omega_rotation=0.0).symmetries()
    assert "reflection" not in CoriolisDisc(gamma=0.005, omega_rotation=0.0).symmetries()


def test_mass_mistuning_scales_the_blade_gyroscopic_block():
    model = CoriolisDisc()
    d = np.zeros((1, N))
    d[0, 3] = 0.1
    from patopt.models.gyroscopic import assembled_gyroscopic

    g = assembled_gyroscopic(model, d)[0]
    _, _, ref = thesis_matrices(model.gamma, d[0])
    assert np.allclose(g, ref, rtol=0, atol=1e-12)


# -- validation -----------------------------------------------------------------------
def _cyclic(**kw):
    m = CoriolisDisc()
    args = dict(
        n_blades=N,
        sector_mass=m.sector_mass,
        sector_stiffness=m.sector_stiffness,
        sector_coupling=m.sector_coupling,
        blade_dofs=[2, 3],
        force_dofs=[2],
        response_dofs=[2],
        loss_factor=0.003,
    )
    args.update(kw)
    return patopt.CyclicModel(**args)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"sector_gyroscopic": np.eye(4), "omega_rotation": 1.0}, "skew-symmetric"),
        ({"sector_gyroscopic": np.zeros((3, 3)), "omega_rotation": 1.0}, r"shape \(4, 4\)"),
        ({"sector_gyroscopic": np.full((4, 4), np.nan)}, "finite"),
        ({"sector_gyroscopic": np.zeros((4, 4)), "omega_rotation": -1.0}, "omega_rotation"),
        ({"omega_rotation": float("inf")}, "omega_rotation must be finite"),
        ({"omega_rotation": 10.0}, "needs sector_gyroscopic"),
    ],
)
def test_bad_gyroscopic_input_is_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        _cyclic(**kw)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"gamma": float("nan")}, "gamma must be finite"),
        ({"disc_mass": 0.0}, "disc_mass must be > 0"),
        ({"disc_disc_cross": 1e9}, "disc_disc_cross"),
        ({"force_dofs": [4]}, "force_dofs"),
    ],
)
def test_bad_coriolis_disc_input_is_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        CoriolisDisc(**kw)


def test_config_builds_the_coriolis_model_and_names_bad_keys():
    model = build_model({"type": "coriolis", "gamma": 0.062, "omega_rotation": 100.0})
    assert isinstance(model, CoriolisDisc) and model.gamma == 0.062
    with pytest.raises(ConfigError, match=r"\[model\] omega_rotation: must be >= 0"):
        build_model({"type": "coriolis", "omega_rotation": -3.0})
    with pytest.raises(ConfigError, match=r"\[model\] sector_mass: unknown key"):
        build_model({"type": "coriolis", "sector_mass": [[1.0]]})
    cyc = build_model(
        {
            **_cyclic_section(),
            "sector_gyroscopic": [[0.0, -2.0], [2.0, 0.0]],
            "omega_rotation": 0.1,
        }
    )
    assert cyc.rotating
    with pytest.raises(ConfigError, match=r"\[model\] sector_gyroscopic: must be skew"):
        build_model({**_cyclic_section(), "sector_gyroscopic": [[1.0, 0.0], [0.0, 0.0]]})


def _cyclic_section():
    return {
        "type": "cyclic",
        "n_blades": 5,
        "sector_mass": [[1.0, 0.0], [0.0, 1.0]],
        "sector_stiffness": [[1.0, -1.0], [-1.0, 2.2]],
        "sector_coupling": [[0.0, 0.0], [0.0, -0.1]],
        "blade_dofs": [0],
        "force_dofs": [0],
        "response_dofs": [0],
        "loss_factor": 0.01,
    }


# -- Table 5-2: free-vibration split of the tuned pairs ---------------------------------
def _split(model, nd, omega):
    """Split of the first-family pair, % of the pair's mean frequency."""
    a = sector_frequencies(model, nd, omega)[0]
    b = sector_frequencies(model, -nd, omega)[0]
    return 200.0 * abs(a - b) / (a + b)


def test_table_5_2_split_calibrated_then_predicted():
    models = {g: CoriolisDisc(gamma=g) for g in TABLE_5_2}
    checked = [(g, i) for g in TABLE_5_2 for i in range(3) if TABLE_5_2[g][i] >= 0.1]

    def residual(omega):
        return sum(
            (_split(models[g], (2, 5, 10)[i], omega) / TABLE_5_2[g][i] - 1) ** 2 for g, i in checked
        )

    omega = scipy.optimize.minimize_scalar(residual, bounds=(50, 600), method="bounded").x
    assert abs(omega - CALIBRATED_OMEGA) <= 0.01 * CALIBRATED_OMEGA  # the shipped default
    # one-entry calibration (2ND at gamma = 0.062) lands within 3 % of the fit
    one = scipy.optimize.brentq(lambda w: _split(models[0.062], 2, w) - 11.03, 50, 600)
    assert abs(one / omega - 1) < 0.03
    for g, refs in TABLE_5_2.items():
        s = [_split(models[g], nd, omega) for nd in (2, 5, 10)]
        if g == 0:
            assert max(s) < 1e-9
            continue
        assert s[0] > s[1] > s[2] > 0
        for value, ref in zip(s, refs):
            if ref >= 0.1:
                assert abs(value / ref - 1) <= 0.15, (g, value, ref)


def test_tuned_pair_is_double_without_rotation_and_split_with_it():
    m = CoriolisDisc(gamma=0.031)
    a0, b0 = sector_frequencies(m, 2, 0.0), sector_frequencies(m, -2, 0.0)
    assert np.allclose(a0, b0, rtol=1e-12)
    assert np.allclose(a0[0] ** 2, m._nodal_diameter_eigenvalues()[2, 0], rtol=1e-10)
    a, b = sector_frequencies(m, 2), sector_frequencies(m, -2)
    assert abs(a[0] - b[0]) > 0.01 * a[0]


# -- forced response: forward and backward --------------------------------------------
def _tuned_curves(model, grid):
    ms = model.modal_system(np.zeros((1, N)), [2, -2]) if model.rotating else None
    if ms is None:
        k, m = model.matrices(np.zeros((1, N)))
        g = np.zeros_like(k)
        force = model._force(np.array([2, -2]))
        ms = state_space_modal_system(k, m, g, 0.0, model.loss_factor, force, 4 * np.arange(N) + 2)
    return np.abs(evaluate(ms, grid)[0]).max(axis=1)  # (F, 2): max over blades


def test_tuned_forward_and_backward_responses():
    grid = np.linspace(380.0, 500.0, 6001)  # around the tuned 2ND pair (438 at rest)
    still = _tuned_curves(CoriolisDisc(omega_rotation=0.0), grid)
    assert np.allclose(still[:, 0], still[:, 1], rtol=1e-9)
    spin = _tuned_curves(CoriolisDisc(), grid)
    peaks = grid[spin.argmax(axis=0)]
    backward = sector_frequencies(CoriolisDisc(), 2)[0]
    forward = sector_frequencies(CoriolisDisc(), -2)[0]
    assert abs(peaks[0] - peaks[1]) > 0.005 * peaks[0]
    assert abs(peaks[0] - backward) < 0.002 * backward  # EO +2 excites the backward wave
    assert abs(peaks[1] - forward) < 0.002 * forward


# -- product: config and the campbell command -------------------------------------------
def test_campbell_job_writes_csv_and_plot(tmp_path):
    import csv

    from patopt.jobs import prepare

    job = prepare("campbell", str(ROOT / "configs" / "coriolis24.toml"), options={"n_speeds": 3})
    res = job.execute(tmp_path, progress=lambda f, m: None)
    rows = list(csv.DictReader(open(tmp_path / "campbell.csv")))
    assert (tmp_path / "campbell.png").stat().st_size > 1000
    assert len(rows) == 3 * 13 * 4  # speeds x nodal diameters x families
    still = [r for r in rows if float(r["omega_rotation"]) == 0.0]
    assert all(float(r["split_percent"]) < 1e-9 for r in still)
    two = {r["nodal_diameter"]: r for r in res["at_model_speed"]}[2]
    assert two["split_percent"] > 5.0  # gamma = 0.062: the 2ND pair splits strongly
    with pytest.raises(ConfigError, match="n_speeds"):
        prepare("campbell", str(ROOT / "configs" / "coriolis24.toml"), options={"n_speeds": 1})
    with pytest.raises(ConfigError, match="rotating cyclic model"):
        prepare("campbell", str(ROOT / "configs" / "fan26.toml"))


def test_cli_campbell_bad_config_exits_2(tmp_path):
    import subprocess
    import sys

    cfg = tmp_path / "bad.toml"
    cfg.write_text('[model]\ntype = "coriolis"\ngamma = "x"\n[excitation]\nengine_orders = [2]\n')
    out = subprocess.run(
        [sys.executable, "-m", "patopt", "campbell", str(cfg)], capture_output=True, text=True
    )
    assert out.returncode == 2 and "[model] gamma" in out.stderr


# -- through the engine (needs forced_response on model.modal_system) -------------------
ENGINE_ON_MODAL = hasattr(patopt.models.BladedDiscModel, "modal_system")
needs_engine = pytest.mark.skipif(
    not ENGINE_ON_MODAL, reason="the engine does not call model.modal_system yet"
)


def _fine_grid_peaks(ms, lo, hi, points=8001):
    """Blade peaks (B, R, E) of the exact pole sum on a uniform grid, parabola-refined."""
    w = np.linspace(lo, hi, points)
    out = []
    for b in range(ms.n_patterns):
        h = 1.0 / (ms.poles[b][None, :] - ms.to_variable(w)[:, None])
        coef = ms.response[b][:, None, :] * ms.modal_force[b].T[None, :, :]
        a2 = np.abs(h @ coef.reshape(-1, coef.shape[-1]).T) ** 2
        i = np.clip(a2.argmax(axis=0), 1, points - 2)
        c = np.arange(a2.shape[1])
        y0, y1, y2 = a2[i - 1, c], a2[i, c], a2[i + 1, c]
        t = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
        wv = w[i] + np.clip(t, -1, 1) * (w[1] - w[0])
        hv = 1.0 / (ms.poles[b][None, :] - ms.to_variable(wv)[:, None])
        best = np.maximum(a2.max(axis=0), np.abs(np.sum(hv * coef.reshape(len(c), -1), 1)) ** 2)
        out.append(np.sqrt(best).reshape(coef.shape[0], coef.shape[1]))
    return np.array(out)


@needs_engine
@pytest.mark.parametrize("gamma", [0.005, 0.062])
def test_engine_peaks_agree_with_a_fine_grid(gamma):
    model = CoriolisDisc(gamma=gamma)
    d = np.vstack([np.zeros(N), np.random.default_rng(11).uniform(-0.05, 0.05, (3, N))])
    res = patopt.forced_response(model, d, [2, -2, 5])
    peaks = res.blade_peaks * res.tuned_peak[None, None, :]
    ms = model.modal_system(d, [2, -2, 5])
    lo, hi = res.band.min(), res.band.max()
    grid = _fine_grid_peaks(ms, lo, hi)
    assert grid.shape == peaks.shape
    assert np.all(peaks >= grid * (1 - 1e-6))  # the engine never misses a grid peak
    assert np.allclose(peaks, grid, rtol=1e-4)


@needs_engine
def test_tuned_forward_backward_through_the_engine():
    still = patopt.forced_response(CoriolisDisc(omega_rotation=0.0), np.zeros(N), [2, -2])
    assert np.allclose(still.tuned_peak[0], still.tuned_peak[1], rtol=1e-9)
    assert np.allclose(still.tuned_peak_frequency[0], still.tuned_peak_frequency[1], rtol=1e-9)
    spin_model = CoriolisDisc()
    spin = patopt.forced_response(spin_model, np.zeros(N), [2, -2])
    fb = spin.tuned_peak_frequency
    assert abs(fb[0] - fb[1]) > 0.005 * fb[0]
    assert abs(fb[0] - sector_frequencies(spin_model, 2)[0]) < 0.002 * fb[0]
    assert np.allclose(spin.amplification, 1.0)


@needs_engine
def test_conformance_kit_on_the_rotating_disc():
    """The lead's kit; "dense" (a 3000-point dense-solve grid, ~40 s) is left to the
    fine-grid test above and was run by hand (README: passed)."""
    from patopt.testing import CHECKS, check_model

    result = check_model(
        CoriolisDisc(gamma=0.062), engine_orders=(2, -5), checks=[c for c in CHECKS if c != "dense"]
    )
    assert result["reversal"].startswith("not a symmetry")  # tagged: rotating
    assert all(result[c] == "passed" for c in result if c != "reversal")


def test_objective_coriolis_both_reports_both_values_and_ratio():
    from patopt.config.space import parse_objective

    obj = parse_objective({"kind": "nominal", "coriolis": "both"})
    d = np.random.default_rng(5).uniform(-0.05, 0.05, (2, N))
    spin, still = CoriolisDisc(gamma=0.062), CoriolisDisc(gamma=0.062, omega_rotation=0.0)
    score = obj.evaluate(spin, d, [2, 5])
    plain = parse_objective({"kind": "nominal"})
    assert np.array_equal(score.value, plain.evaluate(spin, d, [2, 5]).value)
    without = score.components["nominal_without_coriolis"]
    assert np.array_equal(without, plain.evaluate(still, d, [2, 5]).value)
    assert np.allclose(score.components["coriolis_ratio"], score.value / without)
    with pytest.raises(ConfigError, match=r"\[objective\] coriolis: must be 'both' or 'with'"):
        parse_objective({"kind": "nominal", "coriolis": "yes"})


def test_mc_with_and_without_coriolis(tmp_path):
    """``[mc] coriolis = "both"``: the same draws on the rotating and the resting disc."""
    import pandas as pd

    from patopt.cli import main

    base = f"""
[model]
file = "{(ROOT / "configs" / "coriolis24.toml").as_posix()}"
[excitation]
engine_orders = [2]
[mc]
ranges = [0.05]
n_samples = 10
seed = 3
fit = false
sample_sizes = [10]
"""
    both = tmp_path / "both.toml"
    both.write_text(base + 'coriolis = "both"\n')
    assert main(["mc", str(both), "--output", str(tmp_path / "both")]) == 0
    comp = pd.read_csv(tmp_path / "both" / "coriolis_comparison.csv")
    rest = tmp_path / "rest.toml"
    rest.write_text(base.replace("[excitation]", "omega_rotation = 0.0\n[excitation]"))
    assert main(["mc", str(rest), "--output", str(tmp_path / "rest")]) == 0
    alone = pd.read_csv(tmp_path / "rest" / "summary.csv")
    assert comp["max_without"].iloc[0] == pytest.approx(alone["max"].iloc[0], rel=1e-12)
    with_ = pd.read_csv(tmp_path / "both" / "with_coriolis" / "summary.csv")
    assert comp["max_with"].iloc[0] == pytest.approx(with_["max"].iloc[0], rel=1e-12)
    assert comp["max_ratio"].iloc[0] == pytest.approx(
        comp["max_with"].iloc[0] / comp["max_without"].iloc[0]
    )
    assert abs(comp["max_ratio"].iloc[0] - 1) > 1e-3  # Coriolis forces do change the answer
    # a disc that does not rotate has nothing to compare: one line, exit 2
    rest.write_text(
        base.replace("[excitation]", "omega_rotation = 0.0\n[excitation]") + 'coriolis = "both"\n'
    )
    assert main(["mc", str(rest), "--output", str(tmp_path / "x")]) == 2
