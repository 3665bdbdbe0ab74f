"""A cyclic assembly of N identical sectors given by its sector matrices."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .._validation import (
    MAX_MAGNITUDE,
    check_choice,
    check_int,
    check_loss_factor,
    check_magnitude,
    check_memory,
    reduced_engine_orders,
)
from .base import MISTUNING_KINDS, BladedDiscModel, freeze
from .registry import register_model


def _as_square(name: str, value, n: int | None = None) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a square matrix of numbers") from exc
    if a.ndim == 0 and n is None:
        a = a.reshape(1, 1)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {a.shape}")
    if n is not None and a.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}) like sector_mass, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must hold finite numbers")
    if a.size and np.abs(a).max() > MAX_MAGNITUDE:
        raise ValueError(
            f"{name} must hold numbers of magnitude <= {MAX_MAGNITUDE:g} (rescale the units), "
            f"got {np.abs(a).max():g}"
        )
    return a


#: Dense (N n) x (N n) float64 matrices alive at once per pattern in the engine (the
#: tuned stiffness, the scaled system, its eigenvectors, LAPACK workspace, the modes).
DENSE_COPIES = 6


def dense_bytes(n_dofs: int) -> int:
    """Bytes of the dense matrices one pattern of an ``n_dofs``-DOF model needs (exact ints)."""
    return DENSE_COPIES * 8 * int(n_dofs) ** 2


def _check_symmetric(name: str, a: np.ndarray) -> None:
    scale = max(np.abs(a).max(), 1e-300)
    if np.abs(a - a.T).max() > 1e-10 * scale:
        raise ValueError(f"{name} must be symmetric")


def _check_blade_block(name: str, block: np.ndarray, whole: np.ndarray) -> None:
    """A given blade block is the blade's share: ``0 <= Mb <= M0`` (positive semi-definite
    ``Mb`` and ``M0 - Mb``, the disc's share), and likewise for the stiffness."""
    scale = max(np.abs(whole).max(), 1e-300)
    tol = -1e-10 * scale
    if np.linalg.eigvalsh(block).min() < tol:
        raise ValueError(f"{name} must be positive semi-definite (the blade's own block)")
    if np.linalg.eigvalsh(whole - block).min() < tol:
        sector = "sector_mass" if "mass" in name else "sector_stiffness"
        raise ValueError(
            f"{name} must not exceed {sector}: {sector} - {name} must be positive "
            "semi-definite (the disc's share of the sector)"
        )


def _as_dofs(name: str, value, n_dof: int) -> np.ndarray:
    dofs = np.atleast_1d(np.asarray(value))
    if dofs.size == 0:
        raise ValueError(f"{name} must name at least one sector DOF")
    if dofs.ndim != 1 or not np.issubdtype(dofs.dtype, np.integer):
        raise ValueError(f"{name} must be a list of integer sector DOF indices, got {value!r}")
    if dofs.min() < 0 or dofs.max() >= n_dof:
        raise ValueError(f"{name} must be sector DOF indices in 0..{n_dof - 1}, got {value!r}")
    if len(np.unique(dofs)) != len(dofs):
        raise ValueError(f"{name} must not repeat a DOF, got {value!r}")
    dofs = dofs.astype(int)
    dofs.setflags(write=False)
    return dofs


@register_model(
    "cyclic", kinds={"blade_dofs": "ints", "force_dofs": "ints", "response_dofs": "ints"}
)
@dataclass(frozen=True, kw_only=True, eq=False)
class CyclicModel(BladedDiscModel):
    r"""Cyclic assembly of N identical sectors from its sector matrices.

    This is how a Craig–Bampton (or any) reduced sector from an FE code enters patopt.
    The assembled tuned matrices are block-circulant::

        K[j, j] = K0,   K[j, j+1] = K1,   K[j+1, j] = K1^T   (indices mod N)
        M[j, j] = M0

    so the sector stiffness at nodal diameter n is ``K0 + K1 e^{i theta} + K1^T
    e^{-i theta}``, ``theta = 2 pi n / N``. ``K0`` must therefore already include the
    diagonal contributions of the inter-sector springs.

    Mistuning of blade j by its blade-alone frequency deviation ``d_j``:

    * ``mistuning="mass"`` (default, the thesis' condensed-mass choice):
      ``M_j = M0 + ((1 + d_j)^-2 - 1) Mb``,
    * ``mistuning="stiffness"``: ``K_j = K0 + ((1 + d_j)^2 - 1) Kb``,

    where ``Mb`` and ``Kb`` are the blade's mass and stiffness blocks (by default
    ``M0`` and ``K0`` restricted to ``blade_dofs``: rows and columns of the blade
    DOFs, zero elsewhere). Either way the frequency of the blade with its root clamped
    moves exactly by the factor ``1 + d_j``. Damping is structural: ``K (1 + i eta)``.

    Parameters
    ----------
    n_blades : int
        Number of sectors (blades) N, at least 3.
    sector_mass, sector_stiffness : array_like, shape (n, n)
        Sector mass ``M0`` (symmetric positive definite) and stiffness ``K0``
        (symmetric). Consistent units, e.g. kg and N/m.
    sector_coupling : array_like, shape (n, n)
        ``K1``: stiffness coupling from sector j to sector j+1.
    blade_dofs, force_dofs, response_dofs : sequence of int
        Sector DOF indices that carry the blade mistuning, the engine-order force and
        the blade response. A blade's peak is the largest over its response DOFs.
    loss_factor : float
        Structural damping loss factor ``eta`` > 0 (0.003 is typical).
    mistuning : {"mass", "stiffness"}
        How a frequency deviation is realised.
    family : int
        Which mode family (0 = lowest) the default excitation band targets.
    blade_mass_matrix, blade_stiffness_matrix : array_like, shape (n, n), optional
        ``Mb`` and ``Kb`` when the blade blocks are not the blade-DOF part of
        ``M0``/``K0`` (for example a blade spring to a disc DOF).
    sector_gyroscopic : array_like, shape (n, n), optional
        ``G0``: the sector's skew-symmetric gyroscopic (Coriolis) matrix per unit
        rotation speed (for a lumped mass ``m`` with in-plane DOFs ``(x, y)``:
        ``2 m [[0, -1], [1, 0]]``). Mass mistuning scales the blade's block ``Gb`` (the
        rows and columns of the blade DOFs) like the blade mass:
        ``G_j = G0 + ((1 + d_j)^-2 - 1) Gb``.
    omega_rotation : float
        Rotation speed ``Omega`` >= 0, rad/s (default 0: not rotating). When it is
        non-zero the forced response is ``(K (1 + i eta) - w^2 M + i w Omega G)^-1 f``
        (thesis eq. 5-6), solved exactly on the 2n complex poles of the state-space
        problem (:mod:`patopt.models.gyroscopic`). ``omega_rotation = 0`` is exactly the
        non-rotating model.

    Notes
    -----
    Frequencies are in rad/s (square roots of the eigenvalues of ``K`` and ``M``).
    """

    n_blades: int
    sector_mass: np.ndarray
    sector_stiffness: np.ndarray
    sector_coupling: np.ndarray
    blade_dofs: np.ndarray
    force_dofs: np.ndarray
    response_dofs: np.ndarray
    loss_factor: float
    mistuning: str = "mass"
    family: int = 0
    blade_mass_matrix: np.ndarray | None = None
    blade_stiffness_matrix: np.ndarray | None = None
    sector_gyroscopic: np.ndarray | None = None
    omega_rotation: float = 0.0
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        n_blades = check_int("n_blades", self.n_blades, minimum=3)
        s(self, "n_blades", n_blades)
        m0 = _as_square("sector_mass", self.sector_mass)
        n = m0.shape[0]
        k0 = _as_square("sector_stiffness", self.sector_stiffness, n)
        k1 = _as_square("sector_coupling", self.sector_coupling, n)
        _check_symmetric("sector_mass", m0)
        _check_symmetric("sector_stiffness", k0)
        if np.linalg.eigvalsh(m0).min() <= 0:
            raise ValueError("sector_mass must be positive definite (all masses > 0)")
        s(self, "loss_factor", check_loss_factor(self.loss_factor))
        check_choice("mistuning", self.mistuning, MISTUNING_KINDS)
        s(self, "family", check_int("family", self.family, minimum=0))
        if self.family >= n:
            raise ValueError(f"family must be < {n} (the sector has {n} DOFs), got {self.family}")
        blade = _as_dofs("blade_dofs", self.blade_dofs, n)
        s(self, "force_dofs", _as_dofs("force_dofs", self.force_dofs, n))
        s(self, "response_dofs", _as_dofs("response_dofs", self.response_dofs, n))
        s(self, "blade_dofs", blade)
        mask = np.zeros((n, n), dtype=bool)
        mask[np.ix_(blade, blade)] = True
        mb = (
            np.where(mask, m0, 0.0)
            if self.blade_mass_matrix is None
            else _as_square("blade_mass_matrix", self.blade_mass_matrix, n)
        )
        kb = (
            np.where(mask, k0, 0.0)
            if self.blade_stiffness_matrix is None
            else _as_square("blade_stiffness_matrix", self.blade_stiffness_matrix, n)
        )
        _check_symmetric("blade_mass_matrix", mb)
        _check_symmetric("blade_stiffness_matrix", kb)
        for name, given, block, whole in (
            ("blade_mass_matrix", self.blade_mass_matrix, mb, m0),
            ("blade_stiffness_matrix", self.blade_stiffness_matrix, kb, k0),
        ):
            if given is not None:
                _check_blade_block(name, block, whole)
        if self.mistuning == "mass" and not np.any(mb):
            raise ValueError(
                "blade_mass_matrix must not be all zero with mistuning = 'mass' (mass "
                "mistuning scales the blade mass; give the blade's mass block)"
            )
        if self.mistuning == "stiffness" and not np.any(kb):
            raise ValueError(
                "blade_stiffness_matrix must not be all zero with mistuning = 'stiffness' "
                "(stiffness mistuning scales the blade stiffness; give the blade's block)"
            )
        check_memory(
            "n_blades",
            dense_bytes(n_blades * n),
            f"one pattern of {n_blades} blades x {n} DOFs (dense {n_blades * n} x "
            f"{n_blades * n} matrices)",
        )
        for name, a in (("sector_mass", m0), ("sector_stiffness", k0), ("sector_coupling", k1)):
            s(self, name, freeze(a))
        s(self, "blade_mass_matrix", freeze(mb))
        s(self, "blade_stiffness_matrix", freeze(kb))
        s(
            self,
            "omega_rotation",
            check_magnitude("omega_rotation", self.omega_rotation, allow_zero=True),
        )
        if self.sector_gyroscopic is not None:
            g0 = _as_square("sector_gyroscopic", self.sector_gyroscopic, n)
            scale = max(np.abs(g0).max(), 1e-300)
            if np.abs(g0 + g0.T).max() > 1e-10 * scale:
                raise ValueError(
                    "sector_gyroscopic must be skew-symmetric (G0^T = -G0), got a matrix "
                    f"with max |G0 + G0^T| = {np.abs(g0 + g0.T).max():.3g}"
                )
            s(self, "sector_gyroscopic", freeze(g0))
        elif self.omega_rotation != 0:
            raise ValueError(
                f"omega_rotation = {self.omega_rotation:g} needs sector_gyroscopic (the "
                "sector's Coriolis matrix per unit rotation speed); give it, or omega_rotation = 0"
            )
        freqs = self._nodal_diameter_eigenvalues()
        if freqs.min() <= 0:
            raise ValueError(
                "the tuned assembly must be positive definite: sector_stiffness and "
                "sector_coupling give a zero or negative eigenvalue (a rigid-body mode "
                "or a non-positive stiffness)"
            )

    # -- rotation (Coriolis) ---------------------------------------------------------
    @property
    def rotating(self) -> bool:
        """True when Coriolis forces act: ``omega_rotation != 0`` and ``G0`` given."""
        return self.omega_rotation != 0 and self.sector_gyroscopic is not None

    @property
    def blade_gyroscopic_matrix(self) -> np.ndarray | None:
        """``Gb``: the blade DOFs' rows and columns of ``G0`` (scaled by mass mistuning)."""
        if self.sector_gyroscopic is None:
            return None
        blade = self.blade_dofs
        gb = np.zeros_like(self.sector_gyroscopic)
        gb[np.ix_(blade, blade)] = self.sector_gyroscopic[np.ix_(blade, blade)]
        return gb

    def modal_system(self, deviations, engine_orders, blade_vectors=False):
        """Pole-residue form of the forced response (:class:`patopt.modal.ModalSystem`).

        Rotating (``omega_rotation != 0`` with ``sector_gyroscopic``): the 2n complex
        poles in ``z = w`` of the gyroscopic system (:mod:`patopt.models.gyroscopic`);
        otherwise the base class's real modes in ``z = w^2``.
        """
        if self.rotating:
            from .gyroscopic import rotating_modal_system

            return rotating_modal_system(self, deviations, engine_orders, blade_vectors)
        return super().modal_system(deviations, engine_orders, blade_vectors=blade_vectors)

    # -- tuned cyclic analysis ------------------------------------------------------
    @property
    def n_sector_dofs(self) -> int:
        """DOFs per sector, n."""
        return self.sector_mass.shape[0]

    def sector_stiffness_at(self, nodal_diameter: int) -> np.ndarray:
        """Complex Hermitian sector stiffness ``K0 + K1 e^{i theta} + K1^T e^{-i theta}``."""
        theta = 2.0 * np.pi * nodal_diameter / self.n_blades
        k1 = self.sector_coupling
        return self.sector_stiffness + k1 * np.exp(1j * theta) + k1.T * np.exp(-1j * theta)

    def _nodal_diameter_eigenvalues(self) -> np.ndarray:
        """Squared tuned frequencies, shape (N//2 + 1, n): row = nodal diameter."""
        if "nd_eig" not in self._cache:
            rows = [
                scipy.linalg.eigh(self.sector_stiffness_at(nd), self.sector_mass, eigvals_only=True)
                for nd in range(self.n_blades // 2 + 1)
            ]
            self._cache["nd_eig"] = np.array(rows)
        return self._cache["nd_eig"]

    def tuned_mode(self, nodal_diameter: int, family: int | None = None):
        """Tuned sector mode of one family at one nodal diameter.

        Returns
        -------
        eigenvalue : float
            Squared natural frequency, (rad/s)^2.
        shape : ndarray, shape (n,), complex
            Sector mode shape, mass-normalised (``shape^H M0 shape = 1``).
        """
        family = self.family if family is None else family
        w, v = scipy.linalg.eigh(self.sector_stiffness_at(nodal_diameter), self.sector_mass)
        return float(w[family]), v[:, family]

    def tuned_family_frequencies(self) -> np.ndarray:
        return np.sqrt(self._nodal_diameter_eigenvalues()[:, self.family])

    def _check_band_overlap(self) -> None:
        ev = self._nodal_diameter_eigenvalues()
        f = self.family
        if f > 0 and ev[:, f - 1].max() >= ev[:, f].min():
            raise ValueError(
                f"mode family {f} overlaps family {f - 1} in frequency; give an explicit "
                "band = [low, high]"
            )
        if f + 1 < ev.shape[1] and ev[:, f].max() >= ev[:, f + 1].min():
            raise ValueError(
                f"mode family {f} overlaps family {f + 1} in frequency; give an explicit "
                "band = [low, high]"
            )

    # -- assembled matrices ---------------------------------------------------------
    def _tuned_stiffness(self) -> np.ndarray:
        if "K" not in self._cache:
            n, nb = self.n_sector_dofs, self.n_blades
            k = np.zeros((nb, n, nb, n))
            for j in range(nb):
                k[j, :, j, :] += self.sector_stiffness
                k[j, :, (j + 1) % nb, :] += self.sector_coupling
                k[(j + 1) % nb, :, j, :] += self.sector_coupling.T
            self._cache["K"] = k.reshape(nb * n, nb * n)
        return self._cache["K"]

    def matrices(self, deviations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Assembled mistuned stiffness and mass (undamped).

        Parameters
        ----------
        deviations : ndarray, shape (B, N)

        Returns
        -------
        stiffness, mass : ndarray, shape (B, N*n, N*n)
        """
        d = np.asarray(deviations, dtype=float)
        nb, n = self.n_blades, self.n_sector_dofs
        b = d.shape[0]
        k = np.broadcast_to(self._tuned_stiffness(), (b, nb * n, nb * n)).copy()
        m = np.zeros((b, nb, n, nb, n))
        idx = np.arange(nb)
        m[:, idx, :, idx, :] = self.sector_mass
        if self.mistuning == "mass":
            u = (1.0 + d) ** -2 - 1.0
            m[:, idx, :, idx, :] += u.T[:, :, None, None] * self.blade_mass_matrix
        else:
            s = (1.0 + d) ** 2 - 1.0
            k5 = k.reshape(b, nb, n, nb, n)
            k5[:, idx, :, idx, :] += s.T[:, :, None, None] * self.blade_stiffness_matrix
        return k, m.reshape(b, nb * n, nb * n)

    def _eig(self, deviations):
        nb, n = self.n_blades, self.n_sector_dofs
        d = deviations
        b = d.shape[0]
        m0d = np.diag(self.sector_mass)
        mbd = np.diag(self.blade_mass_matrix)
        mass_is_diagonal = np.count_nonzero(self.sector_mass - np.diag(m0d)) == 0 and (
            np.count_nonzero(self.blade_mass_matrix - np.diag(mbd)) == 0
        )
        if self.mistuning == "mass" and mass_is_diagonal:
            u = (1.0 + d) ** -2 - 1.0
            diag = (m0d[None, None, :] + u[:, :, None] * mbd[None, None, :]).reshape(b, nb * n)
            scale = 1.0 / np.sqrt(diag)
            a = self._tuned_stiffness()[None] * (scale[:, :, None] * scale[:, None, :])
            lam, v = np.linalg.eigh(a)
            modes = scale[:, :, None] * v
        elif self.mistuning == "stiffness":
            k, _ = self.matrices(d)
            linv_t = self._cache.get("linv_t")
            if linv_t is None:
                chol = np.linalg.cholesky(np.kron(np.eye(nb), self.sector_mass))
                linv_t = np.linalg.inv(chol).T
                self._cache["linv_t"] = linv_t
            a = linv_t.T @ k @ linv_t
            lam, v = np.linalg.eigh(a)
            modes = linv_t @ v
        else:
            k, m = self.matrices(d)
            linv_t = np.swapaxes(np.linalg.inv(np.linalg.cholesky(m)), -1, -2)
            a = np.swapaxes(linv_t, -1, -2) @ k @ linv_t
            lam, v = np.linalg.eigh(a)
            modes = linv_t @ v
        if lam[:, 0].min() <= 0:
            raise ValueError(
                "the mistuned stiffness is not positive definite for these deviations; "
                "give blade_stiffness_matrix (the blade's own stiffness) or smaller deviations"
            )
        return lam, modes

    def _bytes_per_pattern(self) -> int:
        """Estimated engine memory per pattern, bytes."""
        return dense_bytes(self.n_blades * self.n_sector_dofs)

    def _force(self, engine_orders):
        nb, n = self.n_blades, self.n_sector_dofs
        j = np.arange(nb)
        f = np.zeros((nb, n, len(engine_orders)), dtype=complex)
        # e * j mod N in exact integers: the phase is exact for any engine order
        e = reduced_engine_orders(engine_orders, nb)
        phase = np.exp(2j * np.pi * (np.outer(j, e) % nb) / nb)
        f[:, self.force_dofs, :] = phase[:, None, :]
        return f.reshape(nb * n, -1)

    @property
    def n_response(self) -> int:
        return len(self.response_dofs)

    def _response(self, modes):
        n = self.n_sector_dofs
        idx = (np.arange(self.n_blades)[:, None] * n + self.response_dofs[None, :]).ravel()
        return modes[:, idx, :]

    def _family_modes(self) -> slice:
        return slice(self.family * self.n_blades, (self.family + 1) * self.n_blades)

    def direct_response(self, deviations, engine_order, frequencies):
        k, m = self.matrices(np.atleast_2d(np.asarray(deviations, dtype=float))[:1])
        k, m = k[0], m[0]
        f = self._force(np.array([int(engine_order) % self.n_blades]))[:, 0]
        w = np.asarray(frequencies, dtype=float)
        a = k[None] * (1 + 1j * self.loss_factor) - (w**2)[:, None, None] * m[None]
        if self.rotating:  # thesis eq. 5-6: + i w Omega G
            from .gyroscopic import assembled_gyroscopic

            d = np.atleast_2d(np.asarray(deviations, dtype=float))[:1]
            g = assembled_gyroscopic(self, d)[0]
            a = a + (1j * self.omega_rotation * w)[:, None, None] * g[None]
        x = np.linalg.solve(a, np.broadcast_to(f, (len(w), len(f)))[..., None])[..., 0]
        n = self.n_sector_dofs
        idx = (np.arange(self.n_blades)[:, None] * n + self.response_dofs[None, :]).ravel()
        return x[:, idx]

    def _blade_rows(self) -> np.ndarray:
        n = self.n_sector_dofs
        return (np.arange(self.n_blades)[:, None] * n + self.blade_dofs[None, :]).ravel()

    def symmetries(self) -> frozenset:
        """Exact symmetries: rotating (Coriolis), reflection (EO reversal) is lost."""
        if self.rotating:
            return frozenset({"rotation"})
        k1 = self.sector_coupling
        symmetric = np.abs(k1 - k1.T).max() <= 1e-12 * max(np.abs(k1).max(), 1e-300)
        return frozenset({"rotation", "reflection"} if symmetric else {"rotation"})
