"""A sparse FE sector: cyclic boundaries, sparse tuned modes per nodal diameter, families.

Nothing here forms a dense matrix of the sector or of the disc. The full sector
matrices ``K`` and ``M`` (both cyclic boundaries, ``high_dofs[i]`` of sector j is
``low_dofs[i]`` of sector j+1) become, at nodal diameter n (``theta = 2 pi n / N``),

    K(n) = T(n)^H K T(n),   M(n) = T(n)^H M T(n)

with ``T(n)`` the sparse map from the kept DOFs (every DOF but the high ones) that sets
``x[high] = e^{i theta} x[low]``: complex Hermitian, real at ND 0 and N/2. The boundary
DOFs are given in the sector's cylindrical frame (the same components on both faces),
or, with ``boundary_frame = "cartesian"``, as global (x, y, z) node triples whose high
face's 3x3 blocks are rotated by the sector angle (what :mod:`patopt.models.mesh`
assembles). Their lowest modes come from shift-invert Lanczos
(``scipy.sparse.linalg.eigsh``), one sparse LU of ``K(n) - sigma M(n)`` per nodal
diameter and shift, and mode families are followed from ND to ND by mode-shape
correlation (MAC), not by sort order, so two families that cross keep their names.
"""

from __future__ import annotations

import concurrent.futures
import os
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.sparse
import scipy.sparse.linalg
import threadpoolctl

from patopt.engine.checks import check_int

__all__ = ["SparseSector", "as_sparse", "track_families", "mac", "ritz"]

#: Extra modes solved per nodal diameter beyond the families asked (for MAC tracking).
EXTRA_MODES = 3

#: SuperLU options of the per-ND factorisation: minimum degree on ``A + A^T`` with
#: diagonal pivots, the ordering for a symmetric matrix. Fill (L + U) on the 6,000-DOF
#: grillage sector at ND 5: 0.29 M, against 0.57 M with SuperLU's default (COLAMD,
#: partial pivoting) and 6.2 M with MMD_AT_PLUS_A and partial pivoting; 3.9 M at
#: 60,000 DOFs.
LU_OPTIONS = dict(
    permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
)

#: Largest normwise backward error ``|A x - b| / (|A| |x| + |b|)`` of a probe solve
#: accepted from the diagonal-pivot factor before falling back to partial pivoting.
LU_BACKWARD_ERROR = 1e-10

#: BLAS threads inside SuperLU and ARPACK (:func:`_blas_threads`): their many small
#: BLAS calls lose to OpenBLAS's threading overhead. On this 2-core machine under load
#: (load average 17), one complex LU of the 6,000-DOF grillage sector took 0.03 s CPU
#: on one thread and 1.36 s on two; ``eigsh`` was 2-5x faster on one thread too.
SPARSE_THREADS = 1

#: Nodal diameters solved at once, in threads (SuperLU releases the GIL in its
#: factorisation and solves, where the build spends its time; each ND's Lanczos start
#: vector is seeded by its ND, so the result does not depend on the order).
ND_THREADS = min(2, os.cpu_count() or 1)


def as_sparse(name: str, value, n: int | None = None) -> scipy.sparse.csr_array:
    """A sparse square float matrix (``csr_array``); dense input is converted."""
    try:
        a = scipy.sparse.csr_array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a square matrix of numbers") from exc
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {a.shape}")
    if n is not None and a.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}) like sector_mass, got {a.shape}")
    if not np.all(np.isfinite(a.data)):
        raise ValueError(f"{name} must hold finite numbers")
    scale = max(float(np.abs(a.data).max()) if a.nnz else 0.0, 1e-300)
    asym = a - a.T
    if asym.nnz and np.abs(asym.data).max() > 1e-10 * scale:
        raise ValueError(f"{name} must be symmetric")
    return a


def _dofs(name: str, value, n: int) -> np.ndarray:
    dofs = np.atleast_1d(np.asarray(value))
    if dofs.size == 0 or dofs.ndim != 1 or not np.issubdtype(dofs.dtype, np.integer):
        raise ValueError(f"{name} must be a non-empty list of integer DOF indices, got {value!r}")
    if dofs.min() < 0 or dofs.max() >= n:
        raise ValueError(f"{name} must be sector DOF indices in 0..{n - 1}, got {value!r}")
    if len(np.unique(dofs)) != len(dofs):
        raise ValueError(f"{name} must not repeat a DOF, got {value!r}")
    return dofs.astype(int)


@dataclass(frozen=True, eq=False)
class SparseSector:
    """One FE sector with both cyclic boundaries, kept sparse.

    Parameters
    ----------
    stiffness, mass : sparse matrix or array_like, shape (n_full, n_full)
        Full sector stiffness (N/m) and mass (kg), symmetric.
    low_dofs, high_dofs : sequence of int
        Paired boundary DOFs (full numbering), in the cylindrical frame.
    n_blades : int
        Sectors N.
    boundary_frame : {"cylindrical", "cartesian"}
        The frame of the boundary DOFs. ``"cylindrical"``: the same components on both
        faces. ``"cartesian"``: global Cartesian (x, y, z) node triples (``low_dofs``
        and ``high_dofs`` listed node by node, x, y, z), the disc axis along z and
        sector j+1 the sector j rotated by ``+2 pi / N``; the high face's 3x3 node
        blocks are then rotated into the next sector's frame once, ``K' = Q^T K Q``
        (likewise ``M`` and the blade matrices, :meth:`to_frame`).
    """

    stiffness: object
    mass: object
    low_dofs: object
    high_dofs: object
    n_blades: int
    boundary_frame: str = "cylindrical"
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "n_blades", check_int("n_blades", self.n_blades, minimum=3))
        m = as_sparse("sector_mass", self.mass)
        n = m.shape[0]
        s(self, "mass", m)
        s(self, "stiffness", as_sparse("sector_stiffness", self.stiffness, n))
        low = _dofs("low_dofs", self.low_dofs, n)
        high = _dofs("high_dofs", self.high_dofs, n)
        if len(low) != len(high):
            raise ValueError(
                f"low_dofs and high_dofs must pair up one to one, got {len(low)} low and "
                f"{len(high)} high DOFs"
            )
        both = np.intersect1d(low, high)
        if both.size:
            raise ValueError(f"high_dofs must not also be low_dofs, got {both.tolist()} in both")
        s(self, "low_dofs", low)
        s(self, "high_dofs", high)
        keep = np.setdiff1d(np.arange(n), high)
        self._cache.update(keep=keep, pos=np.searchsorted(keep, low))
        self._set_frame()

    def _set_frame(self) -> None:
        """The rotation ``Q`` of the high face's Cartesian node blocks (or none)."""
        frames = ("cylindrical", "cartesian")
        if self.boundary_frame not in frames:
            raise ValueError(f"boundary_frame must be one of {frames}, got {self.boundary_frame!r}")
        if self.boundary_frame == "cylindrical":
            self._cache["frame"] = None
            return
        high = self.high_dofs
        if len(high) % 3:
            raise ValueError(
                'boundary_frame = "cartesian" needs high_dofs as (x, y, z) node triples, '
                f"got {len(high)} DOFs"
            )
        a = 2.0 * np.pi / self.n_blades
        rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1]])
        n = self.n_full
        rest = np.setdiff1d(np.arange(n), high)
        rows, cols, vals = [rest], [rest], [np.ones(len(rest))]
        for t in high.reshape(-1, 3):
            rows.append(np.repeat(t, 3))
            cols.append(np.tile(t, 3))
            vals.append(rot.ravel())
        q = scipy.sparse.csr_array(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        )
        self._cache["frame"] = q
        object.__setattr__(self, "stiffness", self.to_frame(self.stiffness))
        object.__setattr__(self, "mass", self.to_frame(self.mass))

    def to_frame(self, full) -> scipy.sparse.csr_array:
        """A full-sector matrix with the high face in the next sector's frame, ``Q^T A Q``
        (unchanged for cylindrical boundaries)."""
        q = self._cache["frame"]
        if q is None:
            return full
        return scipy.sparse.csr_array(q.T @ full @ q)

    @property
    def n_full(self) -> int:
        """DOFs of the full sector as given (both boundaries)."""
        return self.mass.shape[0]

    @property
    def n_dofs(self) -> int:
        """DOFs per sector once the high boundary is eliminated, n."""
        return len(self._cache["keep"])

    def kept(self, name: str, dofs) -> np.ndarray:
        """Full-numbering DOF indices -> kept numbering (high DOFs refused)."""
        dofs = _dofs(name, dofs, self.n_full)
        bad = np.intersect1d(dofs, self.high_dofs)
        if bad.size:
            raise ValueError(
                f"{name} must not hold high_dofs (they belong to the next sector), "
                f"got {bad.tolist()}; name their low_dofs partners"
            )
        return np.searchsorted(self._cache["keep"], dofs)

    def restrict(self, name: str, matrix) -> scipy.sparse.csr_array:
        """A full-numbering sector matrix (zero at the high DOFs) on the kept DOFs."""
        a = as_sparse(name, matrix, self.n_full)
        high = self.high_dofs
        if a[high].count_nonzero() or a[:, high].count_nonzero():
            raise ValueError(f"{name} must be zero at the high_dofs")
        keep = self._cache["keep"]
        return scipy.sparse.csr_array(a[keep][:, keep])

    def transform(self, nodal_diameter: int) -> scipy.sparse.csr_array:
        """``T(n)``, shape (n_full, n): kept DOFs to the full sector at ND n."""
        keep, pos = self._cache["keep"], self._cache["pos"]
        phase = np.exp(2j * np.pi * nodal_diameter / self.n_blades)
        rows = np.concatenate([keep, self.high_dofs])
        cols = np.concatenate([np.arange(len(keep)), pos])
        vals = np.concatenate([np.ones(len(keep)), np.full(len(pos), phase)])
        t = scipy.sparse.csr_array((vals, (rows, cols)), shape=(self.n_full, len(keep)))
        return t.real.astype(float) if self.is_real(nodal_diameter) else t

    def is_real(self, nodal_diameter: int) -> bool:
        """ND 0 and N/2 have real sector matrices and modes."""
        return nodal_diameter == 0 or 2 * nodal_diameter == self.n_blades

    def at(self, nodal_diameter: int):
        """Sector stiffness and mass at one ND (sparse, Hermitian), shape (n, n) each."""
        key = ("at", nodal_diameter)
        if key not in self._cache:
            t = self.transform(nodal_diameter)
            th = t.conj().T
            k = scipy.sparse.csc_array(th @ self.stiffness @ t)
            m = scipy.sparse.csc_array(th @ self.mass @ t)
            self._cache[key] = (k, m)
        return self._cache[key]

    def factor(self, nodal_diameter: int, shift: float = 0.0):
        """Sparse LU of ``K(n) - shift M(n)`` (complex Hermitian; real at ND 0 and N/2):
        one per ND and shift, reused by :meth:`modes` and :meth:`solve`.

        A symmetric fill-reducing ordering (minimum degree on ``A + A^T``) with diagonal
        pivots (:data:`LU_OPTIONS`); if that factor's backward error exceeds
        :data:`LU_BACKWARD_ERROR` (an indefinite ``A`` with a tiny pivot, a shift
        inside the spectrum) it is redone with SuperLU's default partial pivoting.
        """
        with _blas_threads():
            return self._lu(nodal_diameter, shift)

    def _lu(self, nodal_diameter: int, shift: float):
        key = ("lu", nodal_diameter, float(shift))
        if key not in self._cache:
            k, m = self.at(nodal_diameter)
            self._cache[key] = _factor(scipy.sparse.csc_array(k - shift * m))
        return self._cache[key]

    def modes(self, nodal_diameter: int, count: int, shift: float = 0.0):
        """The ``count`` sector eigenpairs nearest above ``shift`` by shift-invert Lanczos.

        Shift-invert Lanczos (``scipy.sparse.linalg.eigsh``) on the ND's own pair with
        its sparse LU (:meth:`factor`): real symmetric at ND 0 and N/2, complex Hermitian
        otherwise (ARPACK's Arnoldi on the Hermitian pair, one copy of each eigenvalue),
        BLAS on one thread (:data:`SPARSE_THREADS`); then one Rayleigh-Ritz step in the
        computed span (M-orthonormal modes, Ritz values).

        Returns
        -------
        lam : ndarray, shape (count,)
            Squared frequencies, (rad/s)^2, ascending.
        vec : ndarray, shape (n, count)
            Mass-normalised (``vec^H M(n) vec = I``); real at ND 0 and N/2.
        """
        with _blas_threads():
            return self._modes(nodal_diameter, count, shift)

    def _modes(self, nodal_diameter: int, count: int, shift: float):
        """:meth:`modes` without touching the BLAS threads (safe in worker threads)."""
        k, m = self.at(nodal_diameter)
        n = self.n_dofs
        count = min(int(count), n - 1)
        lu = self._lu(nodal_diameter, shift)
        dtype = complex if np.iscomplexobj(k.data) else float
        op = scipy.sparse.linalg.LinearOperator(k.shape, matvec=lu.solve, dtype=dtype)
        rng = np.random.default_rng(np.random.SeedSequence([22, nodal_diameter]))
        v0 = rng.standard_normal(n) + (1j * rng.standard_normal(n) if dtype is complex else 0.0)
        lam, vec = scipy.sparse.linalg.eigsh(
            k,
            count,
            m,
            sigma=shift,
            OPinv=op,
            which="LM",
            ncv=min(n, max(2 * count + 1, 20)),
            v0=v0,
        )
        vec, lam = ritz(k, m, vec, rank_tol=1e-8)
        order = np.argsort(lam)[:count]
        lam, vec = lam[order], vec[:, order]
        norm = np.sqrt(np.real(np.einsum("ik,ik->k", vec.conj(), m @ vec)))
        return lam, vec / norm[None, :]

    def solve(self, nodal_diameter: int, rhs, shift: float = 0.0) -> np.ndarray:
        """``(K(n) - shift M(n))^-1 rhs`` with the cached factorisation, shape of rhs."""
        with _blas_threads():
            lu = self._lu(nodal_diameter, shift)
            return _solve(lu, np.asarray(rhs), self.is_real(nodal_diameter))

    def coupling(self, a) -> scipy.sparse.csr_array:
        """The folded sector-to-next-sector block (``K1`` of :class:`CyclicModel`), sparse."""
        keep, pos = self._cache["keep"], self._cache["pos"]
        block = scipy.sparse.csc_array(a[keep][:, self.high_dofs]).tocoo()
        return scipy.sparse.csr_array(
            (block.data, (block.row, pos[block.col])), shape=(len(keep), len(keep))
        )

    def tuned_families(self, n_families: int, shift: float = 0.0):
        """Tuned modes of the lowest ``n_families`` families at every ND, tracked by MAC.

        Returns
        -------
        lam : ndarray, shape (N//2 + 1, n_families)
            Squared frequencies per ND (row) and family (column, numbered at ND 0 by
            frequency).
        vecs : list of ndarray, shape (n, n_families) each
            Mass-normalised sector modes, in family order.
        """
        key = ("families", n_families, float(shift))
        if key not in self._cache:
            solved = self.solved_modes(n_families, shift)
            self._cache[key] = track_families(solved, n_families, self.at(0)[1])
        return self._cache[key]

    def solved_modes(self, n_families: int, shift: float = 0.0) -> list:
        """``(lam, vec)`` per ND: the ``n_families + EXTRA_MODES`` modes above the shift."""
        key = ("solved", n_families, float(shift))
        if key not in self._cache:
            nds = range(self.n_blades // 2 + 1)
            count = n_families + EXTRA_MODES
            for nd in nds:  # the folded matrices first (cached; not from two threads)
                self.at(nd)
            with _blas_threads():
                if ND_THREADS > 1:
                    with concurrent.futures.ThreadPoolExecutor(ND_THREADS) as pool:
                        out = list(pool.map(lambda nd: self._modes(nd, count, shift), nds))
                else:
                    out = [self._modes(nd, count, shift) for nd in nds]
            self._cache[key] = out
        return self._cache[key]

    def disc(self, full, values=None) -> scipy.sparse.csr_array:
        """A full-sector matrix (with both boundaries) around the whole disc, sparse.

        Sector j's kept DOF i is disc DOF ``j n + i``; its high DOF k is sector j+1's
        low partner. With ``values`` (N,), sector j's copy is scaled by ``values[j]``.
        Returns shape (N n, N n).
        """
        a = scipy.sparse.coo_array(as_sparse("matrix", full, self.n_full))
        keep, pos = self._cache["keep"], self._cache["pos"]
        n, nb = self.n_dofs, self.n_blades
        map0 = np.empty(self.n_full, dtype=np.int64)
        map0[keep] = np.arange(n)
        map0[self.high_dofs] = n + pos
        j = np.arange(nb)[:, None] * n
        rows = ((map0[a.row][None, :] + j) % (nb * n)).ravel()
        cols = ((map0[a.col][None, :] + j) % (nb * n)).ravel()
        scale = np.ones(nb) if values is None else np.asarray(values, dtype=float)
        data = (scale[:, None] * a.data[None, :]).ravel()
        return scipy.sparse.csr_array((data, (rows, cols)), shape=(nb * n, nb * n))


def _blas_threads():
    """BLAS limited to :data:`SPARSE_THREADS` threads (every BLAS library loaded)."""
    return threadpoolctl.threadpool_limits(SPARSE_THREADS, user_api="blas")


def _solve(lu, rhs: np.ndarray, real: bool) -> np.ndarray:
    """``lu.solve`` of real or complex right-hand sides (a real LU solves the real and
    imaginary parts apart)."""
    if not real:
        return lu.solve(np.ascontiguousarray(rhs, dtype=complex))
    if np.iscomplexobj(rhs):
        return lu.solve(np.ascontiguousarray(rhs.real)) + 1j * lu.solve(
            np.ascontiguousarray(rhs.imag)
        )
    return lu.solve(np.ascontiguousarray(rhs, dtype=float))


def _factor(a: scipy.sparse.csc_array):
    """SuperLU of ``a`` with :data:`LU_OPTIONS`, checked by a probe solve (see
    :meth:`SparseSector.factor`), else with SuperLU's default pivoting."""
    lu = scipy.sparse.linalg.splu(a, **LU_OPTIONS)
    rng = np.random.default_rng(np.random.SeedSequence(22))
    b = rng.standard_normal(a.shape[0]).astype(a.dtype)
    x = lu.solve(b)
    norm_a = float(scipy.sparse.linalg.norm(a, np.inf))
    err = np.linalg.norm(a @ x - b, np.inf) / (
        norm_a * np.linalg.norm(x, np.inf) + np.linalg.norm(b, np.inf)
    )
    if np.isfinite(err) and err <= LU_BACKWARD_ERROR:
        return lu
    return scipy.sparse.linalg.splu(a)


def ritz(k, m, z: np.ndarray, rank_tol: float = 1e-12):
    """M-orthonormal Ritz vectors of the span of z (dependent columns dropped).

    Returns
    -------
    x : ndarray, shape (n, q)
    theta : ndarray, shape (q,), ascending
    """
    kz, mz = z.conj().T @ (k @ z), z.conj().T @ (m @ z)
    c = 1.0 / np.sqrt(np.real(np.diag(mz)))
    kz, mz = kz * np.outer(c, c), mz * np.outer(c, c)
    sv, u = np.linalg.eigh((mz + mz.conj().T) / 2)
    keep = sv > rank_tol * sv.max()
    y = u[:, keep] / np.sqrt(sv[keep])
    theta, q = np.linalg.eigh(y.conj().T @ ((kz + kz.conj().T) / 2) @ y)
    return (z * c[None, :]) @ (y @ q), theta


def mac(a: np.ndarray, b: np.ndarray, weight) -> np.ndarray:
    """Modal assurance criterion ``|a_i^H W b_j|^2 / (a_i^H W a_i)(b_j^H W b_j)``, (p, q)."""
    wb = weight @ b
    wa = weight @ a
    cross = np.abs(a.conj().T @ wb) ** 2
    na = np.real(np.einsum("ik,ik->k", a.conj(), wa))
    nb = np.real(np.einsum("ik,ik->k", b.conj(), wb))
    return cross / np.outer(na, nb)


def track_families(solved, n_families: int, weight):
    """Families followed from ND to ND by the best MAC assignment (not sort order).

    Parameters
    ----------
    solved : list of (lam, vec)
        Per ND (0, 1, ...): ascending eigenvalues (k,) and modes (n, k), k >= n_families.
    n_families : int
    weight : sparse matrix, shape (n, n)
        The MAC weight (the real ND-0 sector mass).

    Returns
    -------
    lam : ndarray, shape (n_nd, n_families)
    vecs : list of ndarray, shape (n, n_families)
    """
    lam0, vec0 = solved[0]
    lams, vecs = [lam0[:n_families]], [vec0[:, :n_families]]
    for lam, vec in solved[1:]:
        score = mac(vecs[-1], vec, weight)  # (families, candidates)
        rows, cols = scipy.optimize.linear_sum_assignment(-score)
        pick = cols[np.argsort(rows)]
        lams.append(lam[pick])
        vecs.append(vec[:, pick])
    return np.array(lams), vecs
