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
    with pytest.raises(ValueError, match=r"(n_blades|sector_mass) too large.*type = \"cmm\""):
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


def _rot(phi):
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _spring(k, m, pos, i, j, stiffness):
    """An axial spring between nodes i and j (3 Cartesian DOFs each) into k."""
    e = pos[j] - pos[i]
    e = e / np.linalg.norm(e)
    block = stiffness * np.outer(e, e)
    di, dj = slice(3 * i, 3 * i + 3), slice(3 * j, 3 * j + 3)
    k[di, di] += block
    k[dj, dj] += block
    k[di, dj] -= block
    k[dj, di] -= block


def cartesian_disc(nb=6):
    """A 3-D spring disc in global Cartesian DOFs: per sector a rim node A_j at angle
    j alpha, a rim node D_j and a blade node C_j at j alpha + alpha/2. Returns the sector-0
    full matrices (nodes A0, D0, C0, A1) and the whole disc's matrices."""
    a = 2 * np.pi / nb

    def node(kind, j):
        r, phi = {"A": (1.0, j * a), "D": (1.0, j * a + a / 2), "C": (1.6, j * a + a / 2)}[kind]
        return np.array([r * np.cos(phi), r * np.sin(phi), 0.3 * (kind == "C")])

    elements = [
        ("A", 0, "D", 0, 3e4),
        ("D", 0, "A", 1, 3e4),
        ("D", 0, "C", 0, 2e4),
        ("A", 0, "C", 0, 5e3),
        ("C", 0, "A", 1, 8e3),
    ]
    # the sector: A0 = 0, D0 = 1, C0 = 2, A1 = 3 (the high face)
    ids = {("A", 0): 0, ("D", 0): 1, ("C", 0): 2, ("A", 1): 3}
    pos = [node("A", 0), node("D", 0), node("C", 0), node("A", 1)]
    ks, ms = np.zeros((12, 12)), np.zeros((12, 12))
    for p, jp, q, jq, st in elements:
        _spring(ks, ms, pos, ids[(p, jp)], ids[(q, jq)], st)
    for i, (g, mass) in enumerate(((0.5e3, 0.5), (1e3, 1.0), (0.0, 0.7), (0.5e3, 0.5))):
        ks[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] += g * np.eye(3)
        ms[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] += mass * np.eye(3)
    # the whole disc: node (kind, j) -> index
    idx = {(kind, j): 3 * j + n for j in range(nb) for n, kind in enumerate("ADC")}
    gpos = [None] * (3 * nb)
    for (kind, j), i in idx.items():
        gpos[i] = node(kind, j)
    kd, md = np.zeros((9 * nb, 9 * nb)), np.zeros((9 * nb, 9 * nb))
    for j in range(nb):
        for p, jp, q, jq, st in elements:
            _spring(kd, md, gpos, idx[(p, (j + jp) % nb)], idx[(q, (j + jq) % nb)], st)
        for kind, g, mass in (("A", 1e3, 1.0), ("D", 1e3, 1.0), ("C", 0.0, 0.7)):
            i = idx[(kind, j)]
            kd[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] += g * np.eye(3)
            md[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] += mass * np.eye(3)
    return ks, ms, kd, md


def test_cartesian_boundary_frame_gives_the_whole_disc_frequencies():
    """boundary_frame = "cartesian" rotates the high face's node blocks: the sector's
    frequencies at every ND are the whole Cartesian disc's (an independent dense solve),
    and the cylindrical default on Cartesian DOFs is not."""
    import scipy.linalg

    from patopt.models.sparse_sector import SparseSector

    nb = 6
    ks, ms, kd, md = cartesian_disc(nb)
    disc = np.sort(scipy.linalg.eigh(kd, md, eigvals_only=True))
    for frame, ok in (("cartesian", True), ("cylindrical", False)):
        sec = SparseSector(ks, ms, [0, 1, 2], [9, 10, 11], nb, frame)
        lam = []
        for nd in range(nb // 2 + 1):
            k, m = (a.toarray() for a in sec.at(nd))
            w = scipy.linalg.eigh(k, m, eigvals_only=True)
            lam += list(w) * (1 if sec.is_real(nd) else 2)
            if ok:  # and the sparse Lanczos path
                np.testing.assert_allclose(sec.modes(nd, 4)[0], w[:4], rtol=1e-8)
        close = np.allclose(np.sort(lam), disc, rtol=1e-9)
        assert close == ok, frame
