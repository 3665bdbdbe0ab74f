r"""Order tracking: the forced response as the rotor runs through a speed range.

An engine order ``e`` forces the rotating disc at ``w = |e| Omega`` (rotating frame), so
as the speed ``Omega`` changes, the excitation frequency, the Coriolis term and the
stiffness ``K(Omega) = K_e + Omega^2 (K_g - K_s)`` (:mod:`patopt.models.speed`) change
together. With ``s = Omega^2`` the dynamic stiffness is *linear* in ``s``::

    K(Omega) (1 + i eta) - w^2 M + i w Omega G
        = K_e (1 + i eta) + s B,    B = (K_g - K_s) (1 + i eta) - e^2 M + i |e| G

so the order-tracking response is exactly a pole sum in ``z = s`` (no grid, no
continuation): with ``E = -(K_e (1 + i eta))^-1 B = V diag(mu_m) V^-1`` (``B`` itself
may be singular: ``e = 2`` on free lumped masses)::

    x(s) = sum_m  V[:, m] (V^-1 (K_e (1 + i eta))^-1 f)_m / (1 - s mu_m)
         = sum_m  V[:, m] c_m / (s_m - s),    s_m = 1 / mu_m,  c_m = (...)_m / mu_m

one complex eigenproblem of size ``N n`` per pattern and engine order (the fixed-speed
engine solves one of size ``2 N n`` per pattern for all engine orders). Its peaks over
the speed range are found by the engine's own search (:func:`patopt.engine.response.
modal_peaks`: samples around every pole, Newton refinement on the analytic pole sum,
batched), with ``variable = "w2"``: ``z = Omega^2``, so the "frequency" it returns is
the speed ``Omega``.

:class:`SpeedSweep` wraps a rotating :class:`~patopt.models.CyclicModel` (or
:class:`~patopt.models.CoriolisDisc`) and a speed range; :func:`patopt.forced_response`
on it returns a :class:`~patopt.engine.response.ForcedResponse` whose frequency fields
(``peak_frequency``, ``blade_peak_frequency``, ``tuned_peak_frequency``, ``band``) are
speeds in rad/s, and whose amplification is normalised by the tuned disc's peak over
the same sweep. Every objective, ``run``, ``mc`` and ``study`` use it through
``[excitation] sweep = "speed"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from patopt.engine.checks import as_deviations, as_engine_orders
from patopt.engine.modal import ModalSystem
from patopt.engine.response import ForcedResponse, _single_threaded_blas, modal_peaks
from patopt.models.gyroscopic import EIG_CHUNK, assembled_gyroscopic
from patopt.models.speed import at_speed

__all__ = ["SpeedSweep", "tracking_modal_system", "speed_pole_sum", "RPM"]

#: Eigenvalues ``mu = 1 / s`` below this fraction of the largest are poles at infinity
#: (``B`` singular); they are moved to ``s = 1 / (MU_FLOOR max |mu|)``, where their term
#: is the constant it should be to about ``MU_FLOOR * s / s_min``.
MU_FLOOR = 1e-13

#: One revolution per minute in rad/s.
RPM = 2.0 * math.pi / 60.0


def tracking_modal_system(model, deviations, engine_order: int, coriolis=True) -> ModalSystem:
    """Pole-residue form of the order-tracking response of one engine order in ``s = Omega^2``.

    Parameters
    ----------
    model : CyclicModel
        With ``sector_gyroscopic`` (any ``omega_rotation``: the speed is the variable).
    deviations : ndarray, shape (B, N)
    engine_order : int
        Non-zero; the force is ``exp(i 2 pi e j / N)`` on blade j at ``w = |e| Omega``.
    coriolis : bool
        False drops the Coriolis term (``G = 0``), keeping ``K(Omega)``.

    Returns
    -------
    ModalSystem
        ``variable = "w2"`` (z = Omega^2, rad^2/s^2), ``N n`` poles sorted by real part,
        one engine order.
    """
    e = int(engine_order)
    if e == 0:
        raise ValueError("engine_orders: a speed sweep needs non-zero engine orders (w = e Omega)")
    d = np.asarray(deviations, dtype=float)
    rest, unit = at_speed(model, 0.0), at_speed(model, 1.0)
    k_e, m = rest.matrices(d)
    dk = unit.matrices(d)[0] - k_e  # K_g - K_s, mistuned like the model
    g = assembled_gyroscopic(model, d) if coriolis else None
    force = model._force(np.array([e]))[:, 0]
    rows = model._dof_rows(model.response_dofs)
    return speed_pole_sum(k_e, dk, m, g, force, e, model.loss_factor, rows, model.n_response)


def speed_pole_sum(k_e, dk, m, g, force, engine_order, loss_factor, response_rows, n_response):
    """The pole sum in ``s = Omega^2`` of ``(K_e (1 + i eta) + s B) x = f`` (module doc).

    Parameters
    ----------
    k_e, dk, m : ndarray, shape (B, n, n)
        Elastic stiffness, stiffness per unit speed squared (``K_g - K_s``) and mass.
    g : ndarray, shape (B, n, n), or None
        Gyroscopic matrix per unit speed (None: no Coriolis term).
    force : ndarray, shape (n,), complex
    engine_order : int
    loss_factor : float
    response_rows : ndarray, shape (R, n) or index array (R,)
        The response as rows of ``x`` (an index array) or as a matrix applied to ``x``.
    n_response : int

    Returns
    -------
    ModalSystem
        ``variable = "w2"``, ``n`` poles sorted by real part.
    """
    e, eta = int(engine_order), float(loss_factor)
    n = k_e.shape[1]
    b_mat = dk * (1.0 + 1j * eta) - (e * e) * m
    if g is not None:
        b_mat = b_mat + (1j * abs(e)) * g
    f = np.broadcast_to(np.asarray(force, dtype=complex)[:, None], (len(k_e), n, 1))
    # K_e (1 + i eta) is invertible (B is not always: e = 2 on free lumped masses)
    sol = np.linalg.solve(k_e * (1.0 + 1j * eta), np.concatenate([b_mat, f], axis=2))
    mu, right = np.linalg.eig(-sol[:, :, :n])  # s_m = 1 / mu_m; mu = 0: a pole at infinity
    left = np.linalg.inv(right)
    tiny = MU_FLOOR * np.abs(mu).max(axis=1, keepdims=True)
    mu = np.where(np.abs(mu) < tiny, tiny, mu)  # far beyond any speed: a constant term
    modal_force = (left @ sol[:, :, n:]) / mu[:, :, None]
    poles = 1.0 / mu
    order = np.argsort(poles.real, axis=1, kind="stable")
    poles = np.take_along_axis(poles, order, axis=1)
    right = np.take_along_axis(right, order[:, None, :], axis=2)
    modal_force = np.take_along_axis(modal_force, order[:, :, None], axis=1)
    rows = np.asarray(response_rows)
    response = rows[None] @ right if rows.ndim == 2 else right[:, rows, :]
    return ModalSystem(
        poles=poles,
        response=response,
        modal_force=modal_force,
        variable="w2",
        band_modes=slice(0, n),
        loss_factor=eta,
        n_response=int(n_response),
    )


@dataclass(frozen=True, eq=False)
class SpeedSweep:
    """A rotating model run through a speed range (order tracking).

    Parameters
    ----------
    model : CyclicModel
        Rotating-capable (``sector_gyroscopic`` given); its own ``omega_rotation`` is
        not used.
    speed_range : (float, float)
        ``[low, high]`` rad/s, ``0 <= low <= high`` (``low == high``: one speed).
    omega_rotation : float, optional
        Not a speed (the speed is swept): ``0`` switches the Coriolis term off (as for
        a fixed-speed model; ``dataclasses.replace(sweep, omega_rotation=0.0)`` is
        what the with/without-Coriolis comparisons of ``mc`` and the objectives do),
        any other value keeps it. Default: the model's speed, or the top of the range.

    Every other attribute is the wrapped model's.
    """

    model: object
    speed_range: tuple
    omega_rotation: float | None = None
    _tuned: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        own = getattr(self.model, "tracking_modal_system", None)  # a reduced model's
        if own is None and getattr(self.model, "sector_gyroscopic", None) is None:
            raise ValueError(
                f"sweep: a speed sweep needs a rotating cyclic model (sector_gyroscopic), "
                f"got {type(self.model).__name__}"
            )
        try:
            lo, hi = (float(v) for v in self.speed_range)
        except (TypeError, ValueError):
            raise ValueError(f"speed_range must be [low, high], got {self.speed_range!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi < lo:
            raise ValueError(f"speed_range must satisfy 0 <= low <= high, got {self.speed_range!r}")
        object.__setattr__(self, "speed_range", (lo, hi))
        if self.omega_rotation is None:
            on = self.model.omega_rotation or hi or 1.0
            object.__setattr__(self, "omega_rotation", float(on))

    @property
    def rotating(self) -> bool:
        """True unless the Coriolis term is switched off (``omega_rotation = 0``)."""
        return self.omega_rotation != 0

    def __getattr__(self, name):
        if name.startswith("__") or name in (
            "model",
            "speed_range",
            "omega_rotation",
            "_tuned",
            "tracking_modal_system",
        ):
            raise AttributeError(name)
        return getattr(self.model, name)

    def modal_system(self, deviations, engine_orders, blade_vectors=False):
        """The order-tracking pole sum of one engine order in ``z = Omega^2``.

        What :func:`patopt.frequency_response` evaluates: on a sweep its "frequencies"
        are speeds (rad/s). Sensitivities (``blade_vectors``) need a fixed speed.
        """
        eos, _ = as_engine_orders(engine_orders)
        if blade_vectors or len(eos) != 1:
            raise ValueError(
                "sweep = 'speed': sensitivities and gradients need a fixed speed (run them on "
                "the model at one omega_rotation); the pole sum is per engine order"
            )
        d, _ = as_deviations(deviations, self.model.n_blades)
        return self._tracking(d, int(eos[0]))

    def _tracking(self, d, e):
        own = getattr(self.model, "tracking_modal_system", None)
        if own is not None:  # a reduced rotating model projects its own matrices
            return own(d, e, self.rotating)
        return tracking_modal_system(self.model, d, e, self.rotating)

    def dynamic_system(self, *args, **kwargs):
        """Gradients (worst-case search, sensitivities) need a fixed speed."""
        raise ValueError(
            "sweep = 'speed': gradients (sensitivity, the worst-case search, [study] "
            "worst_case) need a fixed speed; set worst_case = false or run them on the model "
            "at one omega_rotation"
        )

    def blade_peaks(self, deviations, engine_orders):
        """Blade peaks (B, N, E) over the sweep and their speeds (B, N, E), rad/s."""
        d, _ = as_deviations(deviations, self.model.n_blades)
        eos, _ = as_engine_orders(engine_orders)
        peaks, speeds = [], []
        with _single_threaded_blas():
            for e in eos:
                parts = [
                    modal_peaks(self._tracking(d[i : i + EIG_CHUNK], e), self.speed_range)[:2]
                    for i in range(0, len(d), EIG_CHUNK)
                ]  # fmt: skip
                peaks.append(np.concatenate([p[0] for p in parts])[..., 0])
                speeds.append(np.concatenate([p[1] for p in parts])[..., 0])
        return np.stack(peaks, axis=-1), np.stack(speeds, axis=-1)

    def _tuned_reference(self, eos):
        key = tuple(int(e) for e in eos)
        if key not in self._tuned:
            peaks, speeds = self.blade_peaks(np.zeros((1, self.model.n_blades)), eos)
            k = peaks[0].argmax(axis=0)
            idx = np.arange(len(eos))
            self._tuned[key] = (peaks[0][k, idx], speeds[0][k, idx])
        return self._tuned[key]

    def order_tracking_response(self, deviations, engine_order, band=None) -> ForcedResponse:
        """:func:`patopt.forced_response` over the speed range (frequencies are speeds)."""
        if band is not None:
            raise ValueError("band: not with sweep = 'speed' (the speed_range is the band)")
        d, single = as_deviations(deviations, self.model.n_blades)
        eos, single_eo = as_engine_orders(engine_order)
        tuned, tuned_w = self._tuned_reference(eos)
        peaks, speeds = self.blade_peaks(d, eos)
        blade_peaks = peaks / tuned[None, None, :]
        k = blade_peaks.argmax(axis=1)
        amp = np.take_along_axis(blade_peaks, k[:, None, :], axis=1)[:, 0, :]
        amp_w = np.take_along_axis(speeds, k[:, None, :], axis=1)[:, 0, :]

        def shape(a):
            a = a[..., 0] if single_eo else a
            return a[0] if single else a

        band_w = np.tile(np.array(self.speed_range), (len(d), 1))
        return ForcedResponse(
            amplification=shape(amp),
            blade_peaks=shape(blade_peaks),
            peak_frequency=shape(amp_w),
            blade_peak_frequency=shape(speeds),
            tuned_peak=tuned[0] if single_eo else tuned,
            tuned_peak_frequency=tuned_w[0] if single_eo else tuned_w,
            band=band_w[0] if single else band_w,
            engine_orders=eos,
        )
