"""The conformance suite every model passes: invariants and the dense reference."""

import numpy as np
import pytest
from conftest import family, lumped, three_dof_sector
from reference import dense_peaks, family_matrices, lumped_matrices

import patopt

MODELS = {
    "lumped-mass": lambda: lumped(12, 0.05, "mass"),
    "lumped-stiffness": lambda: lumped(12, 0.05, "stiffness"),
    "cyclic3-mass": lambda: three_dof_sector(7, "mass"),
    "cyclic3-stiffness": lambda: three_dof_sector(7, "stiffness"),
    "family-mass": lambda: family(12, "mass"),
    "family-stiffness": lambda: family(12, "stiffness"),
    "family-from-cyclic": lambda: patopt.FamilyModel.from_cyclic(lumped(12, 0.05, "mass")),
    "fan-mass": lambda: patopt.FanDisc(
        n_blades=12,
        blade_mass=1.0,
        disc_mass=0.3,
        blade_stiffness=1.0,
        disc_stiffness=[4.0, 4.5, 8.0, 20.0, 30.0, 35.0, 36.0],
        loss_factor=0.003,
    ),
}


@pytest.fixture(params=list(MODELS), scope="module")
def model(request):
    return MODELS[request.param]()


def test_tuned_disc_has_unit_amplification(model):
    n = model.n_blades
    res = patopt.forced_response(model, np.zeros(n), [0, 1, 2, -2, n // 2, n + 1])
    np.testing.assert_allclose(res.amplification, 1.0, rtol=0, atol=1e-9)
    # every tuned blade responds alike under an engine-order (travelling-wave) force
    np.testing.assert_allclose(res.blade_peaks, 1.0, rtol=0, atol=1e-9)


def test_rotation_changes_nothing(model, rng):
    n = model.n_blades
    d = rng.uniform(-0.05, 0.05, n)
    eos = [1, 2, 3]
    base = patopt.forced_response(model, d, eos)
    for k in (1, 3, n - 1):
        rot = patopt.forced_response(model, np.roll(d, k), eos)
        np.testing.assert_allclose(rot.amplification, base.amplification, rtol=1e-9)
        np.testing.assert_allclose(rot.blade_peaks, np.roll(base.blade_peaks, k, axis=0), rtol=1e-8)


def test_reversal_with_negated_engine_order_changes_nothing(model, rng):
    n = model.n_blades
    d = rng.uniform(-0.1, 0.1, n)
    a = patopt.forced_response(model, d, [1, 2, 3]).amplification
    b = patopt.forced_response(model, d[::-1], [-1, -2, -3]).amplification
    np.testing.assert_allclose(a, b, rtol=1e-9)


def test_engine_orders_alias_mod_n(model, rng):
    n = model.n_blades
    d = rng.uniform(-0.05, 0.05, n)
    a = patopt.forced_response(model, d, [2, 3]).amplification
    b = patopt.forced_response(model, d, [2 + n, 3 - 2 * n]).amplification
    np.testing.assert_allclose(a, b, rtol=1e-9)


def test_batch_equals_single_and_shapes(model, rng):
    n = model.n_blades
    d = rng.uniform(-0.05, 0.05, (4, n))
    batch = patopt.forced_response(model, d, [1, 2])
    assert batch.amplification.shape == (4, 2)
    assert batch.blade_peaks.shape == (4, n, 2)
    assert batch.peak_frequency.shape == (4, 2)
    single = patopt.forced_response(model, d[2], 2)
    assert np.ndim(single.amplification) == 0
    assert single.blade_peaks.shape == (n,)
    np.testing.assert_allclose(single.amplification, batch.amplification[2, 1], rtol=1e-12)
    assert np.isclose(batch.amplification, batch.blade_peaks.max(axis=1)).all()


# -- agreement with the dense direct solve -----------------------------------------------


def _reference_lumped(n, kc, kind, d, eo, band, tuned_band):
    K, M, fd = lumped_matrices(n, 1, 1, 1, 1, kc, d, kind)
    Kt, Mt, _ = lumped_matrices(n, 1, 1, 1, 1, kc, np.zeros(n), kind)
    f = np.zeros(2 * n, complex)
    f[fd] = np.exp(2j * np.pi * eo * np.arange(n) / n)
    out = np.zeros((n, 2 * n))
    out[np.arange(n), fd] = 1
    tuned = dense_peaks(Kt, Mt, 0.003, f, out, tuned_band).max()
    return dense_peaks(K, M, 0.003, f, out, band) / tuned


def _reference_family(model, d, eo, band, tuned_band):
    n = model.n_blades
    args = (model.tuned_frequencies, d, model.mistuning, model.participation, model.blade_amplitude)
    K, M, out, a = family_matrices(n, *args, values=model.mistuning_values(d))
    Kt, Mt, _, _ = family_matrices(
        n,
        model.tuned_frequencies,
        np.zeros(n),
        model.mistuning,
        model.participation,
        model.blade_amplitude,
    )
    f = np.zeros(n, complex)
    f[eo % n] = np.sqrt(n) * a[eo % n]
    tuned = dense_peaks(Kt, Mt, model.loss_factor, f, out, tuned_band).max()
    return dense_peaks(K, M, model.loss_factor, f, out, band) / tuned


CASES = [
    (n, kind, amp) for n in (5, 7, 12, 26) for kind in ("mass", "stiffness") for amp in (0.02, 0.4)
]


@pytest.mark.parametrize("n,kind,amp", CASES)
def test_lumped_matches_dense_direct_solve(n, kind, amp):
    rng = np.random.default_rng([n, amp > 0.1, kind == "mass"])
    kc = 0.05
    model = lumped(n, kc, kind)
    d = rng.uniform(-amp, amp, n)
    eo = int(rng.integers(0, n))
    res = patopt.forced_response(model, d, eo)
    tuned_band = patopt.forced_response(model, np.zeros(n), eo).band
    ref = _reference_lumped(n, kc, kind, d, eo, res.band, tuned_band)
    np.testing.assert_allclose(res.blade_peaks, ref, rtol=1e-6)
    assert abs(res.amplification / ref.max() - 1) <= 1e-6


@pytest.mark.parametrize("n,kind,amp", CASES)
def test_family_matches_dense_direct_solve(n, kind, amp):
    rng = np.random.default_rng([n, amp > 0.1, kind == "mass", 7])
    model = family(n, kind)
    d = rng.uniform(-amp, amp, n)
    eo = int(rng.integers(0, n))
    res = patopt.forced_response(model, d, eo)
    tuned_band = patopt.forced_response(model, np.zeros(n), eo).band
    ref = _reference_family(model, d, eo, res.band, tuned_band)
    np.testing.assert_allclose(res.blade_peaks, ref, rtol=1e-6)


def test_family_with_participation_matches_dense_direct_solve():
    rng = np.random.default_rng(3)
    model = patopt.FamilyModel.from_cyclic(lumped(12, 0.2, "mass"))
    assert np.ptp(model.participation) > 0.01  # a real participation, not all ones
    d = rng.uniform(-0.1, 0.1, 12)
    res = patopt.forced_response(model, d, 2)
    tuned_band = patopt.forced_response(model, np.zeros(12), 2).band
    ref = _reference_family(model, d, 2, res.band, tuned_band)
    np.testing.assert_allclose(res.blade_peaks, ref, rtol=1e-6)


@pytest.mark.parametrize("kind", ["mass", "stiffness"])
def test_general_cyclic_matches_dense_direct_solve(kind):
    """A 3-DOF sector with non-diagonal mass; reference assembled by hand here."""
    model = three_dof_sector(7, kind)
    rng = np.random.default_rng(11)
    d = rng.uniform(-0.3, 0.3, 7)
    n, nd = 7, 3
    K = np.zeros((n * nd, n * nd))
    M = np.zeros((n * nd, n * nd))
    for j in range(n):
        sl = slice(j * nd, (j + 1) * nd)
        nxt = slice(((j + 1) % n) * nd, ((j + 1) % n) * nd + nd)
        mb, kb = model.blade_mass_matrix, model.blade_stiffness_matrix
        K[sl, sl] += model.sector_stiffness
        M[sl, sl] += model.sector_mass
        if kind == "mass":
            M[sl, sl] += ((1 + d[j]) ** -2 - 1) * mb
        else:
            K[sl, sl] += ((1 + d[j]) ** 2 - 1) * kb
        K[sl, nxt] += model.sector_coupling
        K[nxt, sl] += model.sector_coupling.T
    Kt = K.copy() if kind == "mass" else None
    eo = 2
    f = np.zeros(n * nd, complex)
    f[np.arange(n) * nd] = np.exp(2j * np.pi * eo * np.arange(n) / n)
    out = np.zeros((2 * n, n * nd))
    for j in range(n):
        out[2 * j, j * nd] = 1
        out[2 * j + 1, j * nd + 1] = 1
    res = patopt.forced_response(model, d, eo)
    tuned = patopt.forced_response(model, np.zeros(n), eo)
    Mt = np.kron(np.eye(n), model.sector_mass)
    if Kt is None:
        Kt = K - np.kron(np.diag((1 + d) ** 2 - 1), model.blade_stiffness_matrix)
    tuned_ref = dense_peaks(Kt, Mt, 0.004, f, out, tuned.band).max()
    ref = dense_peaks(K, M, 0.004, f, out, res.band).reshape(n, 2).max(axis=1) / tuned_ref
    np.testing.assert_allclose(res.blade_peaks, ref, rtol=1e-6)
    assert abs(res.tuned_peak / tuned_ref - 1) < 1e-6


def test_peaks_never_below_a_fine_grid_of_the_modal_sum():
    """Closely spaced peaks (+-2 %, coupling 0.05) once fooled a coarse seed strategy."""
    model = lumped(26, 0.05, "mass")
    d = np.random.default_rng(2).uniform(-0.02, 0.02, (40, 26))
    res = patopt.forced_response(model, d, 3)
    worst = 0.0
    for b in range(len(d)):
        w = np.linspace(*res.band[b], 30000)
        grid = patopt.frequency_response(model, d[b], 3, w).max(axis=0) / res.tuned_peak
        worst = max(worst, (grid / res.blade_peaks[b] - 1).max())
    assert worst <= 1e-6


def test_threads_calling_the_engine_at_once_get_the_serial_results():
    """The sampling scratch buffers are per thread: concurrent calls (a threaded Dask
    worker, a notebook) must not see each other's arrays."""
    from concurrent.futures import ThreadPoolExecutor

    model = lumped(26, 0.05, "mass")
    rng = np.random.default_rng(9)
    batches = [rng.uniform(-0.03, 0.03, (40 + 25 * i, 26)) for i in range(4)]
    serial = [patopt.forced_response(model, d, [3, 6]).blade_peaks for d in batches]
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda d: patopt.forced_response(model, d, [3, 6]), batches))
    for got, want in zip(results, serial):
        np.testing.assert_array_equal(got.blade_peaks, want)
