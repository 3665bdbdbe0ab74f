"""Component-mode mistuning (CMM): a reduced model of a sparse FE sector.

The per-pattern cost does not depend on the mesh. Built once, from the sparse sector
(:mod:`patopt.models.sparse_sector`, nothing dense of the sector or the disc):

1. the tuned system modes of the kept families at every nodal diameter, by shift-invert
   Lanczos, families tracked across NDs by MAC (any mode interleaved below the highest
   kept one at an ND is kept too, so no resonance inside the band is left out);
2. the static residual correction: per ND, ``(K(n) - sigma M(n))^-1 l`` minus its
   kept-mode part for the engine-order force ``l``, for the mistuning loads of the
   cantilevered blade's own modes (``Mb psi`` or ``Kb psi``, ``load_modes`` of them)
   and for the mistuning loads ``Bm y`` of the dominant blade shapes ``y`` of the kept
   modes over all NDs (``shape_loads`` of them: the first-order change of the kept
   modes under blade mistuning), then Rayleigh-Ritz in that span;
3. the blade mistuning projected once onto a blade component basis: the cantilevered
   blade motion of every reduced basis vector, ``Bm``-orthonormalised and compressed
   (``Bm`` the blade's mass or stiffness matrix); blade j's mistuning ``v_j Bm`` is then
   ``v_j G_j^T G_j`` in the reduced coordinates with ``G_j`` of size (r, m), exact for
   the reduced basis. With ``v_j = (1 + d_j)^-2 - 1`` (mass) or ``(1 + d_j)^2 - 1``
   (stiffness) every cantilevered blade frequency moves by exactly ``1 + d_j``: the
   thesis' blade frequency deviations (blade density or Young's modulus).

Per pattern, the ``m = N x (modes + residuals per ND)`` reduced eigenproblem is solved by
:mod:`patopt.models._fastpath` from per-blade tables (``O(N m^2)`` plus one ``eigh``),
whatever the sector's size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from patopt.engine.checks import (
    check_choice,
    check_int,
    check_loss_factor,
    check_positive,
)
from patopt.models import _fastpath
from patopt.models.base import MISTUNING_KINDS, freeze
from patopt.models.reduced import ACCURATE_RANGE, LOAD_SHAPES, RANK_TOL, ReducedOperators
from patopt.models.registry import register_model
from patopt.models.sparse_sector import SparseSector, as_sparse, ritz

__all__ = ["CMMModel"]

#: Relative Bm-energy below which a direction of the blade component basis is dropped.
BLADE_TOL = 1e-13
#: Default ``shape_loads`` by mistuning kind: the dominant blade shapes of the kept tuned
#: modes whose mistuning loads ``Bm y`` get static residuals at every ND. Stiffness
#: mistuning of a solid blade needs them (set by experiment,
#: benchmarks/bench_fe_levers.py: on the 720-DOF tetrahedral plate at +-20 % the worst AF
#: error falls from 1.7e-2 with the cantilevered-mode load alone to 1.3e-3 with 8); mass
#: mistuning does not (the beam and grillage sectors meet the targets without them).
SHAPE_LOADS = {"mass": 0, "stiffness": 8}
#: Relative Bm-energy below which a kept-mode blade shape gives no load (rank).
SHAPE_TOL = 1e-10


def _wave_rows(rows: np.ndarray, nd: int, n_blades: int) -> np.ndarray:
    """Rows of the real assembled vectors of sector vectors at ND ``nd``, every blade.

    Parameters
    ----------
    rows : ndarray, shape (d, m)
        Sector vectors (or linear images of them) at some rows.

    Returns
    -------
    ndarray, shape (N, d, m) for ND 0 and N/2, else (N, d, 2m): the cosine vectors then
    the sine vectors (:func:`patopt.models.cyclic._assembled`).
    """
    j = np.arange(n_blades)
    phase = np.exp(2j * np.pi * nd * j / n_blades)[:, None, None] / np.sqrt(n_blades)
    wave = phase * rows[None, :, :]
    if nd == 0 or 2 * nd == n_blades:
        return wave.real
    return np.sqrt(2.0) * np.concatenate([wave.real, wave.imag], axis=2)


def _blade_mode_loads(sector: SparseSector, blade: np.ndarray, count: int):
    """The cantilevered blade's lowest modes and their mass loads.

    Parameters
    ----------
    sector : SparseSector
    blade : ndarray of int, shape (s,)
        The blade DOFs (full numbering, root excluded: the blade is clamped there).
    count : int

    Returns
    -------
    lam : ndarray, shape (count,)
        Squared cantilevered blade frequencies, (rad/s)^2, ascending.
    loads : ndarray, shape (s, count)
        ``Mbb psi_k`` on the blade DOFs, ``psi^T Mbb psi = I``.
    """
    lam, psi, mbb = _cantilever_modes(sector, blade, count)
    psi = psi / np.sqrt(np.einsum("ik,ik->k", psi, mbb @ psi))[None, :]
    return lam, mbb @ psi


def _cantilever_modes(sector: SparseSector, blade: np.ndarray, count: int):
    """The cantilevered blade's ``count`` lowest modes: ``(lam, psi, Mbb)``, ascending,
    ``psi`` (s, count) as shift-invert Lanczos returns them (about Mbb-orthonormal)."""
    kbb = scipy.sparse.csc_array(sector.stiffness[blade][:, blade])
    mbb = scipy.sparse.csc_array(sector.mass[blade][:, blade])
    lam, psi = scipy.sparse.linalg.eigsh(kbb, count, mbb, sigma=0.0, which="LM")
    order = np.argsort(lam)
    return lam[order], psi[:, order], mbb


def _ritz(k, m, z: np.ndarray):
    return ritz(k, m, z, RANK_TOL)


@register_model(
    "cmm",
    kinds={
        "blade_dofs": "ints",
        "force_dofs": "ints",
        "response_dofs": "ints",
        "low_dofs": "ints",
        "high_dofs": "ints",
        "families": "ints",
        "target": "ints",
    },
)
@dataclass(frozen=True, kw_only=True, eq=False)
class CMMModel(ReducedOperators):
    r"""Component-mode mistuning reduced model of a (big, sparse) FE sector.

    Parameters
    ----------
    n_blades : int
    sector_stiffness, sector_mass : sparse matrix or array_like, shape (n_full, n_full)
        The full FE sector (both cyclic boundaries), N/m and kg; kept sparse.
    low_dofs, high_dofs : sequence of int
        Paired cyclic boundary DOFs, in the sector's cylindrical frame.
    blade_dofs, force_dofs, response_dofs : sequence of int
        Full-numbering DOFs: the cantilevered blade (all blade DOFs above the root), the
        engine-order force, the blade response.
    loss_factor : float
    mistuning : {"mass", "stiffness"}
        Blade frequency deviations realised by the blade density or Young's modulus.
    families : sequence of int, optional
        Mode families kept (numbered by frequency at ND 0, tracked by MAC); default
        ``[0, 1]``.
    target : sequence of int, optional
        Families the default band targets (consecutive; default the lowest kept).
    blade_mass_matrix, blade_stiffness_matrix : sparse matrix, optional
        ``Mb``/``Kb`` in the full numbering, zero at the high DOFs (default: the sector
        matrix on the blade DOFs, i.e. the cantilevered blade).
    shift : float
        Shift ``sigma`` of the sparse factorisations, (rad/s)^2 (default 0).
    residual : bool
        Static residual correction (default True).
    load_modes : int, optional
        Cantilevered blade modes whose mistuning loads ``Bm psi`` get residual vectors
        (default 0 for mass, 1 for stiffness mistuning).
    shape_loads : int, optional
        Blade shapes of the kept tuned modes whose mistuning loads get residual vectors
        at every ND (default ``SHAPE_LOADS``: 0 for mass, 8 for stiffness
        mistuning). The shapes are the blade motion (``Bm``'s support, full sector) of
        every kept mode at every ND, real and imaginary parts; the ``shape_loads``
        directions of most ``Bm``-energy among them (eigenvectors of their ``Bm`` Gram
        matrix) give loads ``Bm y``, folded onto each ND. A kept mode's first-order
        change under blade mistuning is the static response to exactly such loads (at
        every ND: a mistuning pattern couples all of them), whereas the cantilevered
        blade's modes (``load_modes``) have no motion at the blade root and the cyclic
        faces, where a solid blade's modes do. Each adds one Ritz vector per ND
        (``N`` reduced DOFs).
    accurate_range : float
        Largest ``|deviation|`` treated as accurate (warned beyond).
    boundary_frame : {"cylindrical", "cartesian"}
        Frame of the cyclic boundary DOFs (:class:`~patopt.models.sparse_sector.SparseSector`);
        Cartesian boundary DOFs are (x, y, z) node triples, disc axis z.
    deviation_modes : int
        Cantilevered blade modes ``m`` whose frequency deviations may be given one by one
        (default 1). With ``m > 1`` the model also takes deviations of shape
        ``(B, N, m)``: ``d[b, j, k]`` shifts blade j's k-th cantilevered mode (ascending
        frequency) by the factor ``1 + d[b, j, k]``, and every mode above the m-th
        shifts with the last one; ``(B, N)`` keeps meaning every mode of blade j shifts
        by ``d[b, j]``. Blade j's mistuning is then ``v_j,m Bm + sum_{k<m} (v_j,k -
        v_j,m) p_k p_k^T`` with ``p_k = Mbb psi_k`` (mass) or ``sqrt(lambda_k) Mbb
        psi_k`` (stiffness; ``psi_k``, ``lambda_k`` the cantilevered blade's modes,
        ``psi^T Mbb psi = I``), exact for the blade's own matrix ``Bm``. The search,
        Monte Carlo and study commands give one value per blade (every mode alike);
        only ``patopt evaluate --deviations`` reads ``N x m`` values per pattern.
    """

    n_blades: int
    sector_stiffness: object
    sector_mass: object
    low_dofs: object
    high_dofs: object
    blade_dofs: object
    force_dofs: object
    response_dofs: object
    loss_factor: float
    mistuning: str = "mass"
    families: object = None
    target: object = None
    blade_mass_matrix: object = None
    blade_stiffness_matrix: object = None
    shift: float = 0.0
    residual: bool = True
    load_modes: int | None = None
    shape_loads: int | None = None
    accurate_range: float = ACCURATE_RANGE
    boundary_frame: str = "cylindrical"
    deviation_modes: int = 1
    _ops: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        sector = SparseSector(
            self.sector_stiffness,
            self.sector_mass,
            self.low_dofs,
            self.high_dofs,
            self.n_blades,
            self.boundary_frame,
        )
        s(self, "n_blades", sector.n_blades)
        s(self, "sector_stiffness", sector.stiffness)
        s(self, "sector_mass", sector.mass)
        s(self, "loss_factor", check_loss_factor(self.loss_factor))
        check_choice("mistuning", self.mistuning, MISTUNING_KINDS)
        if not isinstance(self.residual, (bool, np.bool_)):
            raise ValueError(f"residual must be true or false, got {self.residual!r}")
        s(self, "accurate_range", check_positive("accurate_range", self.accurate_range))
        try:
            shift = float(self.shift)
        except (TypeError, ValueError):
            shift = -1.0
        if not np.isfinite(shift) or shift < 0:
            raise ValueError(f"shift must be a number >= 0 ((rad/s)^2), got {self.shift!r}")
        s(self, "shift", shift)
        loads = LOAD_SHAPES[self.mistuning] if self.load_modes is None else self.load_modes
        s(self, "load_modes", check_int("load_modes", loads, minimum=0))
        shapes = SHAPE_LOADS[self.mistuning] if self.shape_loads is None else self.shape_loads
        s(self, "shape_loads", check_int("shape_loads", shapes, minimum=0))
        s(self, "deviation_modes", check_int("deviation_modes", self.deviation_modes, minimum=1))
        families, target = self._families(sector.n_dofs)
        s(self, "families", np.array(families))
        s(self, "target", np.array(target))
        dofs = {k: sector.kept(k, getattr(self, k)) for k in ("blade_dofs", "force_dofs")}
        dofs["response_dofs"] = sector.kept("response_dofs", self.response_dofs)
        dofs["blade_full"] = np.asarray(self.blade_dofs, dtype=int)
        if self.deviation_modes >= len(dofs["blade_full"]) - 1:
            raise ValueError(
                f"deviation_modes must be less than {len(dofs['blade_full']) - 1} (the blade "
                f"has {len(dofs['blade_full'])} DOFs), got {self.deviation_modes}"
            )
        bm = self._blade_matrix(sector, dofs["blade_full"])
        self._ops.update(sector=sector, blade_matrix=bm, dofs=dofs)
        per_nd, tuned = self._nd_bases(sector, families, target, dofs, bm)
        self._assemble(per_nd, tuned, target, dofs, bm)

    def _families(self, n: int):
        fams = [0, 1] if self.families is None else self.families
        fams = np.atleast_1d(np.asarray(fams))
        if fams.size == 0 or not np.issubdtype(fams.dtype, np.integer):
            raise ValueError(f"families must be a list of family indices, got {self.families!r}")
        if fams.min() < 0 or fams.max() >= n - 4:
            raise ValueError(f"families must be in 0..{n - 5}, got {fams.tolist()}")
        if len(np.unique(fams)) != fams.size:
            raise ValueError(f"families must not repeat, got {fams.tolist()}")
        families = sorted(int(f) for f in fams)
        if self.target is None:
            target = families[:1]
        else:
            target = sorted(int(check_int("target", int(t), minimum=0)) for t in self.target)
            if not target or not set(target) <= set(families):
                raise ValueError(f"target must be among families {families}, got {target}")
        if target != list(range(target[0], target[-1] + 1)):
            raise ValueError(f"target families must be consecutive, got {target}")
        return families, target

    def _blade_matrix(self, sector: SparseSector, blade: np.ndarray):
        """``Bm`` in the full sector numbering (sparse): given, or the sector matrix on
        the blade DOFs. A given one may touch both cyclic faces: sector j's share at its
        high DOFs acts on sector j+1's low DOFs, as in the assembly of K."""
        name = "blade_mass_matrix" if self.mistuning == "mass" else "blade_stiffness_matrix"
        given = getattr(self, name)
        if given is not None:
            bm = sector.to_frame(as_sparse(name, given, sector.n_full))
        else:
            whole = sector.mass if self.mistuning == "mass" else sector.stiffness
            sub = scipy.sparse.coo_array(whole[blade][:, blade])
            n = sector.n_full
            bm = scipy.sparse.csr_array((sub.data, (blade[sub.row], blade[sub.col])), shape=(n, n))
        if bm.count_nonzero() == 0:
            raise ValueError(f"{name} must not be all zero (it carries the mistuning)")
        return as_sparse(name, bm)

    def _loads(self, sector: SparseSector, dofs, bm) -> np.ndarray:
        """Load shapes for the residual vectors (n, p): the force, the blade-mode loads
        (``Bm psi`` of the cantilevered blade's modes, folded onto the kept DOFs)."""
        n = sector.n_dofs
        force = np.zeros((n, 1))
        force[dofs["force_dofs"], 0] = 1.0
        if not self.load_modes:
            return force
        blade = dofs["blade_full"]
        count = min(self.load_modes, len(blade) - 1)
        _, psi, _ = _cantilever_modes(sector, blade, count)
        full = np.zeros((sector.n_full, count))
        full[blade] = psi
        return np.column_stack([force, sector.transform(0).T @ (bm @ full)])

    def _nd_bases(self, sector: SparseSector, families, target, dofs, bm):
        """Per ND: Ritz vectors (n, q) and values (q,) of the kept modes + residuals."""
        nf = max(families) + 1
        lam_t, vec_t = sector.tuned_families(nf, self.shift)
        kept = []
        for nd, (lam, vec) in enumerate(sector.solved_modes(nf, self.shift)):
            top = lam_t[nd, families].max() * (1 + 1e-9)
            y = np.column_stack([vec_t[nd][:, families], vec[:, lam <= top]])
            k, m = sector.at(nd)
            kept.append(_ritz(k, m, y))  # the kept modes, M-orthonormal, deduplicated
        if not self.residual:
            return kept, np.sqrt(lam_t[:, target])
        loads = self._loads(sector, dofs, bm)
        shapes = self._shape_loads(sector, kept, bm)
        out = []
        for nd, (x, theta) in enumerate(kept):
            k, m = sector.at(nd)
            lnd = loads
            if shapes is not None:
                lnd = np.column_stack([loads, sector.transform(nd).conj().T @ shapes])
            full = sector.solve(nd, lnd, self.shift)
            r = full - x @ ((x.conj().T @ lnd) / (theta - self.shift)[:, None])
            out.append(_ritz(k, m, np.column_stack([x, r])))
        return out, np.sqrt(lam_t[:, target])

    def _shape_loads(self, sector: SparseSector, kept, bm):
        """The mistuning loads ``Bm y`` (n_full, p) of the ``shape_loads`` dominant blade
        shapes ``y`` of the kept modes (see the class docstring), or None."""
        if not self.shape_loads:
            return None
        support = np.flatnonzero(np.asarray(abs(bm).sum(axis=0)).ravel() > 0)
        bs = scipy.sparse.csr_array(bm[support][:, support])
        parts = []
        for nd, (x, _) in enumerate(kept):
            f = (sector.transform(nd) @ x)[support]
            parts += [f.real, f.imag] if np.iscomplexobj(f) else [f]
        s_mat = np.column_stack(parts)
        gram = s_mat.T @ (bs @ s_mat)
        e, u = np.linalg.eigh((gram + gram.T) / 2)
        keep = np.flatnonzero(e > SHAPE_TOL * e.max())[::-1][: self.shape_loads]
        y = s_mat @ (u[:, keep] / np.sqrt(e[keep]))
        return bm[:, support] @ y

    def _blade_basis(self, full, bs) -> np.ndarray:
        """The blade component basis B (s, r), ``B^T Bs B = I``, spanning the blade
        motion (full-sector rows of the blade support) of every Ritz vector, real and
        imaginary parts, compressed."""
        parts = [p for x in full for p in (x.real, x.imag)]
        s_mat = np.column_stack(parts)
        gram = s_mat.T @ (bs @ s_mat)
        e, u = np.linalg.eigh((gram + gram.T) / 2)
        keep = e > BLADE_TOL * e.max()
        return s_mat @ (u[:, keep] / np.sqrt(e[keep]))

    def _assemble(self, per_nd, tuned, target, dofs, bm) -> None:
        """Real assembled reduced basis at the force/response rows and the blade factor."""
        nb = self.n_blades
        support = np.flatnonzero(np.asarray(abs(bm).sum(axis=0)).ravel() > 0)
        bs = scipy.sparse.csr_array(bm[support][:, support])
        sector = self._ops["sector"]
        full = [(sector.transform(nd) @ x)[support] for nd, (x, _) in enumerate(per_nd)]
        b = self._blade_basis(full, bs)
        lam, force, resp, factor = [], [], [], []
        for nd, (x, theta) in enumerate(per_nd):
            real = nd == 0 or 2 * nd == nb
            lam.append(theta if real else np.concatenate([theta, theta]))
            fr = x[dofs["force_dofs"]].sum(axis=0, keepdims=True)
            force.append(_wave_rows(fr, nd, nb)[:, 0, :])  # (N, q)
            resp.append(_wave_rows(x[dofs["response_dofs"]], nd, nb))
            factor.append(_wave_rows(b.T @ (bs @ full[nd]), nd, nb))
        modes = self._mode_rows(per_nd, dofs)
        lam = np.concatenate(lam)
        order = np.argsort(lam, kind="stable")
        lam = lam[order]
        if lam[0] <= 0:
            raise ValueError("the tuned sector must be positive definite (a rigid-body mode?)")
        force = np.concatenate(force, axis=1)[:, order]
        resp = np.concatenate(resp, axis=2)[:, :, order].reshape(-1, lam.size)
        factor = np.concatenate(factor, axis=2)[:, :, order].reshape(-1, lam.size)
        scale = np.sqrt(lam) if self.mistuning == "mass" else np.ones_like(lam)
        basis = _fastpath.TunedBasis(
            self.mistuning,
            lam,
            np.ascontiguousarray(factor / scale[None, :]),
            np.ones(b.shape[1]),
            np.zeros((0, lam.size)),
        )
        mode_basis = None
        if modes is not None:  # channels per blade: Bm (r rows), then p_k (padded to r)
            nr = b.shape[1]
            aug = np.zeros((nb, self.deviation_modes, nr, lam.size))
            aug[:, 0] = factor.reshape(nb, nr, lam.size)
            aug[:, 1:, 0, :] = np.concatenate(modes, axis=2)[:, :, order]
            aug = aug.reshape(-1, lam.size) / scale[None, :]
            mode_basis = _fastpath.TunedBasis(
                self.mistuning, lam, np.ascontiguousarray(aug), np.ones(nr), np.zeros((0, lam.size))
            )
        # the targeted modes: every tuned mode within the targeted families' frequency
        # range (N per family where families do not overlap; more where another family
        # crosses into that range, so the default band is the families' own range)
        lo, hi = float(tuned.min()) ** 2, float(tuned.max()) ** 2
        # (the Ritz values nearest the Lanczos range ends: on ill-conditioned sectors
        # the two differ by more than rounding)
        lo = min(lo, float(lam[np.argmin(np.abs(lam / lo - 1))]))
        hi = max(hi, float(lam[np.argmin(np.abs(lam / hi - 1))]))
        first = int(np.searchsorted(lam, lo * (1 - 1e-9)))
        last = int(np.searchsorted(lam, hi * (1 + 1e-9), side="right"))
        self._ops.update(
            basis=basis,
            mode_basis=mode_basis,
            static_lam=np.zeros(0),
            lam=lam,
            scale=scale,
            family_slice=slice(first, max(last, first + 1)),
            force_rows=force / scale[None, :],
            response=np.ascontiguousarray(resp / scale[None, :]),
            blade=None,
            n_response=len(dofs["response_dofs"]),
            tuned=freeze(tuned),
            warned=False,
            blade_rank=b.shape[1],
        )

    def _mode_rows(self, per_nd, dofs):
        """Per ND, the mode-channel rows ``p_k^T x`` of every blade (N, m - 1, q'), or
        None for ``deviation_modes = 1`` (see the class docstring)."""
        m = self.deviation_modes
        if m == 1:
            return None
        lam, p = _blade_mode_loads(self._ops["sector"], dofs["blade_full"], m - 1)
        if self.mistuning == "stiffness":
            p = p * np.sqrt(lam)[None, :]
        blade = dofs["blade_dofs"]
        return [_wave_rows(p.T @ x[blade], nd, self.n_blades) for nd, (x, _) in enumerate(per_nd)]

    def _basis(self, d) -> _fastpath.TunedBasis:
        if np.ndim(d) == 3:
            if self._ops["mode_basis"] is None:
                raise ValueError(
                    f"deviations of shape {np.shape(d)} give several blade modes, but the "
                    "model mistunes its blade modes together (deviation_modes = 1)"
                )
            return self._ops["mode_basis"]
        return self._ops["basis"]

    def _values(self, d):
        v = super()._values(d)
        if v.ndim == 2:
            return v
        last = v[:, :, -1:]
        return np.concatenate([last, v[:, :, :-1] - last], axis=2).reshape(len(v), -1)

    @property
    def sector(self) -> SparseSector:
        """The sparse FE sector (its tuned modes per nodal diameter are cached)."""
        return self._ops["sector"]

    def family_table(self) -> np.ndarray:
        """Tuned frequencies of the kept families, rad/s, shape (N//2 + 1, n_families):
        row n is nodal diameter n, columns in ``families`` order (tracked by MAC)."""
        lam, _ = self.sector.tuned_families(int(max(self.families)) + 1, self.shift)
        return np.sqrt(lam[:, self.families])

    def symmetries(self) -> frozenset:
        """Rotation always; reflection (EO reversal) when the sector coupling is symmetric."""
        sector = self._ops["sector"]
        ok = True
        for a in (sector.stiffness, sector.mass):
            c = sector.coupling(a)
            d = c - c.T
            scale = max(float(abs(c).max()), 1e-300)
            ok = ok and (d.nnz == 0 or float(abs(d).max()) <= 1e-12 * scale)
        return frozenset({"rotation", "reflection"} if ok else {"rotation"})
