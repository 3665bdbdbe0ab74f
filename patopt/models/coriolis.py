"""The thesis' rotating 24-sector lumped disc with Coriolis forces (Fig. 5-1, Table 5-1)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from patopt.engine.checks import MAX_MAGNITUDE, check_magnitude
from patopt.models.cyclic import CyclicModel
from patopt.models.registry import register_model

#: Rotation speed (rad/s) calibrated by least squares on thesis Table 5-2 (the thesis
#: does not give it); see ``tests/test_coriolis.py`` and the README.
CALIBRATED_OMEGA = 250.0

#: Sector DOF names, in order.
SECTOR_DOFS = ("disc_x", "disc_y", "blade_x", "blade_y")


def link_rotation(gamma: float) -> np.ndarray:
    """``R = -[[cos g, -sin g], [sin g, cos g]]`` (thesis eqs. 5-3, A5-8)."""
    c, s = math.cos(gamma), math.sin(gamma)
    return -np.array([[c, -s], [s, c]])


def link_block(k11: np.ndarray, gamma: float) -> np.ndarray:
    """The 4x4 link stiffness ``[[k11, k11 R^T], [R k11, R k11 R^T]]`` (eqs. 5-1, A5-4)."""
    r = link_rotation(gamma)
    return np.block([[k11, k11 @ r.T], [r @ k11, r @ k11 @ r.T]])


@register_model("coriolis", kinds={"force_dofs": "ints", "response_dofs": "ints"})
@dataclass(frozen=True, kw_only=True, eq=False)
class CoriolisDisc(CyclicModel):
    r"""The thesis' rotating lumped bladed disc with radial-tangential coupling.

    N sectors (24 in the thesis), four DOFs each, in the order ``(disc x, disc y,
    blade x, blade y)``: x is the tangential, y the radial (stiff) direction of each
    mass. Every stiffness in y is ``stiffness_ratio`` (100) times the one in x. Links
    (disc j to disc j+1, and disc j to its blade j) have the stiffness

    ::

        [[k11, k11 R^T], [R k11, R k11 R^T]],   R = -[[cos g, -sin g], [sin g, cos g]]

    with ``k11 = [[k_x, k_xy], [k_xy, k_y]]`` (thesis eqs. 5-1 to 5-3, A5-4); each disc
    mass also has ground springs ``diag(kd_x, kd_y)``. The coupling parameter
    ``g = gamma`` mixes the stiff radial direction into the tangential one: at
    ``gamma = 0`` the tuned pairs do not split under rotation. Coriolis forces:
    ``2 m [[0, -1], [1, 0]]`` per unit rotation speed on every mass (``sector_gyroscopic``).

    So the sector matrices are (blocks of 2)::

        K0 = [[k11_dd + R k11_dd R^T + k11_bd + diag(kd_x, kd_y), k11_bd R^T],
              [R k11_bd,                                           R k11_bd R^T]]
        K1 = [[k11_dd R^T, 0], [0, 0]]          (disc j to disc j+1)
        M0 = diag(m_d, m_d, m_b, m_b),   G0 = 2 diag(m_d J, m_b J),   J = [[0, -1], [1, 0]]

    Sign convention: ``omega_rotation > 0`` turns the disc towards increasing slot
    index j (x points against the rotation, so that x, y and the rotation vector are
    right-handed); engine order ``e > 0`` (blade j forced by ``exp(i 2 pi e j / N)``
    in ``exp(i w t)``) is then the wave travelling against the rotation: *backward* in
    the rotating frame, the physical engine-order excitation, as the thesis' ``EO = +2``
    (Fig. 5-5); ``e < 0`` is the forward wave.

    Parameters
    ----------
    n_blades : int
        Sectors N (24).
    disc_mass, blade_mass : float
        ``m_d`` (8) and ``m_b`` (3).
    disc_disc_stiffness, blade_disc_stiffness, ground_stiffness : float
        Tangential stiffnesses ``kdd_x`` (5.8e6), ``kbd_x`` (1.54e6), ``kd_x`` (0.9e6).
    stiffness_ratio : float
        Radial over tangential stiffness (100).
    disc_disc_cross, blade_disc_cross : float
        Cross terms ``kdd_xy`` (5.0e3) and ``kbd_xy`` (5.0e4) of ``k11``.
    gamma : float
        Radial-tangential coupling parameter, rad (thesis: 0 to 0.062; default 0.005).
    omega_rotation : float
        Rotation speed, rad/s (>= 0). Not given by the thesis: the default 250 is the
        least-squares fit to its Table 5-2 splits; 0 switches Coriolis forces off.
    force_dofs, response_dofs : sequence of int
        Sector DOFs (indices into ``SECTOR_DOFS``) of the force and the blade response;
        default the blade tangential DOF, 2.
    loss_factor : float
        Structural loss factor (0.003).
    mistuning : {"mass", "stiffness"}
        ``"mass"`` (the thesis): blade mass ``m_b / (1 + d)^2``, its Coriolis block too.
    family : int
        Targeted mode family (0: the first, tangential one).
    blade_geometric_stiffness : float
        Centrifugal (geometric) stiffening of each blade per unit rotation speed
        squared, ``k_g`` (default 0): a tangential spring ``k_g Omega^2`` between the
        blade and its disc mass (for a pendulum blade of length L hinged at radius R,
        ``k_g = m_b (R + L) / L``). It enters ``sector_geometric_stiffness``.
    spin_softening : bool
        Centrifugal softening ``-m Omega^2`` of every mass in both in-plane directions
        (``sector_spin_softening = M0``; default False, as the thesis). The stiffness
        at speed is ``K(Omega) = K_e + Omega^2 (K_g - K_s)`` (:mod:`patopt.models.speed`).

    Notes
    -----
    The values are the thesis' (Table 5-1): no units, consistent.
    """

    n_blades: int = 24
    disc_mass: float = 8.0
    blade_mass: float = 3.0
    disc_disc_stiffness: float = 5.8e6
    blade_disc_stiffness: float = 1.54e6
    ground_stiffness: float = 0.9e6
    stiffness_ratio: float = 100.0
    disc_disc_cross: float = 5.0e3
    blade_disc_cross: float = 5.0e4
    gamma: float = 0.005
    omega_rotation: float = CALIBRATED_OMEGA
    force_dofs: np.ndarray = (2,)
    response_dofs: np.ndarray = (2,)
    loss_factor: float = 0.003
    mistuning: str = "mass"
    family: int = 0
    blade_geometric_stiffness: float = 0.0
    spin_softening: bool = False
    sector_geometric_stiffness: np.ndarray = field(init=False, repr=False)
    sector_spin_softening: np.ndarray = field(init=False, repr=False)
    _speed_terms: dict | None = field(init=False, default=None, repr=False)
    sector_mass: np.ndarray = field(init=False, repr=False)
    sector_stiffness: np.ndarray = field(init=False, repr=False)
    sector_coupling: np.ndarray = field(init=False, repr=False)
    sector_gyroscopic: np.ndarray = field(init=False, repr=False)
    blade_dofs: np.ndarray = field(init=False, repr=False)
    blade_mass_matrix: np.ndarray = field(init=False, repr=False)
    blade_stiffness_matrix: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in (
            "disc_mass",
            "blade_mass",
            "disc_disc_stiffness",
            "blade_disc_stiffness",
            "ground_stiffness",
            "stiffness_ratio",
        ):
            s(self, name, check_magnitude(name, getattr(self, name)))
        kg = check_magnitude(
            "blade_geometric_stiffness", self.blade_geometric_stiffness, allow_zero=True
        )
        s(self, "blade_geometric_stiffness", kg)
        if not isinstance(self.spin_softening, (bool, np.bool_)):
            raise ValueError(f"spin_softening must be true or false, got {self.spin_softening!r}")
        for name in ("disc_disc_cross", "blade_disc_cross", "gamma"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            if abs(value) > MAX_MAGNITUDE:
                raise ValueError(f"{name} must have magnitude <= {MAX_MAGNITUDE:g}, got {value!r}")
            s(self, name, float(value))
        q = self.stiffness_ratio
        kdd = np.array(
            [[self.disc_disc_stiffness, self.disc_disc_cross],
             [self.disc_disc_cross, q * self.disc_disc_stiffness]]
        )  # fmt: skip
        kbd = np.array(
            [[self.blade_disc_stiffness, self.blade_disc_cross],
             [self.blade_disc_cross, q * self.blade_disc_stiffness]]
        )  # fmt: skip
        for name, k11 in (("disc_disc_cross", kdd), ("blade_disc_cross", kbd)):
            if np.linalg.det(k11) <= 0:
                raise ValueError(
                    f"{name} = {k11[0, 1]:g} makes the link matrix k11 indefinite: need "
                    f"|{name}| < sqrt(k_x k_y) = {math.sqrt(k11[0, 0] * k11[1, 1]):g}"
                )
        dd = link_block(kdd, self.gamma)
        bd = link_block(kbd, self.gamma)
        k0 = np.zeros((4, 4))
        k0[:2, :2] = dd[:2, :2] + dd[2:, 2:] + np.diag([1.0, q]) * self.ground_stiffness
        k0 += bd
        k1 = np.zeros((4, 4))
        k1[:2, :2] = dd[:2, 2:]
        md, mb = self.disc_mass, self.blade_mass
        j2 = np.array([[0.0, -1.0], [1.0, 0.0]])
        g0 = np.zeros((4, 4))
        g0[:2, :2] = 2.0 * md * j2
        g0[2:, 2:] = 2.0 * mb * j2
        s(self, "sector_mass", np.diag([md, md, mb, mb]))
        s(self, "sector_stiffness", k0)
        s(self, "sector_coupling", k1)
        s(self, "sector_gyroscopic", g0)
        geo = np.zeros((4, 4))
        geo[np.ix_([0, 2], [0, 2])] = kg * np.array([[1.0, -1.0], [-1.0, 1.0]])
        s(self, "sector_geometric_stiffness", geo if kg > 0 else None)
        s(self, "sector_spin_softening", np.diag([md, md, mb, mb]) if self.spin_softening else None)
        s(self, "_speed_terms", None)
        s(self, "blade_dofs", (2, 3))
        s(self, "blade_mass_matrix", None)
        s(self, "blade_stiffness_matrix", None)
        super().__post_init__()
