r"""Rotating reduced models: a cyclic model projected on tuned mode families, Coriolis kept.

The basis ``Phi`` is the non-rotating tuned disc's real, mass-normalised modes (the
stiffness at the model's speed, no Coriolis term) of the chosen families at every nodal
diameter (``N`` per family: the cosine and sine of each wave). The projected system
keeps the gyroscopic coupling that the non-rotating reduced models drop::

    K_r = Phi^T K(Omega) Phi,   M_r = Phi^T M Phi = I + sum_j u_j Phi_j^T Mb Phi_j,
    G_r = Phi^T G Phi           (skew: the Coriolis coupling of the cos / sin pairs,
                                 which splits +n from -n, and between families)

with ``Phi_j`` the rows of blade j's mistuned DOFs (mass mistuning: ``u_j = (1 +
d_j)^-2 - 1`` on ``Mb`` and ``Gb``; stiffness mistuning: ``s_j = (1 + d_j)^2 - 1`` on
``Kb``), solved exactly as a small gyroscopic system in state space
(:func:`patopt.models.gyroscopic._state_space_eig`: ``2 F N`` poles instead of ``2 N n``).
One family (``families=[f]``) is the rotating counterpart of a fundamental mistuning
model; more families take the Coriolis coupling between them into account.

Speed sweeps (:class:`patopt.models.tracking.SpeedSweep`): with the speed terms
``K(Omega) = K_e + Omega^2 (K_g - K_s)`` the projection is linear, so ``K_e`` and
``K_g - K_s`` (and, for stiffness mistuning, the blade's share of each) are projected
once on the same basis; the order-tracking response is then the same exact pole sum in
``s = Omega^2`` as the exact model's (:func:`patopt.models.tracking.speed_pole_sum`),
of size ``F N`` instead of ``N n``. Only the basis is fixed (the modes at the model's
``omega_rotation``). Accuracy against the exact rotating model: ``tests/test_rotating.py``
and the rotating guide.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from patopt.engine.checks import as_deviations, as_engine_orders, check_int, check_magnitude
from patopt.engine.modal import ModalSystem
from patopt.models.base import BladedDiscModel, freeze
from patopt.models.cyclic import CyclicModel, _assembled, _nd_modes
from patopt.models.gyroscopic import (
    EIG_CHUNK,
    _state_space_eig,
    assembled_gyroscopic,
    sector_frequencies,
)
from patopt.models.registry import register_model
from patopt.models.speed import at_speed
from patopt.models.tracking import speed_pole_sum

__all__ = ["RotatingReducedModel"]


def _family_basis(cyc, families):
    """Real mass-normalised assembled modes of ``families`` at every ND, family by family."""
    cols = []
    for f in families:
        for nd in range(cyc.n_blades // 2 + 1):
            _, v = _nd_modes(cyc, nd)
            cols += _assembled(v[:, f], nd, cyc.n_blades)
    return np.column_stack(cols)


def _force_residuals(cyc, families, phi):
    """Static force residuals for the modes left out, M-orthonormal to ``phi`` and each other.

    Per nodal diameter ``K^-1 f - sum_kept v v^H f / lambda`` (the sector force ``f`` at
    the force DOFs), assembled as real travelling-wave pairs; dependent ones dropped.
    """
    nb = cyc.n_blades
    load = np.zeros(cyc.n_sector_dofs)
    load[cyc.force_dofs] = 1.0
    cols = []
    for nd in range(nb // 2 + 1):
        lam, v = _nd_modes(cyc, nd)
        k = cyc.sector_stiffness_at(nd)
        k = k.real if nd == 0 or 2 * nd == nb else k
        full = np.linalg.solve(k, load)
        kept = v[:, list(families)]
        r = full - kept @ ((kept.conj().T @ load) / lam[list(families)])
        if np.linalg.norm(r) > 1e-8 * np.linalg.norm(full):
            cols += _assembled(r, nd, nb)
    if not cols:
        return np.zeros((phi.shape[0], 0))
    m = cyc._tuned_mass()
    res = np.column_stack(cols)
    res = res - phi @ (phi.T @ (m @ res))
    sv, u = np.linalg.eigh(res.T @ m @ res)
    keep = sv > 1e-12 * sv.max()
    return res @ (u[:, keep] / np.sqrt(sv[keep]))


def _sym(a):
    return freeze(0.5 * (a + np.swapaxes(a, -1, -2)))


def _source_cyclic(source, omega_rotation):
    """The source's CyclicModel, at ``omega_rotation`` when given (rad/s)."""
    cyc = getattr(source, "cyclic", source)
    if not isinstance(cyc, CyclicModel):
        raise ValueError(
            f"source must be a rotating CyclicModel or CoriolisDisc, got {type(source).__name__}"
        )
    if getattr(cyc, "sector_gyroscopic", None) is None:
        raise ValueError(
            "source must be a rotating model with sector_gyroscopic (the sector's Coriolis "
            f"matrix), got a {type(source).__name__} without it"
        )
    if omega_rotation is None:
        return cyc
    omega = check_magnitude("omega_rotation", omega_rotation, allow_zero=True)
    return cyc if omega == cyc.omega_rotation else at_speed(cyc, omega)


def _check_families(cyc, families):
    if families is None:
        return (cyc.family,)
    fams = np.atleast_1d(np.asarray(families))
    if fams.size == 0 or fams.ndim != 1 or not np.issubdtype(fams.dtype, np.integer):
        raise ValueError(f"families must be a list of family indices, got {families!r}")
    fams = tuple(int(check_int("families", f, minimum=0)) for f in fams)
    n = cyc.n_sector_dofs
    if max(fams) >= n:
        raise ValueError(f"families must be in 0..{n - 1}, got {list(fams)}")
    if cyc.family not in fams or len(set(fams)) != len(fams):
        raise ValueError(
            f"families must be distinct and hold family {cyc.family} (the source's targeted "
            f"family), got {list(fams)}"
        )
    return tuple(sorted(fams))


@register_model("rotating_reduced", kinds={"source": "model", "families": "ints"})
@dataclass(frozen=True, kw_only=True, eq=False)
class RotatingReducedModel(BladedDiscModel):
    """A rotating :class:`~patopt.models.CyclicModel` reduced on tuned mode families.

    Parameters
    ----------
    source : CyclicModel or CoriolisDisc
        The exact rotating model (with ``sector_gyroscopic``); in a config a
        ``[model.source]`` table or a TOML file name.
    families : sequence of int, optional
        Mode families kept (0 = lowest); must hold the source's targeted ``family``.
        Default: that family only.
    omega_rotation : float, optional
        Rotation speed, rad/s (default the source's). ``0`` is the same reduction at rest
        (no Coriolis term, ``K_e``): what ``dataclasses.replace(model, omega_rotation=0)``
        gives for the with/without-Coriolis comparisons.
    residual : bool
        Add the static force residuals of the modes left out (``N`` more coordinates at
        most, one per travelling-wave harmonic; default False).

    Attributes: ``n_blades``, ``loss_factor``, ``mistuning``, ``family`` (the targeted
    one), ``omega_rotation`` (rad/s) and ``n_modes`` (``N * len(families)``, plus the
    residuals); the
    mistuned projected matrices come from :meth:`reduced_matrices`.
    """

    source: object
    families: tuple | None = None
    omega_rotation: float | None = None
    residual: bool = False
    n_blades: int = field(init=False)
    loss_factor: float = field(init=False)
    mistuning: str = field(init=False)
    family: int = field(init=False)
    _ops: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        cyc = _source_cyclic(self.source, self.omega_rotation)
        fams = _check_families(cyc, self.families)
        s(self, "families", fams)
        s(self, "omega_rotation", float(cyc.omega_rotation))
        s(self, "n_blades", cyc.n_blades)
        s(self, "loss_factor", cyc.loss_factor)
        s(self, "mistuning", cyc.mistuning)
        s(self, "family", cyc.family)
        if not isinstance(self.residual, (bool, np.bool_)):
            raise ValueError(f"residual must be true or false, got {self.residual!r}")
        phi = _family_basis(cyc, fams)
        if self.residual:
            phi = np.column_stack([phi, _force_residuals(cyc, fams, phi)])
        self._project(cyc, phi)

    def _project(self, cyc, phi) -> None:
        """The projected tuned matrices, blade blocks and speed terms on basis ``phi``."""
        nb, n = cyc.n_blades, cyc.n_sector_dofs
        blade = cyc.blade_dofs
        pj = phi.reshape(nb, n, -1)[:, blade, :]  # (N, n_b, r)

        def blocks(b):
            return np.einsum("jar,ab,jbs->jrs", pj, b[np.ix_(blade, blade)], pj)

        stiff = cyc.mistuning == "stiffness"
        mistuned_block = cyc.blade_stiffness_matrix if stiff else cyc.blade_mass_matrix
        k_r = phi.T @ cyc._tuned_stiffness() @ phi
        g_r = phi.T @ assembled_gyroscopic(cyc, np.zeros((1, nb)))[0] @ phi
        ops = dict(
            exact=cyc,
            stiffness=_sym(k_r),
            gyroscopic=freeze(0.5 * (g_r - g_r.T)),
            blade_blocks=_sym(blocks(mistuned_block)),
            blade_gyroscopic=freeze(blocks(cyc.blade_gyroscopic_matrix)),
            force_rows=freeze(phi[cyc._dof_rows(cyc.force_dofs)]),
            response_rows=freeze(phi[cyc._dof_rows(cyc.response_dofs)]),
            n_force_dofs=len(cyc.force_dofs),
            n_response=cyc.n_response,
            tuned=freeze([sector_frequencies(cyc, nd)[cyc.family] for nd in range(nb // 2 + 1)]),
        )
        if cyc._speed_terms is None:  # the stiffness does not depend on speed
            ops.update(elastic=ops["stiffness"], per_speed2=np.zeros_like(k_r))
            ops.update(blade_elastic=ops["blade_blocks"] if stiff else None, blade_per_speed2=None)
        else:  # K(Omega) = K_e + Omega^2 (K_g - K_s): both parts on the same basis
            rest, unit = at_speed(cyc, 0.0), at_speed(cyc, 1.0)
            k_e = rest._tuned_stiffness()
            ops.update(
                elastic=_sym(phi.T @ k_e @ phi),
                per_speed2=_sym(phi.T @ (unit._tuned_stiffness() - k_e) @ phi),
            )
            if stiff:
                kb_e = blocks(rest.blade_stiffness_matrix)
                kb_d = blocks(unit.blade_stiffness_matrix - rest.blade_stiffness_matrix)
                ops.update(blade_elastic=_sym(kb_e), blade_per_speed2=_sym(kb_d))
            else:
                ops.update(blade_elastic=None, blade_per_speed2=None)
        self._ops.update(ops)

    @classmethod
    def from_cyclic(cls, model, families=None) -> RotatingReducedModel:
        """Project a rotating cyclic model on the tuned modes of ``families``.

        Parameters
        ----------
        model : CyclicModel
            With ``sector_gyroscopic`` (a ``CoriolisDisc`` too).
        families : sequence of int, optional
            Mode families kept (default: the model's targeted family only).
        """
        return cls(source=model, families=families)

    # -- the projected matrices -----------------------------------------------------
    @property
    def exact(self):
        """The exact rotating :class:`~patopt.models.CyclicModel` reduced (at this speed)."""
        return self._ops["exact"]

    @property
    def n_response(self) -> int:
        return self._ops["n_response"]

    @property
    def n_modes(self) -> int:
        """Reduced coordinates r = N * len(families)."""
        return self._ops["stiffness"].shape[0]

    @property
    def rotating(self) -> bool:
        """True when the Coriolis term acts (``omega_rotation != 0``)."""
        return self.omega_rotation != 0

    def _mistuned(self, d, k, blade_k):
        """``k + sum_j s_j blade_k_j`` (stiffness mistuning) for a batch, (B, r, r)."""
        out = np.broadcast_to(k, (len(d),) + k.shape).copy()
        if self.mistuning == "stiffness" and blade_k is not None:
            out += np.einsum("bj,jrs->brs", (1.0 + d) ** 2 - 1.0, blade_k)
        return out

    def _mass_gyro(self, d):
        r, b = self.n_modes, len(d)
        m = np.broadcast_to(np.eye(r), (b, r, r)).copy()
        g = np.broadcast_to(self._ops["gyroscopic"], (b, r, r)).copy()
        if self.mistuning == "mass":
            u = (1.0 + d) ** -2 - 1.0
            m += np.einsum("bj,jrs->brs", u, self._ops["blade_blocks"])
            g += np.einsum("bj,jrs->brs", u, self._ops["blade_gyroscopic"])
        return m, g

    def reduced_matrices(self, deviations):
        """Mistuned reduced ``K_r``, ``M_r``, ``G_r`` (per unit speed), each (B, r, r)."""
        d, _ = as_deviations(deviations, self.n_blades)
        k = self._mistuned(d, self._ops["stiffness"], self._ops["blade_blocks"])
        return (k, *self._mass_gyro(d))

    def _reduced_force(self, eos):
        nb, r = self.n_blades, self.n_modes
        j = np.arange(nb)
        phase = np.exp(2j * np.pi * (np.outer(j, eos) % nb) / nb)  # (N, E)
        rows = self._ops["force_rows"].reshape(nb, self._ops["n_force_dofs"], r)
        return rows.sum(axis=1).T @ phase  # (r, E)

    def modal_system(self, deviations, engine_orders, blade_vectors=False) -> ModalSystem:
        """The reduced gyroscopic system's ``2 r`` poles in ``z = w`` (rad/s)."""
        if blade_vectors:
            raise ValueError("RotatingReducedModel: sensitivities need the exact model")
        d, _ = as_deviations(deviations, self.n_blades)
        eos, _ = as_engine_orders(engine_orders)
        nb, r = self.n_blades, self.n_modes
        force = self._reduced_force(eos)
        i = self.families.index(self.family)
        parts = []
        for c in range(0, len(d), EIG_CHUNK):  # bounds the (B, 2r, 2r) complex arrays
            k, m, g = self.reduced_matrices(d[c : c + EIG_CHUNK])
            poles, x_right, x_left = _state_space_eig(
                k, m, g, self.omega_rotation, self.loss_factor
            )
            parts.append(
                ModalSystem(
                    poles=poles,
                    response=self._ops["response_rows"][None] @ x_right,
                    modal_force=x_left @ force,
                    variable="w",
                    band_modes=slice(r + i * nb, r + (i + 1) * nb),
                    loss_factor=self.loss_factor,
                    n_response=self.n_response,
                )
            )
        return ModalSystem.concatenate(parts)

    def direct_response(self, deviations, engine_order: int, frequencies) -> np.ndarray:
        """Blade responses by a dense solve of the reduced system (for checks).

        ``(K_r (1 + i eta) - w^2 M_r + i w Omega G_r) q = f_r``, ``x = Phi_response q``.

        Returns
        -------
        ndarray, shape (F, N * n_response), complex
        """
        d = np.atleast_2d(np.asarray(deviations, dtype=float))[:1]
        k, m, g = (a[0] for a in self.reduced_matrices(d))
        f = self._reduced_force(np.array([int(engine_order)]))[:, 0]
        w = np.asarray(frequencies, dtype=float)[:, None, None]
        a = k * (1 + 1j * self.loss_factor) - w**2 * m + 1j * self.omega_rotation * w * g
        q = np.linalg.solve(a, np.broadcast_to(f, (len(w), len(f)))[..., None])[..., 0]
        return q @ self._ops["response_rows"].T

    def _bytes_per_pattern(self) -> int:
        """Engine memory per pattern: the complex 2r x 2r state matrix, its vectors and
        inverse and the LAPACK workspace (about six copies), bytes."""
        return 6 * 16 * (2 * self.n_modes) ** 2

    def tracking_modal_system(self, deviations, engine_order: int, coriolis=True) -> ModalSystem:
        """The order-tracking pole sum in ``s = Omega^2`` of the reduced model.

        Parameters
        ----------
        deviations : ndarray, shape (B, N)
        engine_order : int
            Non-zero (``w = |e| Omega``).
        coriolis : bool
            False drops the Coriolis term, keeping ``K(Omega)``.

        Returns
        -------
        ModalSystem
            ``variable = "w2"`` (z = Omega^2), ``r`` poles: what
            :class:`~patopt.models.tracking.SpeedSweep` sums over its speed range.
        """
        e = int(engine_order)
        if e == 0:
            raise ValueError("engine_orders: a speed sweep needs non-zero engine orders")
        d, _ = as_deviations(deviations, self.n_blades)
        ops = self._ops
        k_e = self._mistuned(d, ops["elastic"], ops["blade_elastic"])
        dk = self._mistuned(d, ops["per_speed2"], ops["blade_per_speed2"])
        m, g = self._mass_gyro(d)
        force = self._reduced_force(np.array([e]))[:, 0]
        return speed_pole_sum(
            k_e, dk, m, g if coriolis else None, force, e, self.loss_factor,
            ops["response_rows"], self.n_response,
        )  # fmt: skip

    def _check_band_overlap(self) -> None:
        return None

    def tuned_family_frequencies(self) -> np.ndarray:
        """The targeted family's backward-wave frequencies per nodal diameter (rad/s)."""
        return np.array(self._ops["tuned"])

    def symmetries(self) -> frozenset:
        return frozenset({"rotation"})
