"""Rotating discs as engines run them: Campbell crossings, speed-dependent stiffness.

References independent of the code under test: closed-form branch frequencies of an
isotropic lumped rotor (derived below by hand), the Southwell coefficient of a spinning
uniform cantilever (a published constant), and dense direct solves.
"""

import csv
import math

import numpy as np
import pytest

import patopt
from patopt.cli import main
from patopt.models.gyroscopic import campbell_crossings, excited_wave, sector_frequencies

J = np.array([[0.0, -1.0], [1.0, 0.0]])


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    """Small dense eigenproblems: one BLAS thread (the engine does the same)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


#: The isotropic rotor: one in-plane mass per sector, ground springs k0, a coupling
#: K1 = -kc I + ks J to the next sector (ks breaks the +n / -n symmetry).
ROTOR = {"n": 8, "m": 1.0, "k0": 10.0, "kc": 2.0, "ks": 0.8}


def isotropic_rotor(n=8, m=1.0, k0=10.0, kc=2.0, ks=0.8, omega=0.0):
    return patopt.CyclicModel(
        n_blades=n,
        sector_mass=m * np.eye(2),
        sector_stiffness=k0 * np.eye(2),
        sector_coupling=-kc * np.eye(2) + ks * J,
        sector_gyroscopic=2.0 * m * J,
        omega_rotation=omega,
        blade_dofs=[0, 1],
        force_dofs=[0],
        response_dofs=[0],
        loss_factor=0.003,
    )


def analytic_crossings(e, wave, n=8, m=1.0, k0=10.0, kc=2.0, ks=0.8):
    """Crossing speeds of the line w = |e| Omega with wave ``wave``'s two branches.

    The sector stiffness at wave q (theta = 2 pi q / N) is (k0 - 2 kc cos theta) I +
    2 i ks sin theta J; I, J and G = 2 m J share the eigenvectors J v = i s v (s = +-1),
    so each branch solves a_s - m w^2 - 2 m s w Omega = 0 with a_s = k0 - 2 kc cos theta
    - 2 s ks sin theta: w_s = sqrt(Omega^2 + a_s / m) - s Omega. On the line w = e
    Omega: Omega^2 = (a_s / m) / (e^2 + 2 s e) (s = -1 needs e > 2).
    """
    theta = 2.0 * math.pi * wave / n
    e = abs(e)
    out = []
    for s in (+1, -1):
        a = k0 - 2.0 * kc * math.cos(theta) - 2.0 * s * ks * math.sin(theta)
        den = e * e + 2 * s * e
        if den > 0:
            out.append(math.sqrt(a / m / den))
    return sorted(out)


def test_branch_frequencies_match_the_closed_form():
    for omega in (0.0, 0.7, 2.3):
        model = isotropic_rotor(omega=0.0)
        for wave in (0, 1, -1, 3, -3, 4):
            theta = 2.0 * math.pi * wave / 8
            want = sorted(
                math.sqrt(omega**2 + 10.0 - 4.0 * math.cos(theta) - 1.6 * s * math.sin(theta))
                - s * omega
                for s in (+1, -1)
            )
            got = sector_frequencies(model, wave, omega)
            assert np.allclose(got, want, rtol=1e-12), (omega, wave)


@pytest.mark.parametrize("e", [1, 2, 3, 5, -2, 4, 8, 11])
def test_crossings_match_the_closed_form(e):
    model = isotropic_rotor()
    speeds = np.linspace(0.0, 3.0, 41)
    rows = campbell_crossings(model, speeds, [e])
    wave, nd, branch = excited_wave(e, 8)
    waves = {"standing": nd} if branch == "standing" else {"backward": nd, "forward": -nd}
    for name, q in waves.items():
        want = [s for s in analytic_crossings(e, q) if s <= 3.0]
        got = sorted(r["speed"] for r in rows if r["branch"] == name)
        assert np.allclose(got, want, rtol=1e-10, atol=0), (e, name, got, want)
    for r in rows:
        assert r["engine_order"] == e and r["nodal_diameter"] == nd
        assert r["frequency"] == pytest.approx(abs(e) * r["speed"], rel=1e-14)
        on_branch = sector_frequencies(model, waves[r["branch"]], r["speed"])[r["family"]]
        assert on_branch == pytest.approx(r["frequency"], rel=1e-10)
        assert r["excited"] == (r["branch"] in ("standing", branch))


def test_excited_wave_folds_engine_orders():
    assert excited_wave(2, 8) == (2, 2, "backward")
    assert excited_wave(6, 8) == (-2, 2, "forward")  # aliases above N/2: forward
    assert excited_wave(-2, 8) == (-2, 2, "forward")
    assert excited_wave(10, 8) == (2, 2, "backward")
    assert excited_wave(4, 8) == (4, 4, "standing")
    assert excited_wave(16, 8) == (0, 0, "standing")


ROTOR_TOML = """
[model]
type = "cyclic"
n_blades = 8
sector_mass = [[1.0, 0.0], [0.0, 1.0]]
sector_stiffness = [[10.0, 0.0], [0.0, 10.0]]
sector_coupling = [[-2.0, -0.8], [0.8, -2.0]]
sector_gyroscopic = [[0.0, -2.0], [2.0, 0.0]]
omega_rotation = 1.0
blade_dofs = [0, 1]
force_dofs = [0]
response_dofs = [0]
loss_factor = 0.003
[excitation]
engine_orders = [1, 3, 5]
[output]
directory = "out"
"""


def test_cli_campbell_writes_crossings_and_interference(tmp_path, capsys):
    cfg = tmp_path / "rotor.toml"
    cfg.write_text(ROTOR_TOML)
    out = tmp_path / "res"
    argv = ["campbell", str(cfg), "--output", str(out), "--max-speed", "3", "--n-speeds", "41"]
    assert main(argv) == 0
    rows = list(csv.DictReader(open(out / "crossings.csv")))
    assert list(rows[0]) == [
        "speed", "engine_order", "nodal_diameter", "family", "branch", "frequency", "excited",
    ]  # fmt: skip
    for e in (1, 3, 5):
        _, nd, branch = excited_wave(e, 8)
        for name, q in (("backward", nd), ("forward", -nd)):
            got = sorted(float(r["speed"]) for r in rows if int(r["engine_order"]) == e
                         and r["branch"] == name)  # fmt: skip
            assert np.allclose(got, analytic_crossings(e, q), rtol=1e-10)
    assert {r["excited"] for r in rows} == {"True", "False"}
    for name in ("campbell.png", "interference.png"):
        assert (out / name).stat().st_size > 5000
    assert "crossings" in capsys.readouterr().out
    bad = ["campbell", str(cfg), "--output", str(out), "--min-speed", "4", "--max-speed", "3"]
    assert main(bad) == 2
    assert "min_speed" in capsys.readouterr().err


# -- speed-dependent stiffness: K(Omega) = K_e + Omega^2 (K_g - K_s) ----------------------
def cantilever(n_el=16, hub=0.0):
    """Uniform Euler-Bernoulli cantilever (EI = rho A = L = 1), root clamped at radius
    ``hub``: elastic K, consistent M and the centrifugal geometric stiffness per unit
    speed squared (tension T / Omega^2 = (hub (1 - x) + (1 - x^2) / 2), 4-point Gauss)."""
    h = 1.0 / n_el
    n = 2 * (n_el + 1)
    K, M, KG = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    ke = (
        np.array(
            [
                [12, 6 * h, -12, 6 * h],
                [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                [-12, -6 * h, 12, -6 * h],
                [6 * h, 2 * h * h, -6 * h, 4 * h * h],
            ]
        )
        / h**3
    )
    me = np.array(
        [
            [156, 22 * h, 54, -13 * h],
            [22 * h, 4 * h * h, 13 * h, -3 * h * h],
            [54, 13 * h, 156, -22 * h],
            [-13 * h, -3 * h * h, -22 * h, 4 * h * h],
        ]
    )
    me = me * h / 420.0  # fmt: skip
    xi, wq = np.polynomial.legendre.leggauss(4)
    xi, wq = (xi + 1) / 2, wq / 2
    for el in range(n_el):
        kg = np.zeros((4, 4))
        for s, w in zip(xi, wq):
            x = (el + s) * h
            dn = np.array([-6 * s + 6 * s * s, h * (1 - 4 * s + 3 * s * s),
                           6 * s - 6 * s * s, h * (-2 * s + 3 * s * s)]) / h  # fmt: skip
            kg += w * h * (hub * (1 - x) + (1 - x * x) / 2) * np.outer(dn, dn)
        i = slice(2 * el, 2 * el + 4)
        K[i, i] += ke
        M[i, i] += me
        KG[i, i] += kg
    free = slice(2, n)
    return K[free, free], M[free, free], KG[free, free]


def rayleigh_southwell(hub):
    """d(w^2)/d(Omega^2) at rest, the Rayleigh quotient of T with the exact first mode."""
    import scipy.integrate

    b = 1.8751040687119611
    s = (math.cosh(b) + math.cos(b)) / (math.sinh(b) + math.sin(b))

    def phi(x):
        return math.cosh(b * x) - math.cos(b * x) - s * (math.sinh(b * x) - math.sin(b * x))

    def dphi(x):
        return b * (math.sinh(b * x) + math.sin(b * x) - s * (math.cosh(b * x) - math.cos(b * x)))

    num = scipy.integrate.quad(lambda x: (hub * (1 - x) + (1 - x * x) / 2) * dphi(x) ** 2, 0, 1)
    return num[0] / scipy.integrate.quad(lambda x: phi(x) ** 2, 0, 1)[0]


def blade_row(k, m, kg, ks=None, omega=0.0):
    n = k.shape[0]
    return patopt.CyclicModel(
        n_blades=3,
        sector_mass=m,
        sector_stiffness=k,
        sector_coupling=np.zeros((n, n)),
        sector_gyroscopic=np.zeros((n, n)),
        sector_geometric_stiffness=kg,
        sector_spin_softening=ks,
        omega_rotation=omega,
        blade_dofs=list(range(n)),
        force_dofs=[n - 2],
        response_dofs=[n - 2],
        loss_factor=0.003,
    )


@pytest.mark.parametrize("hub", [0.0, 1.0])
def test_spinning_cantilever_southwell_coefficient(hub):
    """Flap (no spin softening): 1.1933 at hub 0 (Southwell's uniform blade); lead-lag
    (K_s = M): one less."""
    k, m, kg = cantilever(hub=hub)
    w0 = 1.8751040687119611**2  # the first cantilever frequency, rad/s
    want = rayleigh_southwell(hub)
    if hub == 0.0:
        assert want == pytest.approx(1.1933, abs=1e-4)
    omega = 0.01 * w0
    for ks, shift in ((None, 0.0), (m, 1.0)):
        model = blade_row(k, m, kg, ks)
        at_rest = sector_frequencies(model, 0, 0.0)[0]
        spun = sector_frequencies(model, 0, omega)[0]
        assert at_rest == pytest.approx(w0, rel=1e-6)
        slope = (spun**2 - at_rest**2) / omega**2
        assert slope == pytest.approx(want - shift, rel=2e-4)


def test_stiffness_at_speed_survives_replace_and_reaches_the_forced_response():
    from patopt.models.speed import at_speed

    k, m, kg = cantilever(n_el=6)
    model = blade_row(k, m, kg, m, omega=0.0)
    fast = at_speed(model, 2.0)
    assert np.allclose(fast.sector_stiffness, k + 4.0 * (kg - m), rtol=0, atol=1e-12)
    back = at_speed(at_speed(fast, 5.0), 0.0)
    assert np.allclose(back.sector_stiffness, k, rtol=0, atol=1e-12)
    assert np.allclose(fast.blade_stiffness_matrix, fast.sector_stiffness)
    # the forced response at speed: its peak is the resonance of K(Omega), M
    res = patopt.forced_response(fast, np.zeros(3), 0)
    lam = np.linalg.eigvals(np.linalg.solve(m, k + 4.0 * (kg - m))).real.min()
    assert res.tuned_peak_frequency == pytest.approx(math.sqrt(lam), rel=1e-5)


def test_coriolis_disc_speed_terms_against_a_dense_solve():
    """The thesis disc with spin softening and blade stiffening, against matrices
    assembled link by link (test_coriolis.thesis_matrices) plus the hand-added terms."""
    from test_coriolis import direct, thesis_matrices

    n, omega, kgb = 24, 250.0, 3.0 * 4.0
    rng = np.random.default_rng(3)
    d = rng.uniform(-0.05, 0.05, n)
    model = patopt.CoriolisDisc(
        gamma=0.062, omega_rotation=omega, blade_geometric_stiffness=kgb, spin_softening=True
    )
    K, M, G = thesis_matrices(0.062, np.zeros(n))
    _, Mj, Gj = thesis_matrices(0.062, d)
    K = K - omega**2 * M  # spin softening of the (tuned) masses, both directions
    for j in range(n):
        for a, b, sign in ((0, 0, 1), (2, 2, 1), (0, 2, -1), (2, 0, -1)):
            K[4 * j + a, 4 * j + b] += sign * kgb * omega**2
    res = patopt.forced_response(model, d, 2)
    w = float(res.peak_frequency)
    x = np.abs(direct(K, Mj, Gj, omega, 0.003, 2, w))
    xt_w = float(res.tuned_peak_frequency)
    K0, M0, G0 = thesis_matrices(0.062, np.zeros(n))
    K0 = K0 - omega**2 * M0
    for j in range(n):
        for a, b, sign in ((0, 0, 1), (2, 2, 1), (0, 2, -1), (2, 0, -1)):
            K0[4 * j + a, 4 * j + b] += sign * kgb * omega**2
    xt = np.abs(direct(K0, M0, G0, omega, 0.003, 2, xt_w)).max()
    assert x.max() / xt == pytest.approx(float(res.amplification), rel=1e-7)
    for dw in (-1e-3, 1e-3):  # a peak: the dense response is lower either side
        assert np.abs(direct(K, Mj, Gj, omega, 0.003, 2, w * (1 + dw))).max() < x.max()
    plain = patopt.forced_response(patopt.CoriolisDisc(gamma=0.062), d, 2)
    assert abs(float(plain.tuned_peak_frequency) - xt_w) > 1.0  # the terms matter


def test_full_sector_speed_terms_fold_like_the_stiffness(tmp_path):
    """FE form (low/high DOFs, matrices from .npy files) equals the pre-folded form."""
    from patopt.config import build_model

    # a chain sector: DOFs (low, blade, high); springs low-blade (1), low-high (1.5),
    # low-ground (4)
    k = np.array([[6.5, -1.0, -1.5], [-1.0, 1.0, 0.0], [-1.5, 0.0, 1.5]])
    m = np.diag([0.5, 0.5, 0.5])
    kg = np.array([[0.2, -0.1, -0.1], [-0.1, 0.1, 0.0], [-0.1, 0.0, 0.1]])
    for name, a in (("k", k), ("m", m), ("kg", kg), ("ks", 0.5 * m)):
        np.save(tmp_path / f"{name}.npy", a)
    table = {
        "type": "cyclic", "n_blades": 5, "sector_stiffness": "k.npy", "sector_mass": "m.npy",
        "sector_geometric_stiffness": "kg.npy", "sector_spin_softening": "ks.npy",
        "low_dofs": [0], "high_dofs": [2], "blade_dofs": [1], "force_dofs": [1],
        "response_dofs": [1], "loss_factor": 0.003, "omega_rotation": 1.5,
        "sector_gyroscopic": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
    }  # fmt: skip
    with pytest.raises(patopt.config.ConfigError, match="sector_gyroscopic"):
        build_model(table, tmp_path)  # G0 is in the kept numbering (not folded)
    table["sector_gyroscopic"] = [[0.0, 0.0], [0.0, 0.0]]
    full = build_model(table, tmp_path)
    ke = k + 1.5**2 * (kg - 0.5 * m)
    k0 = ke[:2, :2].copy()
    k0[0, 0] += ke[2, 2]
    k1 = np.zeros((2, 2))
    k1[:, 0] = ke[:2, 2]
    assert np.allclose(full.sector_stiffness, k0) and np.allclose(full.sector_coupling, k1)
    from patopt.models.speed import at_speed

    still = at_speed(full, 0.0)
    k0e = k[:2, :2].copy()
    k0e[0, 0] += k[2, 2]
    assert np.allclose(still.sector_stiffness, k0e)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"sector_geometric_stiffness": np.ones((3, 3))}, "shape"),
        ({"sector_spin_softening": np.array([[1.0, 2.0], [0.0, 1.0]])}, "symmetric"),
        ({"sector_geometric_stiffness": [[np.inf, 0], [0, 1]]}, "finite"),
    ],
)
def test_bad_speed_terms_are_refused(kw, match):
    base = {"sector_geometric_stiffness": None, "sector_spin_softening": None, **kw}
    with pytest.raises(ValueError, match=match):
        patopt.CyclicModel(
            n_blades=4, sector_mass=np.eye(2), sector_stiffness=2 * np.eye(2),
            sector_coupling=-0.1 * np.eye(2), blade_dofs=[0], force_dofs=[0],
            response_dofs=[0], loss_factor=0.003, **base,
        )  # fmt: skip
    with pytest.raises(ValueError, match="blade_geometric_stiffness"):
        patopt.CoriolisDisc(blade_geometric_stiffness=-1.0)
    with pytest.raises(ValueError, match="spin_softening"):
        patopt.CoriolisDisc(spin_softening="yes")


# -- order tracking: the forced response through a speed range ---------------------------
def dense_tracking(model, d, e, speeds):
    """Blade responses (S, N) of (K(W) (1 + i eta) - (e W)^2 M + i |e| W^2 G) x = f by
    dense solves; K(W) from the model rebuilt at 0 and at 100 rad/s (K is quadratic in W
    by definition, checked above against hand-assembled matrices)."""
    from patopt.models.gyroscopic import assembled_gyroscopic
    from patopt.models.speed import at_speed

    rows = model._dof_rows(model.response_dofs)
    f = model._force(np.array([e]))[:, 0]
    dd = np.atleast_2d(d)
    k0, m = at_speed(model, 0.0).matrices(dd)
    k100 = at_speed(model, 100.0).matrices(dd)[0]
    g = assembled_gyroscopic(model, dd)[0]
    w = np.asarray(speeds, dtype=float)[:, None, None]
    k = k0[0] + (w / 100.0) ** 2 * (k100[0] - k0[0])
    a = k * (1 + 1j * model.loss_factor) - (e * w) ** 2 * m[0] + 1j * abs(e) * w * w * g
    x = np.linalg.solve(a, np.broadcast_to(f, (len(w), len(f)))[..., None])[..., 0]
    return np.abs(x[:, rows])


def spinning_disc():
    return patopt.CoriolisDisc(gamma=0.031, blade_geometric_stiffness=6.0, spin_softening=True)


@pytest.mark.parametrize("make", [lambda: patopt.CoriolisDisc(gamma=0.062), spinning_disc])
def test_zero_width_speed_range_is_the_fixed_speed_response(make):
    from patopt.models.speed import at_speed
    from patopt.models.tracking import SpeedSweep

    model = make()
    d = np.random.default_rng(5).uniform(-0.05, 0.05, (3, 24))
    for omega, e in ((230.0, 2), (241.0, 5), (120.0, -3)):
        res = patopt.forced_response(SpeedSweep(model, (omega, omega)), d, [e])
        fixed = at_speed(model, omega)
        tuned = patopt.frequency_response(fixed, np.zeros(24), e, [abs(e) * omega]).max()
        assert res.tuned_peak[0] == pytest.approx(tuned, rel=1e-9)
        for b in range(3):
            x = patopt.frequency_response(fixed, d[b], e, [abs(e) * omega])[0]
            assert np.allclose(res.blade_peaks[b, :, 0] * tuned, x, rtol=1e-9, atol=0)
            assert np.all(res.blade_peak_frequency[b] == omega)
        assert np.allclose(res.amplification[:, 0], res.blade_peaks[:, :, 0].max(axis=1))


def test_speed_sweep_peaks_against_a_dense_grid():
    from patopt.models.tracking import SpeedSweep

    model = spinning_disc()
    d = np.random.default_rng(11).uniform(-0.05, 0.05, 24)
    lo, hi, e = 200.0, 260.0, 2
    res = patopt.forced_response(SpeedSweep(model, (lo, hi)), d, e)
    tuned_ref = dense_tracking(model, np.zeros(24), e, [float(res.tuned_peak_frequency)]).max()
    assert float(res.tuned_peak) == pytest.approx(tuned_ref, rel=1e-9)
    grid = np.linspace(lo, hi, 1201)
    x = dense_tracking(model, d, e, grid)  # (S, N)
    for j in range(24):
        i = int(np.clip(x[:, j].argmax(), 1, len(grid) - 2))
        fine = np.linspace(grid[i - 1], grid[i + 1], 201)
        best = dense_tracking(model, d, e, fine)[:, j].max()
        peak = res.blade_peaks[j] * float(res.tuned_peak)
        assert peak == pytest.approx(best, rel=2e-6)  # the grid can only be lower
        assert peak >= best * (1 - 1e-9)
        at = dense_tracking(model, d, e, [res.blade_peak_frequency[j]])[0, j]
        assert at == pytest.approx(peak, rel=1e-9)


def test_tuned_sweep_peaks_at_the_campbell_crossing():
    """Lightly damped: the tuned peak speed is the crossing of the excited branch."""
    from patopt.models.tracking import SpeedSweep

    model = spinning_disc()
    speeds = np.linspace(0.0, 400.0, 41)
    for e in (2, 5):
        cross = [c for c in campbell_crossings(model, speeds, [e]) if c["excited"]]
        c = min(cross, key=lambda c: c["family"])
        res = patopt.forced_response(SpeedSweep(model, (0.8 * c["speed"], 1.2 * c["speed"])),
                                     np.zeros(24), e)  # fmt: skip
        assert float(res.tuned_peak_frequency) == pytest.approx(c["speed"], rel=2e-3)


SWEEP_TOML = """
[model]
type = "coriolis"
gamma = 0.062
spin_softening = true
blade_geometric_stiffness = 6.0
[excitation]
engine_orders = [2]
sweep = "speed"
speed_range = [1900.0, 2480.0]
speed_unit = "rpm"
[output]
directory = "out"
"""


def test_config_sweep_runs_evaluate_and_refuses_bad_keys(tmp_path, capsys):
    import json

    from patopt.models.tracking import RPM, SpeedSweep

    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SWEEP_TOML)
    d = np.random.default_rng(2).uniform(-0.05, 0.05, 24)
    np.savetxt(tmp_path / "d.csv", d[None, :], delimiter=",")
    out = tmp_path / "res"
    argv = ["evaluate", str(cfg), "--deviations", str(tmp_path / "d.csv"), "--json",
            str(out / "e.json")]  # fmt: skip
    assert main(argv) == 0
    got = json.loads((out / "e.json").read_text())["patterns"][0]
    model = patopt.CoriolisDisc(gamma=0.062, spin_softening=True, blade_geometric_stiffness=6.0)
    want = patopt.forced_response(SpeedSweep(model, (1900.0 * RPM, 2480.0 * RPM)), d, [2])
    assert got["amplification"]["2"] == pytest.approx(float(want.amplification[0]), rel=1e-12)
    speed = got["peak_frequency"]["2"]  # a speed, rad/s
    assert 1900.0 * RPM <= speed <= 2480.0 * RPM
    capsys.readouterr()
    for bad, match in (
        ('sweep = "speed"\nspeed_range = [1.0, 2.0]\nband = [1.0, 2.0]', "band"),
        ('sweep = "frequency"', "sweep"),
        ("speed_range = [1.0, 2.0]", "speed_range"),
        ('sweep = "speed"', "speed_range: missing"),
        ('sweep = "speed"\nspeed_range = [3.0, 2.0]', "speed_range"),
        ('sweep = "speed"\nspeed_range = [1.0, 2.0]\nspeed_unit = "hz"', "speed_unit"),
    ):
        text = SWEEP_TOML.split("[excitation]")[0] + f"[excitation]\nengine_orders = [2]\n{bad}\n"
        cfg.write_text(text)
        assert main(["evaluate", str(cfg), "--deviations", str(tmp_path / "d.csv")]) == 2
        assert match in capsys.readouterr().err


def test_sweep_drives_mc_study_and_run(tmp_path):
    """mc (with and without Coriolis), study and run take the sweep like a fixed speed."""
    from patopt.jobs import prepare
    from patopt.models.tracking import SpeedSweep

    base = SWEEP_TOML.replace('directory = "out"', f'directory = "{tmp_path / "out"}"')
    mc = base + '[mc]\nranges = [0.05]\nn_samples = 12\nseed = 4\ncoriolis = "both"\n'
    res = prepare("mc", mc, base_dir=tmp_path).execute(tmp_path / "mc", progress=lambda f, m: None)
    assert (tmp_path / "mc" / "coriolis_comparison.csv").exists(), res
    study = base + (
        "[study]\nn = 4\nrange = 0.005\nseed = 3\nworst_case = false\n"
        '[[study.patterns]]\nname = "h"\nfamily = "harmonic"\nharmonic = 2\namplitude = 0.05\n'
    )
    out = prepare("study", study, base_dir=tmp_path).execute(
        tmp_path / "st", progress=lambda f, m: None
    )
    model = patopt.CoriolisDisc(gamma=0.062, spin_softening=True, blade_geometric_stiffness=6.0)
    from patopt.models.tracking import RPM

    sweep = SpeedSweep(model, (1900.0 * RPM, 2480.0 * RPM))
    d = 0.05 * np.sin(2 * np.pi * 2 * np.arange(24) / 24)  # families.Harmonic
    nominal = float(patopt.forced_response(sweep, d, 2).amplification)
    assert nominal == pytest.approx(out["patterns"][0]["2EO nominal"], rel=1e-9)
    with pytest.raises(ValueError, match="fixed speed"):  # gradients: at one speed only
        bad = study.replace("worst_case = false\n", "")
        prepare("study", bad, base_dir=tmp_path).execute(tmp_path / "st2", progress=print)


def test_sweep_without_coriolis_is_a_frequency_sweep_of_the_resting_disc():
    """No speed terms, Coriolis off: the response at speed W is the resting disc's at
    w = |e| W, so the sweep's peaks are the fixed-speed engine's over [|e| lo, |e| hi]."""
    import dataclasses

    from patopt.models.tracking import SpeedSweep

    model = patopt.CoriolisDisc(gamma=0.005)
    d = np.random.default_rng(8).uniform(-0.05, 0.05, (4, 24))
    for e, (lo, hi) in ((2, (225.0, 275.0)), (-5, (110.0, 150.0))):
        off = dataclasses.replace(SpeedSweep(model, (lo, hi)), omega_rotation=0.0)
        assert not off.rotating
        sweep = patopt.forced_response(off, d, e)
        still = dataclasses.replace(model, omega_rotation=0.0)
        fixed = patopt.forced_response(still, d, e, band=(abs(e) * lo, abs(e) * hi))
        assert np.allclose(sweep.blade_peaks, fixed.blade_peaks, rtol=1e-7, atol=0)
        assert np.allclose(abs(e) * sweep.blade_peak_frequency, fixed.blade_peak_frequency,
                           rtol=1e-6)  # fmt: skip


# -- rotating reduced models --------------------------------------------------------------
@pytest.mark.parametrize("mistuning", ["mass", "stiffness"])
def test_rotating_reduced_model_on_every_family_is_the_exact_model(mistuning):
    from patopt.models.rotating_reduced import RotatingReducedModel

    model = patopt.CoriolisDisc(gamma=0.062, mistuning=mistuning, spin_softening=True,
                                blade_geometric_stiffness=6.0)  # fmt: skip
    d = np.random.default_rng(21).uniform(-0.05, 0.05, (6, 24))
    exact = patopt.forced_response(model, d, [2, -5])
    full = patopt.forced_response(RotatingReducedModel.from_cyclic(model, [0, 1, 2, 3]), d, [2, -5])
    assert np.allclose(full.blade_peaks, exact.blade_peaks, rtol=1e-9, atol=0)
    assert np.allclose(full.tuned_peak_frequency, exact.tuned_peak_frequency, rtol=1e-10)


def test_rotating_reduced_model_accuracy_by_families():
    """Measured on patterns and a gamma the basis was not chosen for: one family within
    5 % of the exact rotating amplification, three within 0.1 %."""
    from patopt.models.rotating_reduced import RotatingReducedModel

    model = patopt.CoriolisDisc(gamma=0.031)
    d = np.random.default_rng(99).uniform(-0.05, 0.05, (16, 24))
    exact = patopt.forced_response(model, d, [2, 5]).amplification
    for fams, tol in (([0], 0.05), ([0, 1, 2], 1e-3)):
        red = patopt.forced_response(RotatingReducedModel.from_cyclic(model, fams), d, [2, 5])
        assert np.abs(red.amplification / exact - 1).max() < tol, fams
    with pytest.raises(ValueError, match="family 0"):
        RotatingReducedModel.from_cyclic(model, [1, 2])
    with pytest.raises(ValueError, match="sector_gyroscopic"):
        RotatingReducedModel.from_cyclic(patopt.LumpedDisc(
            n_blades=6, blade_mass=1.0, disc_mass=1.0, blade_stiffness=1.0, disc_stiffness=1.0,
            coupling_stiffness=0.05, loss_factor=0.003))  # fmt: skip


def test_shipped_sweep_config_runs_campbell_and_evaluate(tmp_path):
    from conftest import ROOT

    from patopt.jobs import prepare

    cfg = str(ROOT / "configs" / "coriolis24_sweep.toml")
    res = prepare("evaluate", cfg).execute(None, progress=lambda f, m: None)
    assert res["patterns"][0]["amplification"]["2"] == pytest.approx(1.0, rel=1e-12)
    lo, hi = (v * 2 * math.pi / 60 for v in (1900.0, 2600.0))
    assert lo <= res["tuned_peak_frequency"]["2"] <= hi
    out = prepare("campbell", cfg, options={"n_speeds": 11}).execute(
        tmp_path, progress=lambda f, m: None
    )
    excited = [c for c in out["crossings"] if c["excited"] and c["engine_order"] == 2]
    assert any(abs(c["speed"] - res["tuned_peak_frequency"]["2"]) < 1.0 for c in excited)


def test_resting_reductions_refuse_a_rotating_disc():
    """ReducedModel keeps no Coriolis forces (about 25 % off on the thesis disc): built
    directly (or as [model] type = "reduced") on a rotating model it refuses, naming the
    rotating reduction; from_cyclic returns that one (tests/test_rotating_reduced.py);
    at rest both still build."""
    import dataclasses

    rotating = patopt.CoriolisDisc(gamma=0.062)
    with pytest.raises(ValueError, match="rotating_reduced"):
        patopt.ReducedModel(source=rotating, families=[0])
    still = dataclasses.replace(rotating, omega_rotation=0.0)
    for build in (
        lambda m: patopt.FamilyModel.from_cyclic(m),
        lambda m: patopt.ReducedModel.from_cyclic(m, families=[0]),
    ):
        assert build(still).n_blades == rotating.n_blades
        assert isinstance(build(rotating), patopt.RotatingReducedModel)
