"""One isolated mode family, reduced in the travelling-wave basis."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from patopt.engine.checks import (
    MAX_MAGNITUDE,
    check_choice,
    check_int,
    check_loss_factor,
    check_memory,
    reduced_engine_orders,
)
from patopt.models.base import MISTUNING_KINDS, BladedDiscModel, freeze, real_fourier_basis
from patopt.models.cyclic import CyclicModel
from patopt.models.registry import register_model
from patopt.models.rotating_reduced import RotatingReducedModel


def _per_nodal_diameter(name: str, value, n_blades: int, *, upper: float | None = None):
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a list of numbers") from exc
    want = n_blades // 2 + 1
    if a.ndim != 1:
        raise ValueError(
            f"{name} must be a flat list of {want} values (nodal diameters 0..{n_blades // 2}), "
            f"got an array of shape {a.shape}"
        )
    if a.size != want:
        raise ValueError(
            f"{name} must have {want} values (nodal diameters 0..{n_blades // 2} for "
            f"{n_blades} blades), got {a.size}"
        )
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"{name} must be finite and > 0, got {a.tolist()}")
    if upper is not None and np.any(a > upper * (1 + 1e-12)):
        raise ValueError(f"{name} must be <= {upper}, got {a.tolist()}")
    limit = MAX_MAGNITUDE**0.5  # frequencies are squared
    if np.any(a > limit) or np.any(a < 1.0 / limit):
        raise ValueError(
            f"{name} must be in [{1 / limit:g}, {limit:g}] (rescale the unit), got "
            f"{a.min():g} to {a.max():g}"
        )
    return freeze(a)


def _sector_calibration(cyc, family, w2, participation, grid=None):
    """Effective u(d) or s(d) that makes a uniformly mistuned FMM match the exact sector.

    For a uniform deviation d the reduced model gives ``w_n^2 / (1 + u p_n)`` (mass) or
    ``w_n^2 (1 + s p_n)`` (stiffness); the exact mistuned sector gives ``lambda_n(d)``.
    Solving per nodal diameter and averaging gives the table value.
    """

    grid = np.linspace(-0.4, 0.6, 101) if grid is None else grid
    values = np.empty_like(grid)
    nds = range(cyc.n_blades // 2 + 1)
    stiff = [cyc.sector_stiffness_at(nd) for nd in nds]
    mass = [cyc.sector_mass_at(nd) for nd in nds]
    for i, d in enumerate(grid):
        lam = np.empty(len(stiff))
        for k, (kn, mn) in enumerate(zip(stiff, mass)):
            if cyc.mistuning == "mass":
                m = mn + ((1 + d) ** -2 - 1) * cyc.blade_mass_matrix
                lam[k] = scipy.linalg.eigh(kn, m, eigvals_only=True)[family]
            else:
                kk = kn + ((1 + d) ** 2 - 1) * cyc.blade_stiffness_matrix
                lam[k] = scipy.linalg.eigh(kk, mn, eigvals_only=True)[family]
        if cyc.mistuning == "mass":
            values[i] = np.mean((w2 / lam - 1.0) / participation)
        else:
            values[i] = np.mean((lam / w2 - 1.0) / participation)
    return grid, values


@register_model(
    "family",
    kinds={
        "tuned_frequencies": "floats",
        "participation": "floats",
        "blade_amplitude": "floats",
    },
    exclude=("calibration",),
)
@dataclass(frozen=True, kw_only=True, eq=False)
class FamilyModel(BladedDiscModel):
    r"""One isolated mode family in the travelling-wave basis (FMM / SNM).

    Built from the tuned natural frequencies of the family for nodal diameters
    0..N//2, what any FE cyclic-symmetry run gives (the idea of Feiner & Griffin's
    Fundamental Mistuning Model). With ``E[j, n] = exp(i 2 pi j n / N) / sqrt(N)``,
    ``W = diag(w_n)`` (``w_n = w_{N-n}``) and ``G = diag(sqrt(p_n))`` the blade modal
    participation (identity by default), in modal coordinates ``q``:

    * stiffness mistuning: ``K = W^2 + W G E^H diag(s) E G W``, ``M = I``,
      ``s_j = (1 + d_j)^2 - 1`` (the exact ratio, not the linearised ``2 d_j``);
    * mass mistuning: ``K = W^2``, ``M = I + G E^H diag(u) E G``,
      ``u_j = (1 + d_j)^-2 - 1``;
    * damping ``K (1 + i eta)``; engine order e forces harmonic ``e mod N`` with modal
      force ``sqrt(N) a_e``; blade responses ``x = E A q`` with ``A = diag(a_n)`` the
      blade amplitude (``a_n = sqrt(p_n)`` by default, so ``A = G``).

    With ``G = A = I`` a tuned blade has peak ``1/(w_e^2 eta)`` and, for mass
    mistuning, no pattern can exceed Whitehead's bound ``(1 + sqrt(N))/2``.
    Internally the problem is solved in the equivalent real cos/sin basis.

    Parameters
    ----------
    n_blades : int
        Number of blades N >= 3.
    tuned_frequencies : array_like, shape (N//2 + 1,)
        Tuned natural frequencies of the family for nodal diameters 0..N//2, in any
        unit (Hz or rad/s); bands and peak frequencies are reported in that unit.
    loss_factor : float
        Structural damping loss factor ``eta`` > 0.
    mistuning : {"mass", "stiffness"}
        How a deviation is realised (default ``"mass"``).
    participation : array_like, shape (N//2 + 1,), optional
        ``p_n`` in (0, 1]: the blade's share of the modal mass (mass mistuning) or of
        the modal strain energy (stiffness mistuning) per nodal diameter, a
        subset-of-nominal-modes projection. Default: all ones (blade-dominated family).
    blade_amplitude : array_like, shape (N//2 + 1,), optional
        Relative modal amplitude ``a_n`` at the forced and measured blade DOF; default
        ``sqrt(participation)``. Only ratios matter.
    calibration : (array_like, array_like), optional
        A table ``(deviations, values)`` replacing the exact ``u(d)`` (mass) or ``s(d)``
        (stiffness) by a sector-calibrated effective value: the one that makes a
        uniformly mistuned reduced disc reproduce the exact mistuned sector frequencies
        (averaged over nodal diameters). It absorbs, per blade, the leading (second
        order) coupling to the truncated mode families. ``from_cyclic`` builds it;
        outside the table the correction at its nearest end is kept.
    family : int
        The column to take when ``tuned_frequencies`` is a (nodal diameter, family)
        table, e.g. read from a ``nodal_diameter, family, frequency`` CSV (default 0).
    """

    n_blades: int
    tuned_frequencies: np.ndarray
    loss_factor: float
    mistuning: str = "mass"
    participation: np.ndarray | None = None
    blade_amplitude: np.ndarray | None = None
    calibration: tuple | None = None
    family: int = 0
    _ops: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        n = check_int("n_blades", self.n_blades, minimum=3)
        s(self, "n_blades", n)
        check_memory("n_blades", 6 * 8 * n**2, f"one pattern of {n} blades (dense {n} x {n})")
        s(self, "family", check_int("family", self.family, minimum=0))
        table = np.asarray(self.tuned_frequencies, dtype=float)
        if table.ndim == 2 and table.shape[1] > 1 and table.shape[0] != n // 2 + 1:
            raise ValueError(
                f"tuned_frequencies must have shape ({n // 2 + 1},) or ({n // 2 + 1}, "
                f"n_families) (nodal diameters 0..{n // 2} for {n} blades), got shape "
                f"{table.shape}"
            )
        if table.ndim == 2 and table.shape[1] > 1:  # (nodal diameter, family) table
            if self.family >= table.shape[1]:
                raise ValueError(
                    f"family must be < {table.shape[1]} (the tuned_frequencies table has "
                    f"{table.shape[1]} families), got {self.family}"
                )
            s(self, "tuned_frequencies", table[:, self.family])
        s(
            self,
            "tuned_frequencies",
            _per_nodal_diameter("tuned_frequencies", self.tuned_frequencies, n),
        )
        s(self, "loss_factor", check_loss_factor(self.loss_factor))
        check_choice("mistuning", self.mistuning, MISTUNING_KINDS)
        p = np.ones(n // 2 + 1) if self.participation is None else self.participation
        s(self, "participation", _per_nodal_diameter("participation", p, n, upper=1.0))
        a = np.sqrt(self.participation) if self.blade_amplitude is None else self.blade_amplitude
        s(self, "blade_amplitude", _per_nodal_diameter("blade_amplitude", a, n))
        if self.calibration is not None:
            try:
                grid, values = (np.asarray(a, dtype=float).ravel() for a in self.calibration)
            except (TypeError, ValueError):
                raise ValueError("calibration must be two arrays (deviations, values)") from None
            if grid.size != values.size or grid.size < 2 or np.any(np.diff(grid) <= 0):
                raise ValueError(
                    "calibration must be two arrays of equal length >= 2 with "
                    "strictly increasing deviations"
                )
            if not np.all(np.isfinite(values)):
                raise ValueError("calibration values must be finite")
            s(self, "calibration", (freeze(grid), freeze(values)))
        basis, nd = real_fourier_basis(n)
        w = self.tuned_frequencies[nd]
        g = np.sqrt(self.participation[nd])
        amp = self.blade_amplitude[nd]
        self._ops.update(
            basis=basis,
            w=w,
            mix_mass=basis * (g / w)[None, :],
            mix_stiffness=basis * (g * w)[None, :],
            response=basis * amp[None, :],
            amp=amp,
        )

    @classmethod
    def from_cyclic(
        cls, model, family: int = 0, calibrate: bool = True
    ) -> FamilyModel | RotatingReducedModel:
        """Reduce one mode family of a cyclic (or lumped) model.

        On a rotating model (``omega_rotation != 0`` with ``sector_gyroscopic``) it
        returns a :class:`~patopt.models.RotatingReducedModel` on this family instead
        (the Coriolis coupling kept; ``calibrate`` does not apply; its accuracy against the
        exact rotating model: the rotating guide), since a family model has none.

        The tuned frequencies, the blade participation (``phi^H Mb phi`` for mass
        mistuning, ``phi^H Kb phi / w^2`` for stiffness) and the blade amplitude at the
        first force DOF are taken from the family's tuned sector modes for nodal
        diameters 0..N//2. With ``calibrate`` (default) and mass mistuning, the blade
        mistuning is calibrated on the exact sector (see ``calibration``) over deviations
        -40 %..+60 %. (Stiffness mistuning keeps the exact formula: there the family's
        frequency is far from linear in ``s``, and no per-blade value represents it.)

        Parameters
        ----------
        model : CyclicModel or LumpedDisc
        family : int
            Mode family, 0 = lowest.
        calibrate : bool
            Build the sector calibration table (False: the plain blade-alone formulas).
        """
        cyc = getattr(model, "cyclic", model)
        if not isinstance(cyc, CyclicModel):
            raise ValueError(
                f"from_cyclic needs a CyclicModel or LumpedDisc, got {type(model).__name__}"
            )
        family = check_int("family", family, minimum=0)
        if family >= cyc.n_sector_dofs:
            raise ValueError(f"family must be < {cyc.n_sector_dofs}, got {family}")
        if getattr(cyc, "rotating", False):  # keep the Coriolis forces: the rotating one
            src = cyc if cyc.family == family else dataclasses.replace(cyc, family=family)
            return RotatingReducedModel(source=src, families=[family])
        freqs, part, amp = [], [], []
        fdof = cyc.force_dofs[0]
        for nd in range(cyc.n_blades // 2 + 1):
            lam, phi = cyc.tuned_mode(nd, family)
            if cyc.mistuning == "mass":
                p = np.real(np.conj(phi) @ cyc.blade_mass_matrix @ phi)
            else:
                p = np.real(np.conj(phi) @ cyc.blade_stiffness_matrix @ phi) / lam
            freqs.append(np.sqrt(lam))
            part.append(min(max(p, 1e-12), 1.0))
            amp.append(max(abs(phi[fdof]), 1e-12))
        amp = np.array(amp)
        freqs, part = np.array(freqs), np.array(part)
        calibrate = calibrate and cyc.mistuning == "mass"
        table = _sector_calibration(cyc, family, freqs**2, part) if calibrate else None
        return cls(
            n_blades=cyc.n_blades,
            tuned_frequencies=freqs,
            loss_factor=cyc.loss_factor,
            mistuning=cyc.mistuning,
            participation=part,
            blade_amplitude=amp / amp.max(),
            calibration=table,
        )

    def tuned_family_frequencies(self) -> np.ndarray:
        return np.array(self.tuned_frequencies)

    def mistuning_values(self, deviations) -> np.ndarray:
        """``u(d) = (1+d)^-2 - 1`` (mass) or ``s(d) = (1+d)^2 - 1`` (stiffness), or the
        calibrated effective values when a calibration table is set."""
        d = np.asarray(deviations, dtype=float)
        exact = (1.0 + d) ** -2 - 1.0 if self.mistuning == "mass" else (1.0 + d) ** 2 - 1.0
        if self.calibration is None:
            return exact
        grid, values = self.calibration
        base = (1.0 + grid) ** -2 - 1.0 if self.mistuning == "mass" else (1.0 + grid) ** 2 - 1.0
        return exact + np.interp(d, grid, values - base)

    def _eig(self, deviations):
        d = deviations
        if self.mistuning == "stiffness":
            s = self.mistuning_values(d)
            if s.min() <= -1.0:
                raise ValueError("the calibrated stiffness mistuning makes a blade stiffness <= 0")
            b = self._ops["mix_stiffness"]
            a = (b.T[None, :, :] * s[:, None, :]) @ b
            idx = np.arange(self.n_blades)
            a[:, idx, idx] += self._ops["w"] ** 2
            lam, modes = np.linalg.eigh(a)
        else:
            # K = W^2 is diagonal: with psi = W phi, W^-1 M W^-1 psi = (1/lambda) psi.
            u = self.mistuning_values(d)
            if u.min() <= -1.0:
                raise ValueError("the calibrated mass mistuning makes a blade mass <= 0")
            b = self._ops["mix_mass"]
            a = (b.T[None, :, :] * u[:, None, :]) @ b
            idx = np.arange(self.n_blades)
            a[:, idx, idx] += self._ops["w"] ** -2
            mu, psi = np.linalg.eigh(a)
            mu, psi = mu[:, ::-1], psi[:, :, ::-1]
            lam = 1.0 / mu
            modes = psi / self._ops["w"][None, :, None] / np.sqrt(mu)[:, None, :]
        return lam, modes

    def _bytes_per_pattern(self) -> int:
        """Estimated engine memory per pattern, bytes."""
        return 6 * 8 * self.n_blades**2

    def _force(self, engine_orders):
        nb = self.n_blades
        j = np.arange(nb)
        e = reduced_engine_orders(engine_orders, nb)  # exact: e * j mod N in integers
        phase = np.exp(2j * np.pi * (np.outer(j, e) % nb) / nb)
        return self._ops["amp"][:, None] * (self._ops["basis"].T @ phase)

    def _response(self, modes):
        return self._ops["response"] @ modes

    def _family_modes(self) -> slice:
        return slice(0, self.n_blades)

    def direct_response(self, deviations, engine_order, frequencies):
        """Dense solve in the travelling-wave basis ``E[j, n] = e^{i 2 pi j n / N} / sqrt(N)``."""
        n = self.n_blades
        d = np.asarray(deviations, dtype=float).reshape(n)
        nd = np.minimum(np.arange(n), n - np.arange(n))
        w = self.tuned_frequencies[nd]
        g = np.sqrt(self.participation[nd])
        a = self.blade_amplitude[nd]
        j = np.arange(n)
        e = np.exp(2j * np.pi * np.outer(j, np.arange(n)) / n) / np.sqrt(n)
        v = self.mistuning_values(d)
        mix = (g[:, None] * e.conj().T) * v[None, :] @ (e * g[None, :])
        if self.mistuning == "stiffness":
            k = np.diag(w**2) + w[:, None] * mix * w[None, :]
            m = np.eye(n, dtype=complex)
        else:
            k = np.diag(w**2).astype(complex)
            m = np.eye(n) + mix
        eo = int(engine_order) % n
        f = np.zeros(n, complex)
        f[eo] = np.sqrt(n) * a[eo]
        freq = np.asarray(frequencies, dtype=float)
        z = k[None] * (1 + 1j * self.loss_factor) - (freq**2)[:, None, None] * m[None]
        q = np.linalg.solve(z, np.broadcast_to(f, (len(freq), n))[..., None])[..., 0]
        return q @ (e * a[None, :]).T
