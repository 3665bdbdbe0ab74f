"""The sparse build of the CMM model (issue 22, 60k-DOF build): one factorisation per ND
reused by Lanczos and the residual solves, its pivoting fallback, BLAS threads."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
import threadpoolctl

import patopt
from patopt.models import sparse_sector
from patopt.models.sparse_sector import SparseSector

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "make_example_sector", ROOT / "studies/make_example_sector.py"
)
MES = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(MES)
KEYS = ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs")


def _grillage(nb=10):
    return MES.example_sector(sparse=True, n_blades=nb, blade_elements=12, blade_strips=3)


def test_one_factorisation_per_nodal_diameter(monkeypatch):
    """A CMM build (stiffness mistuning: force and blade-load residuals) factors each ND's
    ``K(n) - sigma M(n)`` once: N//2 + 1 SuperLU factorisations in all."""
    calls = []
    real = scipy.sparse.linalg.splu

    def counting(a, **kw):
        calls.append(a.shape)
        return real(a, **kw)

    monkeypatch.setattr(scipy.sparse.linalg, "splu", counting)
    s = _grillage()
    patopt.CMMModel(
        n_blades=10,
        sector_stiffness=s["stiffness"],
        sector_mass=s["mass"],
        loss_factor=0.003,
        mistuning="stiffness",
        blade_stiffness_matrix=s["blade_stiffness"],
        **{k: s[k] for k in KEYS},
    )
    assert len(calls) == 10 // 2 + 1
    n = s["stiffness"].shape[0] - len(s["high_dofs"])
    assert set(calls) == {(n, n)}  # the ND's own (complex) pair, not a doubled real form


def test_modes_equal_the_inverse_dense_problem_and_threads_are_restored():
    """Per ND, the sparse modes' frequencies equal the dense inverse problem
    ``M v = (1 / lambda) K v`` (its largest eigenvalues: accurate at the low end of an
    ill-conditioned sector) to 1e-8; BLAS threads are back as they were afterwards."""
    before = [i["num_threads"] for i in threadpoolctl.threadpool_info()]
    s = _grillage(nb=9)
    sec = SparseSector(s["stiffness"], s["mass"], s["low_dofs"], s["high_dofs"], 9)
    for nd in range(9 // 2 + 1):
        lam, vec = sec.modes(nd, 4)
        k, m = (a.toarray() for a in sec.at(nd))
        inv = scipy.linalg.eigh(m, k, eigvals_only=True)[::-1][:4]
        np.testing.assert_allclose(lam, 1.0 / inv, rtol=1e-8)
        assert np.abs(vec.conj().T @ (sec.at(nd)[1] @ vec) - np.eye(4)).max() < 1e-9
        rhs = np.random.default_rng(nd).standard_normal((k.shape[0], 2))
        np.testing.assert_allclose(k @ sec.solve(nd, rhs), rhs, atol=1e-9 * np.abs(rhs).max())
    assert [i["num_threads"] for i in threadpoolctl.threadpool_info()] == before


def test_factor_falls_back_to_partial_pivoting_on_a_tiny_diagonal():
    """A symmetric indefinite matrix of 2 x 2 blocks ``[[e, 1], [1, e]]``, e = 1e-14:
    every symmetric ordering meets a tiny diagonal pivot, the diagonal-pivot factor
    fails the probe's backward error, the partial-pivoting one solves it (to 1e-12
    against a dense solve)."""
    rng = np.random.default_rng(np.random.SeedSequence(5))
    n = 30
    a = np.kron(np.eye(n // 2), [[1e-14, 1.0], [1.0, 1e-14]])
    a = scipy.sparse.csc_array(a)
    diag = scipy.sparse.linalg.splu(a, **sparse_sector.LU_OPTIONS)
    b = rng.standard_normal(n)
    x0 = diag.solve(b)
    bad = np.linalg.norm(a @ x0 - b, np.inf) / (
        scipy.sparse.linalg.norm(a, np.inf) * np.linalg.norm(x0, np.inf)
    )
    assert bad > sparse_sector.LU_BACKWARD_ERROR  # the case the fallback is for
    x = sparse_sector._factor(a).solve(b)
    np.testing.assert_allclose(x, np.linalg.solve(a.toarray(), b), rtol=1e-12)


def test_nodal_diameters_in_threads_give_the_serial_result(monkeypatch):
    """Solving the NDs in two threads gives bit for bit the serial tuned modes (each ND's
    Lanczos start is seeded by its ND, whatever order the threads run in)."""
    s = _grillage(nb=12)

    def solved(threads):
        monkeypatch.setattr(sparse_sector, "ND_THREADS", threads)
        sec = SparseSector(s["stiffness"], s["mass"], s["low_dofs"], s["high_dofs"], 12)
        return sec.solved_modes(2)

    for (la, va), (lb, vb) in zip(solved(1), solved(2), strict=True):
        assert np.array_equal(la, lb) and np.array_equal(va, vb)
