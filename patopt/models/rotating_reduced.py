r"""Rotating reduced models: a cyclic model projected on tuned mode families, Coriolis kept.

The basis ``Phi`` is the resting tuned disc's real, mass-normalised modes of the chosen
families at every nodal diameter (``N`` per family: the cosine and sine of each wave).
The projected system keeps the gyroscopic coupling that the non-rotating reduced
models drop::

    K_r = Phi^T K(Omega) Phi,   M_r = Phi^T M Phi = I + sum_j u_j Phi_j^T Mb Phi_j,
    G_r = Phi^T G Phi           (skew: the Coriolis coupling of the cos / sin pairs,
                                 which splits +n from -n, and between families)

with ``Phi_j`` the rows of blade j's mistuned DOFs (mass mistuning: ``u_j = (1 +
d_j)^-2 - 1`` on ``Mb`` and ``Gb``; stiffness mistuning: ``s_j = (1 + d_j)^2 - 1`` on
``Kb``), solved exactly as a small gyroscopic system in state space
(:func:`patopt.models.gyroscopic._state_space_eig`: ``2 F N`` poles instead of ``2 N n``).
One family (``families=[f]``) is the rotating counterpart of a fundamental mistuning
model; more families take the Coriolis coupling between them into account. Accuracy
against the exact rotating model: ``tests/test_rotating.py`` and the guide.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from patopt.engine.checks import as_deviations, as_engine_orders, check_int
from patopt.engine.modal import ModalSystem
from patopt.models.base import BladedDiscModel
from patopt.models.cyclic import _assembled, _nd_modes
from patopt.models.gyroscopic import _state_space_eig, assembled_gyroscopic, sector_frequencies

__all__ = ["RotatingReducedModel"]


def _family_basis(cyc, families):
    """Real mass-normalised assembled modes of ``families`` at every ND, family by family."""
    cols = []
    for f in families:
        for nd in range(cyc.n_blades // 2 + 1):
            _, v = _nd_modes(cyc, nd)
            cols += _assembled(v[:, f], nd, cyc.n_blades)
    return np.column_stack(cols)


@dataclass(frozen=True, kw_only=True, eq=False)
class RotatingReducedModel(BladedDiscModel):
    """A rotating :class:`~patopt.models.CyclicModel` reduced on tuned mode families.

    Build it with :meth:`from_cyclic`. Attributes: ``n_blades``, ``loss_factor``,
    ``mistuning``, ``families``, ``family`` (the targeted one), ``omega_rotation``
    (rad/s) and the projected matrices.
    """

    n_blades: int
    loss_factor: float
    mistuning: str
    families: tuple
    family: int
    omega_rotation: float
    stiffness: np.ndarray  # (r, r) K_r at the model's speed
    gyroscopic: np.ndarray  # (r, r) G_r of the tuned disc, per unit speed
    blade_blocks: np.ndarray  # (N, r, r): Phi_j^T (Mb or Kb) Phi_j
    blade_gyroscopic: np.ndarray  # (N, r, r): Phi_j^T Gb Phi_j (mass mistuning)
    force_rows: np.ndarray  # (N n_f, r): Phi at the force DOFs
    response_rows: np.ndarray  # (R, r): Phi at the response DOFs
    n_force_dofs: int
    response_dofs_per_blade: int
    tuned: np.ndarray = field(repr=False)  # (N//2 + 1,) targeted family, rad/s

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
        cyc = getattr(model, "cyclic", model)
        if getattr(cyc, "sector_gyroscopic", None) is None:
            raise ValueError("from_cyclic: a rotating reduced model needs sector_gyroscopic")
        fams = (cyc.family,) if families is None else tuple(int(f) for f in families)
        for f in fams:
            check_int("families", f, minimum=0)
            if f >= cyc.n_sector_dofs:
                raise ValueError(f"families must be < {cyc.n_sector_dofs}, got {f}")
        if cyc.family not in fams or len(set(fams)) != len(fams):
            raise ValueError(f"families must be distinct and hold family {cyc.family}, got {fams}")
        fams = tuple(sorted(fams))
        phi = _family_basis(cyc, fams)
        nb, n = cyc.n_blades, cyc.n_sector_dofs
        k_r = phi.T @ cyc._tuned_stiffness() @ phi
        g_r = phi.T @ assembled_gyroscopic(cyc, np.zeros((1, nb)))[0] @ phi
        blade = cyc.blade_dofs
        block = cyc.blade_mass_matrix if cyc.mistuning == "mass" else cyc.blade_stiffness_matrix
        gb = cyc.blade_gyroscopic_matrix[np.ix_(blade, blade)]
        pj = phi.reshape(nb, n, -1)[:, blade, :]  # (N, n_b, r)
        bb = block[np.ix_(blade, blade)]
        tuned = np.array(
            [sector_frequencies(cyc, nd)[cyc.family] for nd in range(nb // 2 + 1)]
        )  # backward waves at the model's speed
        return cls(
            n_blades=nb,
            loss_factor=cyc.loss_factor,
            mistuning=cyc.mistuning,
            families=fams,
            family=cyc.family,
            omega_rotation=cyc.omega_rotation,
            stiffness=0.5 * (k_r + k_r.T),
            gyroscopic=0.5 * (g_r - g_r.T),
            blade_blocks=np.einsum("jar,ab,jbs->jrs", pj, bb, pj),
            blade_gyroscopic=np.einsum("jar,ab,jbs->jrs", pj, gb, pj),
            force_rows=phi[cyc._dof_rows(cyc.force_dofs)],
            response_rows=phi[cyc._dof_rows(cyc.response_dofs)],
            n_force_dofs=len(cyc.force_dofs),
            response_dofs_per_blade=cyc.n_response,
            tuned=tuned,
        )

    @property
    def n_response(self) -> int:
        return self.response_dofs_per_blade

    @property
    def n_modes(self) -> int:
        """Reduced coordinates r = N * len(families)."""
        return self.stiffness.shape[0]

    def _reduced(self, d):
        r = self.n_modes
        b = len(d)
        k = np.broadcast_to(self.stiffness, (b, r, r)).copy()
        m = np.broadcast_to(np.eye(r), (b, r, r)).copy()
        g = np.broadcast_to(self.gyroscopic, (b, r, r)).copy()
        if self.mistuning == "mass":
            u = (1.0 + d) ** -2 - 1.0
            m += np.einsum("bj,jrs->brs", u, self.blade_blocks)
            g += np.einsum("bj,jrs->brs", u, self.blade_gyroscopic)
        else:
            k += np.einsum("bj,jrs->brs", (1.0 + d) ** 2 - 1.0, self.blade_blocks)
        return k, m, g

    def modal_system(self, deviations, engine_orders, blade_vectors=False) -> ModalSystem:
        """The reduced gyroscopic system's ``2 r`` poles in ``z = w`` (rad/s)."""
        if blade_vectors:
            raise ValueError("RotatingReducedModel: sensitivities need the exact model")
        d, _ = as_deviations(deviations, self.n_blades)
        eos, _ = as_engine_orders(engine_orders)
        nb, r = self.n_blades, self.n_modes
        j = np.arange(nb)
        phase = np.exp(2j * np.pi * (np.outer(j, eos) % nb) / nb)  # (N, E)
        f_r = self.force_rows.reshape(nb, self.n_force_dofs, r).sum(axis=1).T @ phase  # (r, E)
        k, m, g = self._reduced(d)
        poles, x_right, x_left = _state_space_eig(k, m, g, self.omega_rotation, self.loss_factor)
        i = self.families.index(self.family)
        return ModalSystem(
            poles=poles,
            response=self.response_rows[None] @ x_right,
            modal_force=x_left @ f_r,
            variable="w",
            band_modes=slice(r + i * nb, r + (i + 1) * nb),
            loss_factor=self.loss_factor,
            n_response=self.n_response,
        )

    def _check_band_overlap(self) -> None:
        return None

    def tuned_family_frequencies(self) -> np.ndarray:
        return np.array(self.tuned)

    def symmetries(self) -> frozenset:
        return frozenset({"rotation"})
