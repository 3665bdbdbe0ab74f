"""A multi-family reduced model of a cyclic sector: subset of nominal modes + residual."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from patopt.engine.checks import check_int, check_positive
from patopt.engine.modal import ModalSystem
from patopt.models import _fastpath
from patopt.models.base import BladedDiscModel, freeze
from patopt.models.cyclic import CyclicModel, _assembled, _nd_modes, check_not_rotating
from patopt.models.registry import register_model
from patopt.models.rotating_reduced import RotatingReducedModel

__all__ = ["ReducedModel", "ReducedRangeWarning"]

#: Default accurate range of a reduced model, |deviation|: on the example sector, two
#: families with residual stay within 0.5 % of the exact AF up to +-40 % (the largest
#: range measured; README, "FE sectors and reduced models"). Measure your own sector.
ACCURATE_RANGE = 0.40


#: Mistuning load shapes per kept family whose static residuals augment the basis, by
#: mistuning kind (stiffness mistuning at the blade root needs them, mass does not).
LOAD_SHAPES = {"mass": 0, "stiffness": 1}
#: Relative eigenvalue of the reduced mass below which basis vectors are dependent.
RANK_TOL = 1e-12


class ReducedRangeWarning(UserWarning):
    """A reduced model is used with deviations beyond its accurate range."""


def _circulant_apply(a0, a1, x, n_blades):
    """Block-circulant (A0 on the diagonal, A1 to the next sector) times x (N*n, k)."""
    n = a0.shape[0]
    xs = x.reshape(n_blades, n, -1)
    out = np.einsum("ab,jbk->jak", a0, xs)
    out += np.einsum("ab,jbk->jak", a1, np.roll(xs, -1, axis=0))
    out += np.einsum("ba,jbk->jak", a1, np.roll(xs, 1, axis=0))
    return out.reshape(x.shape)


class ReducedOperators(BladedDiscModel):
    """The per-pattern side of a reduced model, shared by :class:`ReducedModel` and
    :class:`patopt.models.cmm.CMMModel`: everything works from ``self._ops`` (the
    :class:`~patopt.models._fastpath.TunedBasis`, the tuned eigenvalues, the force and
    response rows, the targeted modes) and ``mistuning``, ``loss_factor``,
    ``n_blades``, ``accurate_range``.
    """

    _ops: dict

    @property
    def n_reduced(self) -> int:
        """Reduced DOFs (kept modes plus residual vectors)."""
        return self._ops["lam"].size

    def tuned_family_frequencies(self) -> np.ndarray:
        t = self._ops["tuned"]
        return np.array(t[:, 0] if t.shape[1] == 1 else t)

    def _check_range(self, d) -> None:
        worst = float(np.abs(d).max()) if d.size else 0.0
        if worst > self.accurate_range and not self._ops["warned"]:
            self._ops["warned"] = True
            warnings.warn(
                f"reduced model used at deviations up to {worst:.1%}, beyond its accurate "
                f"range +-{self.accurate_range:.0%} (AF errors grow past 1 %); use the exact "
                'model ([model] type = "cyclic") there',
                ReducedRangeWarning,
                stacklevel=3,
            )

    def _basis(self, d) -> _fastpath.TunedBasis:
        """The tuned factorisation the deviations ``d`` (B, N) use (a model with
        per-blade-mode deviations has a second one for (B, N, m))."""
        return self._ops["basis"]

    def _values(self, d):
        d = np.asarray(d, dtype=float)
        self._check_range(d)
        return (1.0 + d) ** -2 - 1.0 if self.mistuning == "mass" else (1.0 + d) ** 2 - 1.0

    def _eig(self, deviations):
        lam, coords = _fastpath.eig_coordinates(self._basis(deviations), self._values(deviations))
        if lam[:, 0].min() <= 0:
            raise ValueError("the mistuned reduced stiffness is not positive definite")
        static = self._ops["static_lam"]
        if static.size:  # uncoupled static-residual modes
            b, mc = lam.shape
            m = mc + static.size
            full = np.zeros((b, m, m))
            full[:, :mc, :mc] = coords
            full[:, np.arange(mc, m), np.arange(mc, m)] = 1.0
            lam = np.concatenate([lam, np.broadcast_to(static, (b, static.size))], axis=1)
            order = np.argsort(lam, axis=1, kind="stable")
            lam = np.take_along_axis(lam, order, axis=1)
            coords = np.take_along_axis(full, order[:, None, :], axis=2)
        return lam, coords

    def _force(self, engine_orders):
        nb = self.n_blades
        phase = np.exp(2j * np.pi * np.outer(np.arange(nb), engine_orders) / nb)
        return self._ops["force_rows"].T @ phase

    @property
    def n_response(self) -> int:
        return self._ops["n_response"]

    def _response(self, modes):
        return self._ops["response"] @ modes

    def _family_modes(self) -> slice:
        return self._ops["family_slice"]

    def modal_system(self, deviations, engine_orders, blade_vectors: bool = False):
        """The :class:`~patopt.engine.modal.ModalSystem` (``z = w^2``) of a batch of patterns.

        The coupled modes come from the per-pattern eigenproblem; the uncoupled static
        residual modes (tuned, identity coordinates) are appended as they are, without
        forming the full coordinate matrix, and merged by frequency only if they
        interleave with the coupled ones.
        """

        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        lam, coords = _fastpath.eig_coordinates(self._basis(d), self._values(d))
        if lam[:, 0].min() <= 0:
            raise ValueError("the mistuned reduced stiffness is not positive definite")
        force = self._force(np.atleast_1d(np.asarray(engine_orders)))  # (m_all, E)
        mc = lam.shape[1]
        ct = np.swapaxes(coords, 1, 2)
        fc = force[:mc]
        modal_force = (ct @ fc.real) + 1j * (ct @ fc.imag)
        resp_all = self._ops["response"]
        response = resp_all[:, :mc] @ coords
        if blade_vectors and self._ops["blade"] is None:
            raise ValueError(
                f"{type(self).__name__} keeps no mode shapes at the blade DOFs "
                "(blade_vectors, for sensitivities): use the exact or the reduced model"
            )
        right = self._ops["blade"][:, :mc] @ coords if blade_vectors else None
        static = self._ops["static_lam"]
        if static.size:
            b, ms = len(d), static.size
            lam = np.concatenate([lam, np.broadcast_to(static, (b, ms))], axis=1)
            modal_force = np.concatenate(
                [modal_force, np.broadcast_to(force[mc:], (b,) + force[mc:].shape)], axis=1
            )
            response = np.concatenate(
                [response, np.broadcast_to(resp_all[:, mc:], (b,) + resp_all[:, mc:].shape)],
                axis=2,
            )
            if right is not None:
                blade = self._ops["blade"][:, mc:]
                right = np.concatenate([right, np.broadcast_to(blade, (b,) + blade.shape)], 2)
            if static.min() <= lam[:, mc - 1].max():  # interleaved: sort by frequency
                order = np.argsort(lam, axis=1, kind="stable")
                lam = np.take_along_axis(lam, order, axis=1)
                modal_force = np.take_along_axis(modal_force, order[:, :, None], axis=1)
                response = np.take_along_axis(response, order[:, None, :], axis=2)
                if right is not None:
                    right = np.take_along_axis(right, order[:, None, :], axis=2)
        left = None if right is None else np.swapaxes(right, 1, 2)
        return ModalSystem(
            poles=lam * (1.0 + 1j * self.loss_factor),
            response=np.ascontiguousarray(response),
            modal_force=np.ascontiguousarray(modal_force),
            variable="w2",
            band_modes=self._family_modes(),
            loss_factor=self.loss_factor,
            n_response=self.n_response,
            blade_right=right,
            blade_left=left,
        )

    def reduced_matrices(self, deviations):
        """Mistuned reduced stiffness and mass, shape (n_reduced, n_reduced) each.

        In the reduced coordinates ``q`` (physical DOFs ``x = T q``, ``T^T M_t T = I``),
        with the residual-corrected blade mistuning values.
        """
        d = np.asarray(deviations, dtype=float)[None]
        basis = self._basis(d)
        v = self._values(d)[0][:, None]
        if basis.flex is not None:
            v = v / (1.0 + v * basis.flex[None, :])
        w = (v * basis.sign[None, :]).ravel()
        g = basis.factor * (np.sqrt(basis.lam)[None, :] if self.mistuning == "mass" else 1.0)
        lam = self._ops["lam"]
        update = np.zeros((lam.size, lam.size))
        mc = basis.lam.size
        update[:mc, :mc] = g.T @ (w[:, None] * g)
        k, m = np.diag(lam), np.eye(lam.size)
        if self.mistuning == "mass":
            return k, m + update
        return k + update, m

    def direct_response(self, deviations, engine_order: int, frequencies) -> np.ndarray:
        """Blade responses by a dense solve of the reduced matrices (for checks).

        Returns
        -------
        ndarray, shape (F, N * n_response), complex
        """
        k, m = self.reduced_matrices(deviations)
        scale = self._ops["scale"]
        f = self._force(np.array([int(engine_order) % self.n_blades]))[:, 0] * scale
        w = np.asarray(frequencies, dtype=float)
        a = k[None] * (1 + 1j * self.loss_factor) - (w**2)[:, None, None] * m[None]
        q = np.linalg.solve(a, np.broadcast_to(f, (len(w), len(f)))[..., None])[..., 0]
        return q @ (self._ops["response"] * scale).T

    def _check_band_overlap(self) -> None:
        lam = np.sort(self._ops["lam"])
        fam = self._ops["family_slice"]
        if fam.start > 0 and lam[fam.start - 1] >= lam[fam.start]:
            raise ValueError("the targeted families overlap the modes below; give a band")
        if fam.stop < lam.size and lam[fam.stop] <= lam[fam.stop - 1]:
            raise ValueError("the targeted families overlap the modes above; give a band")


@register_model(
    "reduced",
    kinds={
        "source": "model",
        "families": "ints",
        "band": "floats",
        "target": "ints",
        "tuned_frequencies": "floats",
    },
)
@dataclass(frozen=True, kw_only=True, eq=False)
class ReducedModel(ReducedOperators):
    r"""Several mode families of a cyclic sector: subset of nominal modes with residual.

    The tuned modes of the chosen families (N per family, from the sector at every
    nodal diameter) span the reduced space. With ``residual`` (default):

    * it is augmented by the static residuals, for the modes left out, of the
      engine-order force and of ``load_shapes`` mistuning load shapes per targeted
      family, ``K^{-1} l - sum_kept phi phi^T l / lambda`` (N vectors per load, one per
      travelling-wave harmonic; stiffness- and mass-orthogonal to the kept modes);
    * the remaining modes are condensed out of the blade mistuning as quasi-static and
      blade-local (a Schur complement by Woodbury's identity): a blade's mistuning value
      ``v`` acts as ``v / (1 + v f)`` along the eigenvectors of the blade's residual
      flexibility ``f`` (only when every family below the targeted ones is kept);
    * the force residuals then stay uncoupled tuned modes (M-orthogonalised to the
      coupled basis), so only the kept modes and the mistuning-load residuals enter the
      per-pattern eigenproblem. With mass mistuning this is exact (it leaves the static
      response ``K^{-1} f`` unchanged); with stiffness mistuning the mistuned static
      response differs, but on the example sector keeping them uncoupled adds at most
      0.01 % AF error at +-5 % (0.2 % at +-40 %) and saves a quarter of the coupled
      DOFs (README, "FE sectors and reduced models").

    In that basis the tuned matrices are diagonal and blade mistuning (mass or
    stiffness, as the source model's) is a low-rank update, solved as in the source
    model's fast path. Past ``accurate_range`` a :class:`ReducedRangeWarning` is issued.

    Parameters
    ----------
    source : CyclicModel or LumpedDisc
        The exact model (in a config: a ``[model.source]`` table or a TOML file name).
    families : sequence of int, optional
        Mode families kept (0 = lowest). Default: from ``band``, else the source
        model's targeted family and the one above it.
    band : (float, float), optional
        Keep every family with a tuned frequency in [low, high] (source frequency unit).
    residual : bool
        Add the static residual of the force for the modes left out (default True).
    target : sequence of int, optional
        Families the default excitation band targets (default: the source model's
        family if kept, else all families in ``band`` or all kept families).
    accurate_range : float
        Largest ``|deviation|`` treated as accurate (default 0.40, measured in the FE
        guide of the documentation).
    load_shapes : int, optional
        Mistuning load shapes (``Mb phi`` or ``Kb phi`` of the kept modes, leading
        singular vectors) per kept family whose static residuals, N vectors each, augment
        the basis with ``residual``. Default 0 for mass and 1 for stiffness mistuning.
    tuned_frequencies : array_like, shape (N//2 + 1, n_families), optional
        The FE code's tuned frequencies per nodal diameter (row) and family (column),
        e.g. a ``nodal_diameter, family, frequency`` CSV, in rad/s or Hz: checked
        against the source sector for the kept families (0.1 %), so a wrong import
        fails early.
    """

    source: object
    families: np.ndarray | None = None
    band: np.ndarray | None = None
    residual: bool = True
    target: np.ndarray | None = None
    accurate_range: float = ACCURATE_RANGE
    load_shapes: int | None = None
    tuned_frequencies: np.ndarray | None = None
    n_blades: int = field(init=False)
    loss_factor: float = field(init=False)
    mistuning: str = field(init=False)
    _ops: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        cyc = getattr(self.source, "cyclic", self.source)
        if not isinstance(cyc, CyclicModel):
            raise ValueError(
                f"source must be a CyclicModel or LumpedDisc, got {type(self.source).__name__}"
            )
        check_not_rotating(cyc, "ReducedModel")
        if not isinstance(self.residual, (bool, np.bool_)):
            raise ValueError(f"residual must be true or false, got {self.residual!r}")
        s(self, "accurate_range", check_positive("accurate_range", self.accurate_range))
        shapes = LOAD_SHAPES[cyc.mistuning] if self.load_shapes is None else self.load_shapes
        s(self, "load_shapes", check_int("load_shapes", shapes, minimum=0))
        s(self, "n_blades", cyc.n_blades)
        s(self, "loss_factor", cyc.loss_factor)
        s(self, "mistuning", cyc.mistuning)
        eig = [_nd_modes(cyc, nd) for nd in range(cyc.n_blades // 2 + 1)]
        freqs = np.sqrt(np.array([w for w, _ in eig]))  # (N//2+1, n)
        families, target = self._choose_families(cyc, freqs)
        if self.tuned_frequencies is not None:
            self._check_reference(freqs, families)
        s(self, "families", np.array(families))
        s(self, "target", np.array(target))
        # the left-out modes can be treated as quasi-static only when every family below
        # the targeted ones is kept
        static = all(f in families for f in range(target[0]))
        cols, uncoupled = self._basis_columns(cyc, eig, families, target, static)
        t, lam = self._ritz(cyc, np.column_stack(cols))
        self._build_operators(cyc, t, lam, freqs, target, static, uncoupled)

    def _blade_matrix(self, cyc):
        return cyc.blade_mass_matrix if self.mistuning == "mass" else cyc.blade_stiffness_matrix

    def _basis_columns(self, cyc, eig, families, target, static):
        """The reduced basis: kept family modes, then the static residuals per harmonic
        of the force and of the mistuning load shapes; and the force residuals kept
        uncoupled (assembled real vectors, lists of ndarray of shape (N*n,))."""
        nb = cyc.n_blades
        nds = range(nb // 2 + 1)
        cols = []
        for f in families:
            for nd in nds:
                cols += _assembled(eig[nd][1][:, f], nd, nb)
        uncoupled = []
        if not self.residual:
            return cols, uncoupled
        loads = self._load_shapes(cyc, eig, target, self._blade_matrix(cyc), self.load_shapes)
        for i, load in enumerate(loads):
            vecs = []
            for nd in nds:
                w, v = eig[nd]
                k = cyc.sector_stiffness_at(nd)
                k = k.real if nd == 0 or 2 * nd == nb else k
                kept = v[:, families]
                full = np.linalg.solve(k, load)
                r = full - kept @ ((kept.conj().T @ load) / w[families])
                if np.linalg.norm(r) > 1e-8 * np.linalg.norm(full):  # else nothing left out
                    vecs += _assembled(r, nd, nb)
            # mass mistuning leaves the static response K^-1 f unchanged: the force
            # residual then needs no coupling to the blades (a much smaller eigh)
            if not vecs:
                continue
            if i == 0 and static and (self.mistuning == "stiffness" or len(loads) == 1):
                uncoupled = vecs
            else:
                cols += vecs
        return cols, uncoupled

    def _build_operators(self, cyc, t, lam, freqs, target, static, uncoupled) -> None:
        """The tuned basis, the uncoupled residual modes and the per-pattern tables."""
        nb, n = cyc.n_blades, cyc.n_sector_dofs
        blade = self._blade_matrix(cyc)
        root = flex = None
        if self.residual and static:  # the blade-local static correction
            lam_ref = float(np.median(freqs[:, target] ** 2))
            root, flex = _fastpath.residual_flexibility(
                cyc._tuned_stiffness(),
                cyc._tuned_mass(),
                t,
                lam,
                blade,
                nb,
                self.mistuning,
                lam_ref,
            )
        basis = _fastpath.modal_basis(t, lam, blade, nb, self.mistuning, root=root, flex=flex)
        shapes, lam_all = basis.shapes, lam
        # x = (shapes * scale) q with M-orthonormal coordinates q (basis.shapes of mass
        # mistuning carry Lambda^-1/2)
        scale = np.sqrt(lam) if self.mistuning == "mass" else np.ones_like(lam)
        t_s, lam_s = (None, [])
        if uncoupled:
            u = np.column_stack(uncoupled)
            u = u - t @ (t.T @ _circulant_apply(cyc.sector_mass, cyc.sector_mass_coupling, u, nb))
            t_s, lam_s = self._ritz(cyc, u)
        if len(lam_s):
            shapes = np.column_stack([shapes, t_s])
            lam_all = np.concatenate([lam, lam_s])
            scale = np.concatenate([scale, np.ones_like(lam_s)])
        order = np.argsort(lam_all, kind="stable")
        lo = freqs[:, target].min() ** 2
        first = int(np.searchsorted(lam_all[order], lo * (1 - 1e-9)))
        fam = slice(first, first + nb * len(target))
        rows = lambda dofs: (np.arange(nb)[:, None] * n + np.asarray(dofs)[None, :]).ravel()  # noqa: E731
        fdofs = rows(cyc.force_dofs)
        f_rows = shapes[fdofs].reshape(nb, len(cyc.force_dofs), -1).sum(axis=1)
        self._ops.update(
            basis=basis,
            static_lam=lam_all[lam.size :],
            lam=lam_all,
            scale=scale,
            family_slice=fam,
            force_rows=f_rows,  # (N, m)
            response=np.ascontiguousarray(shapes[rows(cyc.response_dofs)]),
            blade=np.ascontiguousarray(shapes[rows(cyc.blade_dofs)]),
            n_response=len(cyc.response_dofs),
            tuned=freeze(freqs[:, target]),
            warned=False,
        )

    @staticmethod
    def _ritz(cyc, t):
        """M-orthonormalise the columns of t (dropping dependent ones), diagonalise K."""
        nb = cyc.n_blades
        kt = t.T @ _circulant_apply(cyc.sector_stiffness, cyc.sector_coupling, t, nb)
        mt = t.T @ _circulant_apply(cyc.sector_mass, cyc.sector_mass_coupling, t, nb)
        norm = np.diag(mt)
        ok = norm > 1e-24 * max(norm.max(), 1e-300)  # zero residuals: nothing left out
        if not np.any(ok):
            return np.zeros((t.shape[0], 0)), np.zeros(0)
        t, kt, mt = t[:, ok], kt[np.ix_(ok, ok)], mt[np.ix_(ok, ok)]
        c = 1.0 / np.sqrt(np.diag(mt))
        kt, mt = kt * np.outer(c, c), mt * np.outer(c, c)
        sv, u = np.linalg.eigh((mt + mt.T) / 2)
        keep = sv > RANK_TOL * sv.max()
        x = u[:, keep] / np.sqrt(sv[keep])
        lam, q = np.linalg.eigh(x.T @ ((kt + kt.T) / 2) @ x)
        return (t * c[None, :]) @ (x @ q), lam

    @staticmethod
    def _load_shapes(cyc, eig, families, blade, shapes):
        """Sector load shapes whose static residuals augment the basis.

        The engine-order force, and the mistuning loads ``Mb phi`` (mass) or
        ``Kb phi`` (stiffness) of the targeted families' modes at every nodal diameter,
        compressed to their leading singular vectors (``shapes`` per family).
        """
        n = cyc.n_sector_dofs
        force = np.zeros(n)
        force[cyc.force_dofs] = 1.0
        loads = [blade @ eig[nd][1][:, f] for f in families for nd in range(len(eig))]
        a = np.column_stack([np.real(loads).T, np.imag(loads).T])
        u, sv, _ = np.linalg.svd(a, full_matrices=False)
        p = min(shapes * len(families), int(np.sum(sv > 1e-8 * sv[0])))
        return [force] + [u[:, i] for i in range(p)]

    def _check_reference(self, freqs, families) -> None:
        ref = np.asarray(self.tuned_frequencies, dtype=float)
        ref = ref[:, None] if ref.ndim == 1 else ref
        if ref.ndim != 2 or ref.shape[0] != freqs.shape[0] or ref.shape[1] <= max(families):
            raise ValueError(
                f"tuned_frequencies must be a table of {freqs.shape[0]} nodal diameters x "
                f"at least {max(families) + 1} families, got shape {ref.shape}"
            )
        model = freqs[:, families]
        for scale in (1.0, 2 * np.pi):  # rad/s or Hz
            err = np.abs(ref[:, families] * scale / model - 1)
            if err.max() <= 1e-3:
                return
        nd, k = np.unravel_index(np.argmax(err), err.shape)
        raise ValueError(
            f"tuned_frequencies do not match the source sector: family {families[k]}, nodal "
            f"diameter {nd}: table {ref[nd, families[k]]:g}, sector {model[nd, k]:g} rad/s "
            f"= {model[nd, k] / (2 * np.pi):g} Hz (allowed 0.1 %)"
        )

    def _choose_families(self, cyc, freqs):
        n = cyc.n_sector_dofs
        if self.families is not None and self.band is not None:
            raise ValueError("families and band: give one of them, not both")
        in_band = None
        if self.band is not None:
            try:
                lo, hi = (float(v) for v in np.asarray(self.band, dtype=float).ravel())
            except (TypeError, ValueError):
                raise ValueError(
                    f"band must be two numbers [low, high], got {self.band!r}"
                ) from None
            if not (0 < lo < hi):
                raise ValueError(f"band must satisfy 0 < low < high, got {self.band!r}")
            s_ = [f for f in range(n) if np.any((freqs[:, f] >= lo) & (freqs[:, f] <= hi))]
            if not s_:
                raise ValueError(
                    f"band [{lo:g}, {hi:g}] holds no tuned frequency of the sector (families "
                    f"span {freqs.min():g} to {freqs.max():g})"
                )
            object.__setattr__(self, "band", freeze([lo, hi]))
            families, in_band = s_, s_
        elif self.families is not None:
            fams = np.atleast_1d(np.asarray(self.families))
            if fams.size == 0 or not np.issubdtype(fams.dtype, np.integer):
                raise ValueError(
                    f"families must be a list of family indices, got {self.families!r}"
                )
            if fams.min() < 0 or fams.max() >= n:
                raise ValueError(f"families must be in 0..{n - 1}, got {fams.tolist()}")
            if len(np.unique(fams)) != fams.size:
                raise ValueError(f"families must not repeat, got {fams.tolist()}")
            families = sorted(int(f) for f in fams)
        else:
            families = sorted({cyc.family, min(cyc.family + 1, n - 1)})
        if self.target is not None:
            target = sorted(int(check_int("target", int(t), minimum=0)) for t in self.target)
            if not set(target) <= set(families):
                raise ValueError(f"target must be among families {families}, got {target}")
        elif in_band is not None:
            target = in_band
        else:
            target = [cyc.family] if cyc.family in families else families
        if target != list(range(target[0], target[-1] + 1)):
            raise ValueError(f"target families must be consecutive, got {target}")
        return families, target

    @classmethod
    def from_cyclic(
        cls, model, families=None, band=None, residual: bool = True, **kwargs
    ) -> ReducedModel | RotatingReducedModel:
        """Reduce a cyclic (or lumped) model to some of its mode families.

        On a rotating model (``omega_rotation != 0`` with ``sector_gyroscopic``) it
        returns a :class:`~patopt.models.RotatingReducedModel` on ``families`` (default
        the targeted family and the one above) instead, the Coriolis coupling kept; with
        ``residual`` its basis adds the static force residuals (no mistuning-load
        residuals or blade-local correction there); ``band`` and ``**kwargs`` are refused.

        Parameters
        ----------
        model : CyclicModel or LumpedDisc
        families : sequence of int, optional
            Families kept (0 = lowest); or give ``band``.
        band : (float, float), optional
            Keep (and target) every family with a tuned frequency in this band.
        residual : bool
            Static residual correction for the modes left out (default True).
        **kwargs
            ``target``, ``accurate_range``.
        """
        cyc = getattr(model, "cyclic", model)
        if getattr(cyc, "rotating", False):
            if band is not None or kwargs:
                given = ", ".join((["band"] if band is not None else []) + sorted(kwargs))
                raise ValueError(
                    f"{given}: not with a rotating model (from_cyclic returns a "
                    "RotatingReducedModel: give families, residual)"
                )
            if families is None:
                families = sorted({cyc.family, min(cyc.family + 1, cyc.n_sector_dofs - 1)})
            return RotatingReducedModel(source=model, families=families, residual=residual)
        return cls(source=model, families=families, band=band, residual=residual, **kwargs)

    # -- model hooks ----------------------------------------------------------------

    def symmetries(self) -> frozenset:
        """The source model's symmetries (a projection onto its tuned modes keeps them)."""
        own = getattr(self.source, "symmetries", None)
        return own() if own is not None else frozenset({"rotation", "reflection"})
