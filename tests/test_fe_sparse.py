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


# -- sparse tuned modes per nodal diameter ---------------------------------------------
def test_sparse_tuned_modes_equal_the_dense_ones():
    """Shift-invert Lanczos per ND (sparse LU) against the dense eigh of the folded sector
    (CyclicModel): frequencies to 1e-8, MAC > 0.9999, on two small sectors."""
    from patopt.models.cyclic import _nd_modes
    from patopt.models.sparse_sector import SparseSector, mac

    for over in (dict(n_blades=8, blade_elements=3), dict(n_blades=9, blade_elements=5)):
        s = MES.example_sector(**over)
        sec = SparseSector(
            scipy.sparse.csr_array(s["stiffness"]),
            scipy.sparse.csr_array(s["mass"]),
            s["low_dofs"],
            s["high_dofs"],
            s["n_blades"],
        )
        cyc = MES.example_model(**over)
        for nd in range(s["n_blades"] // 2 + 1):
            lam, vec = sec.modes(nd, 5)
            w, v = _nd_modes(cyc, nd)
            np.testing.assert_allclose(lam, w[:5], rtol=1e-8)
            m = cyc.sector_mass_at(nd)
            assert np.abs(vec.conj().T @ m @ vec - np.eye(5)).max() < 1e-9
            assert np.diag(mac(vec, v[:, :5], sec.at(0)[1])).min() > 0.9999


def crossing_sector(coupling=0.0, n_ring=4, n_blade=4):
    """A ring family whose frequency rises with ND and a blade family that does not.

    Ring: ``n_ring`` elements of springs along the circumference per sector, each node on
    a ground spring; blade: a fixed-free spring chain of ``n_blade`` DOFs at ring node 1,
    coupled to it by ``coupling`` (0: the families cross exactly). Full sector DOFs:
    ring nodes 0..n_ring (node n_ring is the next sector's node 0), then the blade.
    """
    n = n_ring + 1 + n_blade
    k = np.zeros((n, n))
    m = np.zeros((n, n))
    for e in range(n_ring):
        k[np.ix_([e, e + 1], [e, e + 1])] += 4.0e4 * np.array([[1, -1], [-1, 1]])
    for i in range(n_ring):
        k[i, i] += 1.0e4
        m[i, i] = 1.0
    b0 = n_ring + 1
    ks = 2.0e5
    for i in range(n_blade):  # chain: ground - b0 - b1 - ... (fixed-free)
        a = b0 + i
        m[a, a] = 1.0
        if i == 0:
            k[a, a] += ks
        else:
            k[np.ix_([a - 1, a], [a - 1, a])] += ks * np.array([[1, -1], [-1, 1]])
    if coupling:
        c = [1, b0 + n_blade - 1]
        k[np.ix_(c, c)] += coupling * np.array([[1, -1], [-1, 1]])
    return k, m, [0], [n_ring]


def test_families_are_tracked_by_mode_shape_across_a_crossing():
    from patopt.models.sparse_sector import SparseSector, mac

    nb = 24
    k, m, low, high = crossing_sector()
    sec = SparseSector(k, m, low, high, nb)
    lam, vecs = sec.tuned_families(2)
    ring = np.arange(0, 4)
    blade = np.arange(4, 8)  # kept numbering (the high DOF 4 is eliminated)
    sorted_low = np.array([sec.modes(nd, 2)[0][0] for nd in range(nb // 2 + 1)])
    # family 0 (the ring at ND 0) stays the ring mode: no blade motion at any ND
    for nd in range(nb // 2 + 1):
        v = vecs[nd]
        assert np.abs(v[blade, 0]).max() < 1e-8 * np.abs(v[ring, 0]).max()
        assert np.abs(v[ring, 1]).max() < 1e-8 * np.abs(v[blade, 1]).max()
    assert np.ptp(lam[:, 1]) < 1e-6 * lam[0, 1]  # the blade family is flat
    assert lam[-1, 0] > lam[-1, 1]  # they cross ...
    assert not np.allclose(lam[:, 0], sorted_low)  # ... so sort order would mix them
    # a weak coupling turns the crossing (between ND 9 and 10) into a veering; past it,
    # at ND 11 (ND 12's ring modes are a degenerate pair), family 0 is still the ring mode
    k2, *_ = crossing_sector(coupling=30.0)
    sec2 = SparseSector(k2, m, low, high, nb)
    lam2, vecs2 = sec2.tuned_families(2)
    score = mac(vecs2[11], vecs[11], sec.at(0)[1])
    assert score[0, 0] > 0.99 and score[1, 1] > 0.99
