"""A cyclic assembly of N identical sectors given by its sector matrices."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse

from patopt.engine.checks import (
    MAX_MAGNITUDE,
    check_choice,
    check_int,
    check_loss_factor,
    check_magnitude,
    check_memory,
    reduced_engine_orders,
)
from patopt.engine.modal import ModalSystem
from patopt.models import _fastpath
from patopt.models.base import MISTUNING_KINDS, BladedDiscModel, freeze
from patopt.models.gyroscopic import assembled_gyroscopic, rotating_modal_system
from patopt.models.registry import register_model
from patopt.models.speed import apply_speed_stiffness


def _as_square(name: str, value, n: int | None = None) -> np.ndarray:
    if scipy.sparse.issparse(value):  # after the memory guard (_check_dense_memory)
        value = value.toarray()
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


#: Dense (n, n) sector matrices alive at once while a CyclicModel is built from full
#: sector matrices (K, M, Kb, Mb given; K0, K1, M0, M1 and the blade blocks folded;
#: the per-ND complex Hermitian copies and eigh workspace).
SECTOR_COPIES = 16


def _check_dense_memory(model) -> None:
    """Refuse, before any dense allocation, a dense model too large for this machine.

    Counts the dense sector copies of the build (``SECTOR_COPIES`` float64 (n, n),
    n = DOFs of the full sector as given, sparse or not) and the assembled dense
    matrices of one pattern (:func:`dense_bytes`); sparse big sectors belong in
    :class:`patopt.models.cmm.CMMModel`, which never forms them.
    """
    shape = getattr(model.sector_mass, "shape", None)
    if shape is None or len(shape) != 2:
        return  # not a matrix: _as_square names the problem
    n_full = int(shape[0])
    nb = check_int("n_blades", model.n_blades, minimum=3)
    n = n_full - (0 if model.high_dofs is None else len(np.atleast_1d(model.high_dofs)))
    sector, disc = SECTOR_COPIES * 8 * n_full**2, dense_bytes(nb * n)
    check_memory(
        "sector_mass" if sector >= disc else "n_blades",  # the field that makes it big
        sector + disc,
        f"the dense exact model of {nb} sectors x {n_full} DOFs ({SECTOR_COPIES} dense "
        f"{n_full} x {n_full} sector copies and dense {nb * n} x {nb * n} disc matrices; "
        'for a big sector use [model] type = "cmm", which stays sparse)',
    )


def check_not_rotating(model, what: str) -> None:
    """Refuse a rotating model where a reduction would drop its Coriolis forces.

    The family and reduced models project onto the resting tuned modes and keep no
    gyroscopic matrix: on a rotating disc their amplification is wrong by up to about
    25 % (the 24-blade thesis disc at gamma = 0.062), so they refuse it and name the
    reduction that keeps rotation (their ``from_cyclic`` returns it).
    """
    if getattr(model, "rotating", False):
        raise ValueError(
            f"{what}: the model rotates (omega_rotation = {model.omega_rotation:g} with "
            "sector_gyroscopic), and this reduction keeps no Coriolis forces; use "
            '[model] type = "rotating_reduced" (RotatingReducedModel, which '
            "ReducedModel.from_cyclic returns for a rotating model) or the exact model, or "
            "set omega_rotation = 0"
        )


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


def _nd_modes(cyc, nd: int):
    """Sector eigenpairs at one nodal diameter (mass-normalised), real for ND 0 and N/2.

    ``eigh(K, M)`` resolves eigenvalues to about ``eps * lambda_max``: for an FE sector
    (``lambda_max / lambda_min`` 1.2e7 on the example) the lowest modes then have
    relative residuals of 2e-10. Their inverse problem ``M v = (1 / lambda) K v`` holds
    them as its largest eigenvalues, to 4e-12; so the modes below the geometric middle
    of the spectrum come from it, the others from ``eigh(K, M)`` (the two sets stay
    orthogonal to rounding: they are eigenvectors of one pencil, well separated).
    """
    k, m = cyc.sector_stiffness_at(nd), cyc.sector_mass_at(nd)
    if nd == 0 or 2 * nd == cyc.n_blades:
        k, m = k.real, m.real
    lam, vec = scipy.linalg.eigh(k, m)
    if lam[0] <= 0 or lam[-1] <= lam[0] * 1e3:
        return lam, vec
    try:
        nu, low = scipy.linalg.eigh(m, k)  # ascending 1/lambda, low^H K low = I
    except np.linalg.LinAlgError:
        return lam, vec
    n_low = int(np.searchsorted(lam, np.sqrt(lam[0] * lam[-1])))
    nu, low = nu[::-1][:n_low], low[:, ::-1][:, :n_low]
    lam = lam.copy()
    vec = vec.copy()
    lam[:n_low] = 1.0 / nu
    vec[:, :n_low] = low / np.sqrt(nu)[None, :]  # mass-normalised
    return lam, vec


def _assembled(y: np.ndarray, nd: int, n_blades: int) -> list:
    """Real assembled vectors (N*n,) spanning the travelling waves of sector vector y.

    For an M-normalised sector mode ``y`` at nodal diameter ``nd`` these are
    M-orthonormal assembled modes (one for ND 0 and N/2, the cosine and sine pair else).
    """
    j = np.arange(n_blades)
    wave = np.exp(2j * np.pi * nd * j / n_blades)[:, None] * y[None, :] / np.sqrt(n_blades)
    if nd == 0 or 2 * nd == n_blades:
        return [wave.real.ravel()]
    return [np.sqrt(2.0) * wave.real.ravel(), np.sqrt(2.0) * wave.imag.ravel()]


@register_model(
    "cyclic",
    kinds={
        "blade_dofs": "ints",
        "force_dofs": "ints",
        "response_dofs": "ints",
        "low_dofs": "ints",
        "high_dofs": "ints",
    },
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
        ``M0``/``K0`` (for example a blade spring to a disc DOF, or an FE blade's own
        element matrices including its root DOFs).
    sector_mass_coupling : array_like, shape (n, n), optional
        ``M1``: mass coupling from sector j to sector j+1 (consistent or Craig–Bampton
        masses; default zero). The sector mass at nodal diameter n is then
        ``M0 + M1 e^{i theta} + M1^T e^{-i theta}``.
    low_dofs, high_dofs : sequence of int, optional
        An FE sector with both cyclic boundaries: ``sector_stiffness`` and
        ``sector_mass`` are then the full sector matrices, ``high_dofs[i]`` of sector j
        is ``low_dofs[i]`` of sector j+1, and ``sector_coupling`` is omitted. The high
        DOFs are eliminated (giving K0, K1, M0, M1) and every DOF index, given in the
        full numbering, is renumbered; afterwards both fields are None. See also
        :meth:`from_sector`.
    fast_path : bool
        Solve non-diagonal-mass systems in the tuned modal basis (:mod:`._fastpath`,
        default True); False forces the direct per-pattern Cholesky path (for checks).
    sector_geometric_stiffness, sector_spin_softening : array_like, shape (n, n), optional
        ``K_g`` and ``K_s``: the geometric (centrifugal stress) and spin-softening
        stiffness per unit rotation speed squared (N/m per (rad/s)^2), symmetric, in
        the numbering of ``sector_stiffness`` (full sector matrices with
        ``low_dofs``/``high_dofs``). The model is then the disc at ``omega_rotation``:
        ``sector_stiffness`` and ``sector_coupling`` hold ``K(Omega) = K_e +
        Omega^2 (K_g - K_s)`` after construction (:mod:`patopt.models.speed`).

    Notes
    -----
    Frequencies are in rad/s (square roots of the eigenvalues of ``K`` and ``M``).
    """

    n_blades: int
    sector_mass: np.ndarray
    sector_stiffness: np.ndarray
    sector_coupling: np.ndarray | None = None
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
    sector_mass_coupling: np.ndarray | None = None
    low_dofs: np.ndarray | None = None
    high_dofs: np.ndarray | None = None
    fast_path: bool = True
    sector_geometric_stiffness: np.ndarray | None = None
    sector_spin_softening: np.ndarray | None = None
    _speed_terms: dict | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        n_blades = check_int("n_blades", self.n_blades, minimum=3)
        s(self, "n_blades", n_blades)
        _check_dense_memory(self)  # before anything dense (the speed terms densify K)
        apply_speed_stiffness(self)  # K(Omega) = K_e + Omega^2 (K_g - K_s): models/speed.py
        if not isinstance(self.fast_path, (bool, np.bool_)):
            raise ValueError(f"fast_path must be true or false, got {self.fast_path!r}")
        if self.low_dofs is not None or self.high_dofs is not None:
            self._eliminate_high_dofs()
        if self.sector_coupling is None:
            raise ValueError(
                "sector_coupling missing: give K1 (sector j to j+1) or the full sector "
                "matrices with low_dofs and high_dofs"
            )
        m0, k0, k1 = self._check_sector_matrices()
        n = m0.shape[0]
        s(self, "loss_factor", check_loss_factor(self.loss_factor))
        check_choice("mistuning", self.mistuning, MISTUNING_KINDS)
        s(self, "family", check_int("family", self.family, minimum=0))
        if self.family >= n:
            raise ValueError(f"family must be < {n} (the sector has {n} DOFs), got {self.family}")
        blade = _as_dofs("blade_dofs", self.blade_dofs, n)
        s(self, "force_dofs", _as_dofs("force_dofs", self.force_dofs, n))
        s(self, "response_dofs", _as_dofs("response_dofs", self.response_dofs, n))
        s(self, "blade_dofs", blade)
        mb, kb = self._blade_blocks(m0, k0, blade)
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
        self._check_rotation(n)
        self._check_tuned_assembly()

    def _check_sector_matrices(self):
        """``M0``, ``K0``, ``K1`` checked (``M1`` frozen in place), shape (n, n) each."""
        m0 = _as_square("sector_mass", self.sector_mass)
        n = m0.shape[0]
        k0 = _as_square("sector_stiffness", self.sector_stiffness, n)
        k1 = _as_square("sector_coupling", self.sector_coupling, n)
        m1 = (
            np.zeros((n, n))
            if self.sector_mass_coupling is None
            else _as_square("sector_mass_coupling", self.sector_mass_coupling, n)
        )
        _check_symmetric("sector_mass", m0)
        _check_symmetric("sector_stiffness", k0)
        if np.linalg.eigvalsh(m0).min() <= 0:
            raise ValueError("sector_mass must be positive definite (all masses > 0)")
        object.__setattr__(self, "sector_mass_coupling", freeze(m1))
        return m0, k0, k1

    def _blade_blocks(self, m0, k0, blade):
        """The blade's mass and stiffness blocks ``Mb``, ``Kb`` (given or by default)."""
        n = m0.shape[0]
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
        return mb, kb

    def _check_rotation(self, n: int) -> None:
        """``omega_rotation`` and ``sector_gyroscopic`` (skew-symmetric), checked."""
        s = object.__setattr__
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

    def _check_tuned_assembly(self) -> None:
        try:
            freqs = self._nodal_diameter_eigenvalues()
        except np.linalg.LinAlgError:
            raise ValueError(
                "sector_mass_coupling: the assembled tuned mass is not positive definite"
            ) from None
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
        """Pole-residue form of the forced response (:class:`patopt.engine.modal.ModalSystem`).

        Rotating (``omega_rotation != 0`` with ``sector_gyroscopic``): the 2n complex
        poles in ``z = w`` of the gyroscopic system (:mod:`patopt.models.gyroscopic`);
        otherwise the base class's real modes in ``z = w^2``.
        """
        if self.rotating:
            return rotating_modal_system(self, deviations, engine_orders, blade_vectors)
        if self._uses_fast_path():
            return self._fast_modal_system(deviations, engine_orders, blade_vectors)
        return super().modal_system(deviations, engine_orders, blade_vectors=blade_vectors)

    def _eliminate_high_dofs(self) -> None:
        """Full sector matrices with paired cyclic boundaries -> M0, M1, K0, K1.

        The high-side DOFs of sector j are the low-side DOFs of sector j+1: they are
        removed and their rows and columns folded onto the low-side DOFs (own-sector
        blocks into M0/K0, cross-sector blocks into M1/K1); the DOF indices are
        renumbered to the kept DOFs.
        """
        s = object.__setattr__
        if self.low_dofs is None or self.high_dofs is None:
            raise ValueError("low_dofs and high_dofs must be given together")
        if self.sector_coupling is not None or self.sector_mass_coupling is not None:
            raise ValueError(
                "sector_coupling: omit it with low_dofs/high_dofs (K1 follows from the "
                "full sector matrices)"
            )
        mass = _as_square("sector_mass", self.sector_mass)
        n = mass.shape[0]
        stiff = _as_square("sector_stiffness", self.sector_stiffness, n)
        _check_symmetric("sector_mass", mass)
        _check_symmetric("sector_stiffness", stiff)
        low = _as_dofs("low_dofs", self.low_dofs, n)
        high = _as_dofs("high_dofs", self.high_dofs, n)
        if len(low) != len(high):
            raise ValueError(
                f"low_dofs and high_dofs must pair up one to one, got {len(low)} low and "
                f"{len(high)} high DOFs"
            )
        both = np.intersect1d(low, high)
        if both.size:
            raise ValueError(f"high_dofs must not also be low_dofs, got {both.tolist()} in both")
        keep = np.setdiff1d(np.arange(n), high)
        pos = np.searchsorted(keep, low)

        def fold(a):
            a0 = a[np.ix_(keep, keep)].copy()
            a0[np.ix_(pos, pos)] += a[np.ix_(high, high)]
            a1 = np.zeros_like(a0)
            a1[:, pos] += a[np.ix_(keep, high)]
            return a0, a1

        m0, m1 = fold(mass)
        k0, k1 = fold(stiff)
        s(self, "sector_mass", m0)
        s(self, "sector_stiffness", k0)
        s(self, "sector_coupling", k1)
        s(self, "sector_mass_coupling", m1 if np.any(m1) else None)
        for name in ("blade_dofs", "force_dofs", "response_dofs"):
            dofs = _as_dofs(name, getattr(self, name), n)
            bad = np.intersect1d(dofs, high)
            if bad.size:
                raise ValueError(
                    f"{name} must not hold high_dofs (they belong to the next sector), "
                    f"got {bad.tolist()}; name their low_dofs partners"
                )
            s(self, name, np.searchsorted(keep, dofs))
        for name in ("blade_mass_matrix", "blade_stiffness_matrix"):
            a = getattr(self, name)
            if a is not None:
                a = _as_square(name, a, n)
                if np.any(a[high]) or np.any(a[:, high]):
                    raise ValueError(f"{name} must be zero at the high_dofs")
                s(self, name, a[np.ix_(keep, keep)])
        s(self, "low_dofs", None)
        s(self, "high_dofs", None)

    @classmethod
    def from_sector(
        cls, stiffness, mass, low_dofs, high_dofs, *, n_blades, **kwargs
    ) -> CyclicModel:
        """A cyclic model from one FE sector with both cyclic boundaries.

        Parameters
        ----------
        stiffness, mass : array_like or sparse matrix, shape (n, n)
            The full sector stiffness (N/m) and mass (kg), symmetric, including the
            DOFs of both cyclic boundaries (in the sector's cylindrical coordinates).
        low_dofs, high_dofs : sequence of int
            Paired boundary DOF indices: ``high_dofs[i]`` of sector j is
            ``low_dofs[i]`` of sector j+1.
        n_blades : int
        **kwargs
            The other :class:`CyclicModel` fields (``blade_dofs``, ``force_dofs``,
            ``response_dofs``, ``loss_factor``, ...), DOF indices in the full numbering.
        """
        return cls(  # sparse input is densified only after the memory guard
            n_blades=n_blades,
            sector_stiffness=stiffness,
            sector_mass=mass,
            low_dofs=low_dofs,
            high_dofs=high_dofs,
            **kwargs,
        )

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

    def sector_mass_at(self, nodal_diameter: int) -> np.ndarray:
        """Complex Hermitian sector mass ``M0 + M1 e^{i theta} + M1^T e^{-i theta}``."""
        theta = 2.0 * np.pi * nodal_diameter / self.n_blades
        m1 = self.sector_mass_coupling
        return self.sector_mass + m1 * np.exp(1j * theta) + m1.T * np.exp(-1j * theta)

    def _nodal_diameter_eigenvalues(self) -> np.ndarray:
        """Squared tuned frequencies, shape (N//2 + 1, n): row = nodal diameter."""
        if "nd_eig" not in self._cache:
            rows = [
                scipy.linalg.eigh(
                    self.sector_stiffness_at(nd), self.sector_mass_at(nd), eigvals_only=True
                )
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
            Sector mode shape, mass-normalised (``shape^H M(n) shape = 1`` with the
            sector mass at that nodal diameter, :meth:`sector_mass_at`).
        """
        family = self.family if family is None else family
        w, v = scipy.linalg.eigh(
            self.sector_stiffness_at(nodal_diameter), self.sector_mass_at(nodal_diameter)
        )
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
    def _assemble(self, a0: np.ndarray, a1: np.ndarray) -> np.ndarray:
        n, nb = self.n_sector_dofs, self.n_blades
        a = np.zeros((nb, n, nb, n))
        for j in range(nb):
            a[j, :, j, :] += a0
            a[j, :, (j + 1) % nb, :] += a1
            a[(j + 1) % nb, :, j, :] += a1.T
        return a.reshape(nb * n, nb * n)

    def _tuned_stiffness(self) -> np.ndarray:
        if "K" not in self._cache:
            self._cache["K"] = self._assemble(self.sector_stiffness, self.sector_coupling)
        return self._cache["K"]

    def _tuned_mass(self) -> np.ndarray:
        if "M" not in self._cache:
            self._cache["M"] = self._assemble(self.sector_mass, self.sector_mass_coupling)
        return self._cache["M"]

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
        m = np.broadcast_to(self._tuned_mass(), (b, nb * n, nb * n)).copy()
        m = m.reshape(b, nb, n, nb, n)
        idx = np.arange(nb)
        if self.mistuning == "mass":
            u = (1.0 + d) ** -2 - 1.0
            m[:, idx, :, idx, :] += u.T[:, :, None, None] * self.blade_mass_matrix
        else:
            s = (1.0 + d) ** 2 - 1.0
            k5 = k.reshape(b, nb, n, nb, n)
            k5[:, idx, :, idx, :] += s.T[:, :, None, None] * self.blade_stiffness_matrix
        return k, m.reshape(b, nb * n, nb * n)

    # -- the exact fast path (non-diagonal mass) -------------------------------------
    def _mass_is_diagonal(self) -> bool:
        if "diag_mass" not in self._cache:
            m0, mb = self.sector_mass, self.blade_mass_matrix
            self._cache["diag_mass"] = bool(
                np.count_nonzero(m0 - np.diag(np.diag(m0))) == 0
                and np.count_nonzero(mb - np.diag(np.diag(mb))) == 0
                and not np.any(self.sector_mass_coupling)
            )
        return self._cache["diag_mass"]

    def _uses_fast_path(self) -> bool:
        """The tuned-modal-basis path of :mod:`._fastpath` (non-diagonal mass only)."""
        return bool(self.fast_path) and not self._mass_is_diagonal()

    def _mistuning_values(self, deviations) -> np.ndarray:
        d = np.asarray(deviations, dtype=float)
        return (1.0 + d) ** -2 - 1.0 if self.mistuning == "mass" else (1.0 + d) ** 2 - 1.0

    def _fast_basis(self) -> _fastpath.TunedBasis:
        if "fast" not in self._cache:
            blade = (
                self.blade_mass_matrix if self.mistuning == "mass" else self.blade_stiffness_matrix
            )
            phi, lam = self._tuned_modes()
            self._cache["fast"] = _fastpath.modal_basis(
                phi, lam, blade, self.n_blades, self.mistuning
            )
        return self._cache["fast"]

    def _tuned_modes(self) -> tuple[np.ndarray, np.ndarray]:
        """Tuned modes of the assembled disc from the sector at every nodal diameter.

        Returns
        -------
        phi : ndarray, shape (N*n, N*n)
            Real mass-normalised modes (cosine/sine pairs of each travelling wave),
            columns in ascending order of frequency.
        lam : ndarray, shape (N*n,)
            Squared tuned frequencies, ascending.

        One small Hermitian problem per nodal diameter instead of one dense ``eigh``
        of the assembled matrices: nodal diameters cannot mix through rounding, which
        on the 26 x 20 example sector (eigenvalues spanning 1.2e7) makes the mistuned
        responses of the fast path 40x more accurate (4e-10 against a refined dense
        solve, mass mistuning).
        """
        nb = self.n_blades
        cols, lams = [], []
        for nd in range(nb // 2 + 1):
            w, v = _nd_modes(self, nd)
            for f in range(len(w)):
                vecs = _assembled(v[:, f], nd, nb)
                cols += vecs
                lams += [w[f]] * len(vecs)
        lam = np.asarray(lams, dtype=float)
        order = np.argsort(lam, kind="stable")
        return np.column_stack(cols)[:, order], lam[order]

    def _dof_rows(self, dofs) -> np.ndarray:
        """Assembled DOF indices of sector DOFs ``dofs`` on every blade, blade by blade."""
        n = self.n_sector_dofs
        return (np.arange(self.n_blades)[:, None] * n + np.asarray(dofs)[None, :]).ravel()

    def _fast_modal_system(self, deviations, engine_orders, blade_vectors: bool = False):
        """The :class:`~patopt.engine.modal.ModalSystem` by the fast path (non-diagonal mass).

        For a non-diagonal mass (an FE sector) the modes come from the tuned-basis fast
        path and are formed only at the force, response (and, if asked, blade) DOFs.
        """

        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        eos = reduced_engine_orders(engine_orders, self.n_blades)  # exact for any order
        basis = self._fast_basis()
        lam, coords = _fastpath.eig_coordinates(
            basis, self._mistuning_values(d), refine=self._family_modes()
        )
        self._check_positive(lam)
        nb = self.n_blades
        shapes = basis.shapes
        fdofs = self._dof_rows(self.force_dofs)
        phase = np.exp(2j * np.pi * (np.outer(np.arange(nb), eos) % nb) / nb)  # (N, E)
        # the force is phase_j at every force DOF of blade j: sum those rows per blade
        f_rows = shapes[fdofs].reshape(nb, len(self.force_dofs), -1).sum(axis=1)  # (N, n)
        gen_force = f_rows.T @ phase  # (n, E): Phi^T f in coordinates
        ct = np.swapaxes(coords, 1, 2)
        modal_force = (ct @ gen_force.real) + 1j * (ct @ gen_force.imag)
        response = shapes[self._dof_rows(self.response_dofs)] @ coords
        right = left = None
        if blade_vectors:
            right = shapes[self._dof_rows(self.blade_dofs)] @ coords
            left = np.swapaxes(right, 1, 2)
        return ModalSystem(
            poles=lam * (1.0 + 1j * self.loss_factor),
            response=response,
            modal_force=modal_force,
            variable="w2",
            band_modes=self._family_modes(),
            loss_factor=self.loss_factor,
            n_response=self.n_response,
            blade_right=right,
            blade_left=left,
        )

    @staticmethod
    def _check_positive(lam) -> None:
        if lam[:, 0].min() <= 0:
            raise ValueError(
                "the mistuned stiffness is not positive definite for these deviations; "
                "give blade_stiffness_matrix (the blade's own stiffness) or smaller deviations"
            )

    def _eig(self, deviations):
        nb, n = self.n_blades, self.n_sector_dofs
        d = deviations
        b = d.shape[0]
        m0d = np.diag(self.sector_mass)
        mbd = np.diag(self.blade_mass_matrix)
        mass_is_diagonal = self._mass_is_diagonal()
        if self._uses_fast_path():
            lam, modes = _fastpath.eig(
                self._fast_basis(), self._mistuning_values(d), refine=self._family_modes()
            )
        elif self.mistuning == "mass" and mass_is_diagonal:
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
                chol = np.linalg.cholesky(self._tuned_mass())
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
        self._check_positive(lam)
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

        def symmetric(a):
            return a is None or np.abs(a - a.T).max() <= 1e-12 * max(np.abs(a).max(), 1e-300)

        ok = symmetric(self.sector_coupling) and symmetric(self.sector_mass_coupling)
        return frozenset({"rotation", "reflection"} if ok else {"rotation"})


class CyclicWrapper(BladedDiscModel):
    """A model defined by its own parameters that builds a :class:`CyclicModel`.

    Subclasses set the field ``cyclic`` in ``__post_init__``; everything numerical (the
    modal system, the dense solve, symmetries, the memory estimate) is the cyclic
    model's. :class:`~patopt.models.lumped.LumpedDisc` and
    :class:`~patopt.models.fan.FanDisc` are such models.
    """

    cyclic: CyclicModel

    def modal_system(self, deviations, engine_orders, blade_vectors=False):
        return self.cyclic.modal_system(deviations, engine_orders, blade_vectors)

    def symmetries(self):
        return self.cyclic.symmetries()

    def direct_response(self, deviations, engine_order, frequencies):
        return self.cyclic.direct_response(deviations, engine_order, frequencies)

    def _blade_rows(self):
        return self.cyclic._blade_rows()

    def _eig(self, deviations):
        return self.cyclic._eig(deviations)

    def _force(self, engine_orders):
        return self.cyclic._force(engine_orders)

    def _bytes_per_pattern(self) -> int:
        return self.cyclic._bytes_per_pattern()

    def _response(self, modes):
        return self.cyclic._response(modes)

    def _family_modes(self):
        return self.cyclic._family_modes()

    def _check_band_overlap(self):
        self.cyclic._check_band_overlap()

    @property
    def n_response(self) -> int:
        return self.cyclic.n_response

    def tuned_family_frequencies(self):
        return self.cyclic.tuned_family_frequencies()

    def matrices(self, deviations):
        """Assembled mistuned stiffness and mass, see :meth:`CyclicModel.matrices`."""
        return self.cyclic.matrices(np.atleast_2d(deviations))
