"""FE sectors at scale (issue 22): sparse from the file on, the memory guard."""

from __future__ import annotations

import importlib.util
import io
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.sparse

import patopt
from patopt.config import read_matrix

ROOT = Path(__file__).resolve().parents[1]


def _example_module():
    spec = importlib.util.spec_from_file_location(
        "make_example_sector", ROOT / "studies/make_example_sector.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MES = _example_module()


def _spd_sparse(n=40, seed=0):
    rng = np.random.default_rng(seed)
    a = scipy.sparse.random(n, n, density=0.1, random_state=rng)
    return scipy.sparse.csr_array(a @ a.T + n * scipy.sparse.eye(n))


def test_sparse_files_stay_sparse_and_equal_the_matrix(tmp_path):
    a = _spd_sparse()
    dense = a.toarray()
    scipy.io.mmwrite(tmp_path / "a.mtx", scipy.sparse.coo_array(a), symmetry="symmetric")
    scipy.io.mmwrite(tmp_path / "g.mtx", scipy.sparse.coo_array(a))
    scipy.sparse.save_npz(tmp_path / "a.npz", scipy.sparse.csr_array(a))
    scipy.sparse.save_npz(tmp_path / "low.npz", scipy.sparse.tril(a, format="csr"))
    scipy.io.hb_write(tmp_path / "a.rua", scipy.sparse.csc_array(a))
    buf = io.StringIO()
    scipy.io.hb_write(buf, scipy.sparse.csc_array(scipy.sparse.tril(a)))
    lines = buf.getvalue().splitlines(keepends=True)
    lines[2] = "RSA" + lines[2][3:]
    (tmp_path / "a.rsa").write_text("".join(lines))
    for name in ("a.mtx", "g.mtx", "a.npz", "low.npz", "a.rua", "a.rsa"):
        got = read_matrix(name, tmp_path, "[model] sector_mass")
        assert scipy.sparse.issparse(got), name
        assert np.array_equal(got.toarray(), dense), name
    # a dense array in a file stays dense
    np.save(tmp_path / "d.npy", dense)
    assert isinstance(read_matrix("d.npy", tmp_path, "x"), np.ndarray)


def test_sparse_sector_matrices_give_the_dense_model():
    s = MES.example_sector(n_blades=8, blade_elements=3)
    keys = ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs")
    common = dict(n_blades=8, loss_factor=0.003, **{k: s[k] for k in keys})
    sp = patopt.CyclicModel.from_sector(
        scipy.sparse.csr_array(s["stiffness"]),
        scipy.sparse.csr_array(s["mass"]),
        blade_mass_matrix=scipy.sparse.csr_array(s["blade_mass"]),
        **common,
    )
    de = patopt.CyclicModel.from_sector(
        s["stiffness"], s["mass"], blade_mass_matrix=s["blade_mass"], **common
    )
    d = np.linspace(-0.04, 0.05, 8)
    a = patopt.forced_response(sp, d, [1, 2]).amplification
    b = patopt.forced_response(de, d, [1, 2]).amplification
    assert np.array_equal(a, b)


def test_memory_guard_refuses_a_big_sparse_sector_before_allocating():
    """A 60,000-DOF sparse sector given to the dense exact model is refused by the guard
    (no MemoryError from a dense copy): the error names the field and the way out."""
    n = 60_000
    k = scipy.sparse.diags_array(
        [np.full(n - 1, -1.0), np.full(n, 2.0), np.full(n - 1, -1.0)],
        offsets=[-1, 0, 1],
        format="csr",
    )
    m = scipy.sparse.eye_array(n, format="csr")
    tracemalloc.start()
    with pytest.raises(ValueError, match=r"sector_mass too large.*type = \"cmm\""):
        patopt.CyclicModel.from_sector(
            k,
            m,
            [0],
            [n - 1],
            n_blades=24,
            blade_dofs=[5],
            force_dofs=[5],
            response_dofs=[5],
            loss_factor=0.003,
        )
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50e6
