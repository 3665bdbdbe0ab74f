"""A fan-like lumped disc whose disc stiffness is given per nodal diameter.

A real fan's first flap family rises over the low nodal diameters (the disc is flexible
there) and is flat beyond (the disc is stiff, so the blades vibrate as if clamped). The
classic :class:`~patopt.models.lumped.LumpedDisc` cannot give that shape: its disc is a
ring of nearest-neighbour springs, whose stiffness ``k_d + 2 k_c (1 - cos theta)`` rises
gently over *all* nodal diameters, and its blades are coupled to their neighbours only.
:class:`FanDisc` keeps the two DOFs per sector (blade, disc) but takes the disc's modal
stiffness at each nodal diameter, as a cyclic-symmetry run of the disc alone gives it; in
slot space that is a symmetric circulant disc stiffness which couples every disc DOF to
every other one (long-range interblade coupling).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from patopt.engine.checks import check_choice, check_int, check_positive
from patopt.models.base import MISTUNING_KINDS, freeze
from patopt.models.cyclic import CyclicModel, CyclicWrapper
from patopt.models.lumped import blade_on_disc_sector
from patopt.models.registry import register_model

__all__ = ["FanDisc", "disc_stiffness_curve"]


def disc_stiffness_curve(n_blades, low, high, transition, exponent=4.0):
    r"""A disc stiffness per nodal diameter that is soft at low ND and stiff beyond.

    ``k(n) = low + (high - low) r / (1 + r)``, ``r = (n / transition)^exponent``: a
    plate-like rise (bending stiffness grows as ``n^4``) that saturates at ``high``.

    Parameters
    ----------
    n_blades : int
        N; nodal diameters 0..N//2.
    low, high : float
        Stiffness at nodal diameter 0 and the limit at high nodal diameters (> 0).
    transition : float
        Nodal diameter (> 0) where the stiffness is halfway from ``low`` to ``high``.
    exponent : float
        Steepness of the rise (> 0).

    Returns
    -------
    ndarray, shape (N//2 + 1,)
    """
    n = np.arange(check_int("n_blades", n_blades, minimum=3) // 2 + 1, dtype=float)
    low = check_positive("low", low)
    high = check_positive("high", high)
    r = (n / check_positive("transition", transition)) ** check_positive("exponent", exponent)
    return low + (high - low) * r / (1.0 + r)


def _circulant_row(nd_values: np.ndarray, n_blades: int) -> np.ndarray:
    """``c[s] = (1/N) sum_{n=0}^{N-1} k(min(n, N - n)) cos(2 pi n s / N)``, shape (N,)."""
    n = np.arange(n_blades)
    full = nd_values[np.minimum(n, n_blades - n)]
    return np.fft.ifft(full).real


@dataclass(frozen=True, kw_only=True, eq=False)
class _CirculantCyclic(CyclicModel):
    """A :class:`CyclicModel` with couplings to the sectors 1..S slots ahead.

    ``couplings[s - 1]``, shape (S, n, n), couples sector j to sector ``j + s`` and
    replaces ``sector_coupling`` (which must equal ``couplings[0]``). For even N the
    coupling N/2 slots ahead is added in both directions, so it holds half the stiffness.
    """

    couplings: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "couplings", freeze(self.couplings))
        super().__post_init__()

    def sector_stiffness_at(self, nodal_diameter: int) -> np.ndarray:
        theta = 2.0 * np.pi * nodal_diameter / self.n_blades
        out = self.sector_stiffness.astype(complex)
        for s, k in enumerate(self.couplings, start=1):
            out = out + k * np.exp(1j * s * theta) + k.T * np.exp(-1j * s * theta)
        return out

    def _tuned_stiffness(self) -> np.ndarray:
        if "K" not in self._cache:
            n, nb = self.n_sector_dofs, self.n_blades
            k = np.zeros((nb, n, nb, n))
            for j in range(nb):
                k[j, :, j, :] += self.sector_stiffness
                for s, ks in enumerate(self.couplings, start=1):
                    k[j, :, (j + s) % nb, :] += ks
                    k[(j + s) % nb, :, j, :] += ks.T
            self._cache["K"] = k.reshape(nb * n, nb * n)
        return self._cache["K"]


@register_model("fan", kinds={"disc_stiffness": "floats"})
@dataclass(frozen=True, kw_only=True, eq=False)
class FanDisc(CyclicWrapper):
    r"""Lumped fan: a blade on each disc DOF, the disc's stiffness given per nodal diameter.

    Sector j has a blade mass ``m_b`` on a spring ``k_b`` to a disc mass ``m_d``, force
    and response on the blade masses, like :class:`~patopt.models.lumped.LumpedDisc`.
    The disc is not a ring of springs but a symmetric circulant stiffness ``Kd`` with
    eigenvalue ``k_d(n)`` at nodal diameter n (the ``disc_stiffness`` list, ND 0..N/2)::

        Kd[j, j + s] = c_s = (1/N) sum_n k_d(n) cos(2 pi n s / N)

    so the sector stiffness at ND n is ``[[k_b, -k_b], [-k_b, k_b + k_d(n)]]`` and the
    blade-dominated family's frequency at ND n solves that 2x2 problem with ``diag(m_b,
    m_d)``. A ``k_d(n)`` that is small at low ND and large beyond (a stiff disc, flexible
    only at low ND, see :func:`disc_stiffness_curve`) gives the fan-like family curve and
    couples blades several slots apart, which a nearest-neighbour ring does not.

    Mistuning ``d_j`` scales blade mass j by ``(1 + d_j)^-2`` (``"mass"``) or blade spring
    j by ``(1 + d_j)^2`` (``"stiffness"``); either way the blade-alone frequency
    ``sqrt(k_b / m_b)`` moves by ``1 + d_j``.

    Parameters
    ----------
    n_blades : int
        Number of blades N >= 3.
    blade_mass, disc_mass : float
        ``m_b``, ``m_d`` > 0 (e.g. kg).
    blade_stiffness : float
        ``k_b`` > 0 (e.g. N/m).
    disc_stiffness : array_like, shape (N//2 + 1,)
        ``k_d(n)`` > 0 for nodal diameters 0..N//2 (e.g. N/m).
    loss_factor : float
        Structural damping loss factor ``eta`` > 0.
    mistuning : {"mass", "stiffness"}
    family : int
        Targeted mode family: 0 (blade-dominated, default) or 1.
    """

    n_blades: int
    blade_mass: float
    disc_mass: float
    blade_stiffness: float
    disc_stiffness: np.ndarray
    loss_factor: float
    mistuning: str = "mass"
    family: int = 0
    cyclic: CyclicModel = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        nb = check_int("n_blades", self.n_blades, minimum=3)
        s(self, "n_blades", nb)
        for name in ("blade_mass", "disc_mass", "blade_stiffness"):
            s(self, name, check_positive(name, getattr(self, name)))
        try:
            kd = np.array(self.disc_stiffness, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError("disc_stiffness must be a list of numbers") from exc
        if kd.shape != (nb // 2 + 1,):
            raise ValueError(
                f"disc_stiffness must hold {nb // 2 + 1} values (nodal diameters 0..{nb // 2}), "
                f"got shape {kd.shape}"
            )
        if not np.all(np.isfinite(kd)) or kd.min() <= 0:
            raise ValueError(f"disc_stiffness must be finite and > 0, got {kd.tolist()}")
        s(self, "disc_stiffness", freeze(kd))
        s(self, "loss_factor", check_positive("loss_factor", self.loss_factor))
        check_choice("mistuning", self.mistuning, MISTUNING_KINDS)
        family = check_int("family", self.family, minimum=0)
        if family > 1:
            raise ValueError(f"family must be 0 or 1 for a FanDisc, got {family}")
        mb, md, kb = self.blade_mass, self.disc_mass, self.blade_stiffness
        c = _circulant_row(kd, nb)
        couplings = []
        for shift in range(1, nb // 2 + 1):
            value = c[shift] / 2.0 if 2 * shift == nb else c[shift]
            couplings.append(np.array([[0.0, 0.0], [0.0, value]]))
        couplings = np.array(couplings)
        s(
            self,
            "cyclic",
            _CirculantCyclic(
                couplings=couplings,
                n_blades=nb,
                **blade_on_disc_sector(mb, md, kb, c[0]),
                sector_coupling=couplings[0],
                loss_factor=self.loss_factor,
                mistuning=self.mistuning,
                family=family,
            ),
        )

    def interblade_coupling(self) -> np.ndarray:
        """Disc stiffness between slots 0 and s, ``c_s`` for s = 0..N//2.

        Returns
        -------
        ndarray, shape (N//2 + 1,)
            ``c_0`` (the disc DOF's own stiffness) and the couplings to 1..N//2 slots
            away; ``|c_2 / c_1|`` measures the long-range coupling.
        """
        return _circulant_row(self.disc_stiffness, self.n_blades)[: self.n_blades // 2 + 1]
