"""The classic two-DOF-per-sector mass–spring bladed disc."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from patopt.engine.checks import check_choice, check_int, check_loss_factor, check_magnitude
from patopt.models.base import MISTUNING_KINDS
from patopt.models.cyclic import CyclicModel, CyclicWrapper
from patopt.models.registry import register_model


def blade_on_disc_sector(mb, md, kb, disc_diagonal) -> dict:
    """Sector matrices of a blade (mass ``mb``, spring ``kb``) on a disc DOF (mass ``md``).

    DOFs (blade, disc); ``disc_diagonal`` is the disc DOF's own stiffness (ground plus
    the diagonal of its couplings). The blade blocks carry the mistuning; the blade is
    forced and measured. Shared by :class:`LumpedDisc` and the default fan.
    """
    return dict(
        sector_mass=np.diag([mb, md]),
        sector_stiffness=np.array([[kb, -kb], [-kb, kb + disc_diagonal]]),
        blade_dofs=[0],
        force_dofs=[0],
        response_dofs=[0],
        blade_mass_matrix=np.diag([mb, 0.0]),
        blade_stiffness_matrix=np.array([[kb, -kb], [-kb, kb]]),
    )


@register_model("lumped")
@dataclass(frozen=True, kw_only=True, eq=False)
class LumpedDisc(CyclicWrapper):
    r"""Lumped mass–spring bladed disc, two DOFs per sector.

    Sector j has a disc mass ``m_d`` on a spring ``k_d`` to ground and a blade mass
    ``m_b`` on a spring ``k_b`` to its disc mass; a spring ``k_c`` joins neighbouring
    disc masses. The engine-order force acts on, and the response is read at, the
    blade masses. With sector DOFs ``(blade, disc)``::

        M0 = diag(m_b, m_d)
        K0 = [[ k_b,        -k_b          ],
              [-k_b,  k_b + k_d + 2 k_c   ]]
        K1 = [[0, 0], [0, -k_c]]          (disc j to disc j+1)

    Mistuning ``d_j`` scales blade mass j by ``(1 + d_j)^-2`` (``"mass"``) or blade
    spring j by ``(1 + d_j)^2`` (``"stiffness"``); either way the blade-alone frequency
    ``sqrt(k_b/m_b)`` moves by ``1 + d_j``. Built on :class:`CyclicModel`.

    Parameters
    ----------
    n_blades : int
        Number of blades N >= 3.
    blade_mass, disc_mass : float
        ``m_b``, ``m_d`` > 0 (e.g. kg).
    blade_stiffness, disc_stiffness, coupling_stiffness : float
        ``k_b``, ``k_d`` > 0 and ``k_c`` >= 0 (e.g. N/m). Weak coupling
        (``k_c << k_b``) gives closely spaced family frequencies, like a fan.
    loss_factor : float
        Structural damping loss factor ``eta`` > 0.
    mistuning : {"mass", "stiffness"}
        How a deviation is realised (default ``"mass"``, as in the thesis).
    family : int
        Targeted mode family: 0 (lower, default) or 1.
    """

    n_blades: int
    blade_mass: float
    disc_mass: float
    blade_stiffness: float
    disc_stiffness: float
    coupling_stiffness: float
    loss_factor: float
    mistuning: str = "mass"
    family: int = 0
    cyclic: CyclicModel = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "n_blades", check_int("n_blades", self.n_blades, minimum=3))
        for name in ("blade_mass", "disc_mass", "blade_stiffness", "disc_stiffness"):
            s(self, name, check_magnitude(name, getattr(self, name)))
        s(
            self,
            "coupling_stiffness",
            check_magnitude("coupling_stiffness", self.coupling_stiffness, allow_zero=True),
        )
        s(self, "loss_factor", check_loss_factor(self.loss_factor))
        check_choice("mistuning", self.mistuning, MISTUNING_KINDS)
        family = check_int("family", self.family, minimum=0)
        if family > 1:
            raise ValueError(f"family must be 0 or 1 for a LumpedDisc, got {family}")
        mb, md = self.blade_mass, self.disc_mass
        kb, kd, kc = self.blade_stiffness, self.disc_stiffness, self.coupling_stiffness
        s(
            self,
            "cyclic",
            CyclicModel(
                n_blades=self.n_blades,
                **blade_on_disc_sector(mb, md, kb, kd + 2.0 * kc),
                sector_coupling=np.array([[0.0, 0.0], [0.0, -kc]]),
                loss_factor=self.loss_factor,
                mistuning=self.mistuning,
                family=family,
            ),
        )
