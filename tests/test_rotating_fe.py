"""FE sectors under a speed sweep: sparse speed matrices, the folded numbering of G0.

An example beam-on-ring FE sector (studies/make_example_sector.py, both cyclic
boundaries) with a geometric stiffness, a spin softening (full sector numbering, folded
like K and M) and a gyroscopic matrix (the kept numbering: the cyclic reduction's DOF
order). References: the same sector given dense, the fixed-speed engine at one speed,
and the same sector with its DOFs renumbered (the physics cannot change).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.sparse

import patopt
from patopt.config import build_model
from patopt.models.speed import at_speed
from patopt.models.tracking import SpeedSweep

ROOT = Path(__file__).resolve().parents[1]
RANGE = (150.0, 260.0)  # rad/s: 2EO through the first family's 2ND pair (about 220 rad/s)
EOS = [2, -3]


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _example_module():
    spec = importlib.util.spec_from_file_location(
        "make_example_sector", ROOT / "studies/make_example_sector.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def rotating_sector(seed=0) -> dict:
    """Full sector matrices plus K_g, K_s (full numbering) and G0 (kept numbering)."""
    s = _example_module().example_sector(n_blades=8, blade_elements=3)
    n = s["stiffness"].shape[0]
    kept = np.setdiff1d(np.arange(n), s["high_dofs"])
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(kept.size, kept.size))
    scale = float(np.mean(np.diag(s["mass"])))
    s["gyroscopic"] = 0.1 * scale * (a - a.T)  # skew, in the kept numbering
    s["geometric"] = 2e-6 * s["blade_stiffness"]  # K_g: stiffens the blade with speed
    s["softening"] = 0.5 * s["mass"]  # K_s: a share of the mass
    return s


KEYS = ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs")


def model_of(s, convert=np.asarray, omega=200.0):
    return patopt.CyclicModel.from_sector(
        convert(s["stiffness"]),
        convert(s["mass"]),
        n_blades=8,
        loss_factor=0.003,
        blade_mass_matrix=convert(s["blade_mass"]),
        sector_geometric_stiffness=convert(s["geometric"]),
        sector_spin_softening=convert(s["softening"]),
        sector_gyroscopic=s["gyroscopic"],
        omega_rotation=omega,
        **{k: s[k] for k in KEYS},
    )


def patterns(n=4):
    return np.random.default_rng(12).uniform(-0.05, 0.05, (n, 8))


def test_sparse_speed_matrices_equal_dense_under_a_sweep():
    s = rotating_sector()
    dense, sparse = model_of(s), model_of(s, scipy.sparse.csr_array)
    assert isinstance(dense.sector_stiffness, np.ndarray)
    d = patterns()
    a = patopt.forced_response(SpeedSweep(dense, RANGE), d, EOS)
    b = patopt.forced_response(SpeedSweep(sparse, RANGE), d, EOS)
    assert np.array_equal(a.blade_peaks, b.blade_peaks)
    assert np.array_equal(a.blade_peak_frequency, b.blade_peak_frequency)
    assert np.all((a.peak_frequency >= RANGE[0]) & (a.peak_frequency <= RANGE[1]))
    # the speed terms matter: without them the sweep differs
    plain = dict(s, geometric=0 * s["geometric"], softening=0 * s["softening"])
    c = patopt.forced_response(SpeedSweep(model_of(plain), RANGE), d, EOS)
    assert np.abs(c.blade_peak_frequency / a.blade_peak_frequency - 1).max() > 1e-3


def test_sparse_speed_matrix_files_equal_dense_files(tmp_path):
    """.mtx and .npz (sparse, read as csr) against .npy (dense) through the config."""
    s = rotating_sector()
    names = {"stiffness": "K", "mass": "M", "blade_mass": "Mb", "geometric": "Kg",
             "softening": "Ks"}  # fmt: skip
    for key, name in names.items():
        np.save(tmp_path / f"{name}.npy", s[key])
        scipy.io.mmwrite(tmp_path / f"{name}.mtx", scipy.sparse.coo_array(s[key]),
                         symmetry="symmetric")  # fmt: skip
        scipy.sparse.save_npz(tmp_path / f"{name}.npz", scipy.sparse.csr_array(s[key]))
    models = {}
    for ext in ("npy", "mtx", "npz"):
        table = {
            "type": "cyclic", "n_blades": 8, "loss_factor": 0.003, "omega_rotation": 200.0,
            "sector_stiffness": f"K.{ext}", "sector_mass": f"M.{ext}",
            "blade_mass_matrix": f"Mb.{ext}", "sector_geometric_stiffness": f"Kg.{ext}",
            "sector_spin_softening": f"Ks.{ext}", "sector_gyroscopic": s["gyroscopic"].tolist(),
            **{k: s[k] for k in KEYS},
        }  # fmt: skip
        models[ext] = build_model(table, tmp_path)
    d = patterns(3)
    want = patopt.forced_response(SpeedSweep(models["npy"], RANGE), d, EOS).blade_peaks
    for ext in ("mtx", "npz"):
        got = patopt.forced_response(SpeedSweep(models[ext], RANGE), d, EOS).blade_peaks
        assert np.allclose(got, want, rtol=1e-12, atol=0), ext


def test_zero_width_sweep_of_the_fe_sector_is_the_fixed_speed_response():
    model = model_of(rotating_sector(), scipy.sparse.csr_array)
    d = patterns(3)
    for w, e in ((210.0, 2), (170.0, -3)):
        res = patopt.forced_response(SpeedSweep(model, (w, w)), d, [e])
        fixed = at_speed(model, w)
        tuned = patopt.frequency_response(fixed, np.zeros(8), e, [abs(e) * w]).max()
        assert res.tuned_peak[0] == pytest.approx(tuned, rel=1e-9)
        for b in range(3):
            x = patopt.frequency_response(fixed, d[b], e, [abs(e) * w])[0]
            assert np.allclose(res.blade_peaks[b, :, 0] * tuned, x, rtol=1e-9, atol=0)


def permuted(s, seed=5):
    """The same sector with its full DOFs renumbered by a random permutation; G0 follows
    the kept DOFs (the sorted full indices that are not high-side) in the new order."""
    n = s["stiffness"].shape[0]
    p = np.random.default_rng(seed).permutation(n)  # new DOF i is old DOF p[i]
    new_of = np.argsort(p)  # old DOF k is new DOF new_of[k]
    out = {k: s[k][np.ix_(p, p)] for k in ("stiffness", "mass", "blade_mass", "blade_stiffness",
                                            "geometric", "softening")}  # fmt: skip
    for k in KEYS:
        out[k] = [int(new_of[i]) for i in s[k]]
    kept_old = np.setdiff1d(np.arange(n), s["high_dofs"])
    kept_new = np.setdiff1d(np.arange(n), out["high_dofs"])
    pos_old = {int(k): i for i, k in enumerate(kept_old)}
    idx = np.array([pos_old[int(p[k])] for k in kept_new])
    out["gyroscopic"] = s["gyroscopic"][np.ix_(idx, idx)]
    assert not np.array_equal(idx, np.arange(idx.size))  # the kept order really changed
    return out


def test_renumbered_sector_gives_the_same_response():
    """G0 is read in the kept numbering and the speed terms are folded with K: a sector
    whose DOFs are renumbered (G0 renumbered alike) answers the same at a fixed speed and
    under the sweep. G0 left in the old order must not (the test can fail)."""
    s = rotating_sector()
    t = permuted(s)
    d = patterns(3)
    a, b = model_of(s), model_of(t)
    fa = patopt.forced_response(a, d, EOS)
    fb = patopt.forced_response(b, d, EOS)
    assert np.allclose(fb.blade_peaks, fa.blade_peaks, rtol=1e-8, atol=0)
    sa = patopt.forced_response(SpeedSweep(a, RANGE), d, EOS)
    sb = patopt.forced_response(SpeedSweep(b, RANGE), d, EOS)
    assert np.allclose(sb.blade_peaks, sa.blade_peaks, rtol=1e-8, atol=0)
    assert np.allclose(sb.blade_peak_frequency, sa.blade_peak_frequency, rtol=1e-9, atol=0)
    wrong = model_of(dict(t, gyroscopic=s["gyroscopic"]))
    sw = patopt.forced_response(SpeedSweep(wrong, RANGE), d, EOS)
    assert np.abs(sw.blade_peaks / sa.blade_peaks - 1).max() > 1e-3
