"""Exact sensitivities of the amplification factor to every blade's deviation.

For one pattern and one engine order the engine's AF is the largest blade peak over the
band divided by the tuned peak: ``AF = |x_r(w*)| / tuned_peak`` at the attaining
response DOF ``r`` and its peak frequency ``w*``. At a peak strictly inside the band
the frequency is stationary (``d|x_r|/dw = 0``), so by the envelope theorem

    dAF/dd_j = (d|x_r| / dd_j)(w*) / tuned_peak,
    d|x_r| = Re(conj(x_r) dx_r) / |x_r|,   dx = -Z^-1 (dZ/dd_j) x,

with the dynamic stiffness ``Z = K (1 + i eta) - w*^2 M`` (complex symmetric). One
adjoint solve ``a = Z^-1 R_r^T`` at ``w*`` gives every ``dx_r/dd_j = -a^T (dZ/dd_j) x``
at once; ``dZ/dd_j`` touches only blade j:

* mass mistuning, ``M_j = M0 + ((1 + d_j)^-2 - 1) Mb``:
  ``dZ/dd_j = 2 w*^2 (1 + d_j)^-3 Mb_j``;
* stiffness mistuning, ``K_j = K0 + ((1 + d_j)^2 - 1) Kb``:
  ``dZ/dd_j = 2 (1 + d_j) (1 + i eta) Kb_j``.

:class:`~patopt.FamilyModel` works in its real travelling-wave basis, where blade j's
mistuning is the rank-one term ``p_j p_j^T`` (``p_j`` row j of ``basis * sqrt(p_n)``,
times ``w_n`` for stiffness), so ``a^T dZ_j x`` is a product of two projections. With a
sector calibration table the effective ``u(d)`` (or ``s(d)``) is the exact formula plus a
piecewise-linear correction, whose slope is used: exact between the table's nodes, but
the AF is not differentiable at a node (one sits at d = 0), where the one-sided slope of
the interval holding ``d`` is returned.

The engine's peak frequency ``w*`` is refined by a few Newton steps on ``|x_r(w)|^2``
(the engine stops within 1 % of a half-power width; the gradient's error is first order
in that offset), so the gradient is the exact one of the peak the engine found.

Rotating models. With Coriolis forces (a :class:`~patopt.CyclicModel` with
``omega_rotation`` and ``sector_gyroscopic``, such as :class:`~patopt.CoriolisDisc`) the
dynamic stiffness ``Z = K (1 + i eta) - w^2 M + i w Omega G(d)`` is not symmetric
(``G`` is skew): the adjoint is the left solve ``a = Z^-T R_r^T``, and with mass
mistuning ``dZ/dd_j`` holds ``i w* Omega u'(d_j) Gb_j`` too (the blade's gyroscopic block
scales with its mass). The peak frequency is refined by Newton's method in ``w``.
Checked against central differences of the engine to 1e-5.

Ties. For the tuned disc and for periodic patterns several blades (or response DOFs)
attain the same peak: the AF is then the max of several smooth functions and has no
gradient, only one-sided derivatives. :func:`sensitivity` returns the gradient of the
peak the engine attained (its blade, DOF and frequency) and sets ``tied`` where another
blade's peak is within ``TIE_RTOL`` of it. A peak on a band edge (``at_band_edge``) is not
stationary, and with the default band the edges move with the deviations: the gradient
there is the fixed-frequency one, not exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from patopt.engine.checks import as_deviations, as_engine_orders
from patopt.engine.response import forced_response
from patopt.models import CyclicModel, FamilyModel, LumpedDisc
from patopt.models.base import real_fourier_basis
from patopt.models.gyroscopic import assembled_gyroscopic

__all__ = [
    "Sensitivity",
    "sensitivity",
    "DynamicSystem",
    "dynamic_system",
    "peak_gradients",
    "TIE_RTOL",
    "rotation_problem",
]

#: Two blade peaks within this relative distance of each other are tied.
TIE_RTOL = 1e-6
#: Newton steps refining the engine's peak frequency (each: three solves).
PEAK_NEWTON = 3
#: A peak within this fraction of a half-power width of a band edge is on the edge.
EDGE_TOL = 1e-3


@dataclass(frozen=True)
class DynamicSystem:
    """A batch of B mistuned systems as dense matrices, with the mistuning derivatives.

    Attributes
    ----------
    stiffness, mass : ndarray, shape (B, n, n)
        Undamped real symmetric ``K`` and ``M``; damping is ``K (1 + i eta)``.
    force : ndarray, shape (n, E), complex
        Force vector of each engine order.
    response : ndarray, shape (N * n_response, n)
        Response rows, blade by blade: ``x_r = response[r] @ x``.
    n_response : int
    loss_factor : float
    gyroscopic : ndarray, shape (B, n, n), optional
        Rotating models: the skew-symmetric ``G`` per unit rotation speed, so that
        ``Z = K (1 + i eta) - w^2 M + i w Omega G``.
    omega_rotation : float
        ``Omega``, rad/s (0: not rotating).
    dstiffness, dmass, dgyroscopic : callable or None
        ``f(a, x, p) -> ndarray (T, N)``: ``a^T (dK/dd_j) x`` (resp. ``dM/dd_j``) for
        every blade j, for complex vectors ``a``, ``x`` of shape (T, n) that belong to
        the patterns ``p`` (int array, shape (T,), indices into the batch).
    """

    stiffness: np.ndarray
    mass: np.ndarray
    force: np.ndarray
    response: np.ndarray
    n_response: int
    loss_factor: float
    dstiffness: object = None
    dmass: object = None
    gyroscopic: np.ndarray | None = None
    omega_rotation: float = 0.0
    dgyroscopic: object = None


def _slope(model, d):
    """d/dd of the model's mistuning value (u or s), shape like d."""
    if model.mistuning == "mass":
        exact = -2.0 * (1.0 + d) ** -3
    else:
        exact = 2.0 * (1.0 + d)
    cal = getattr(model, "calibration", None)
    if cal is None:
        return exact
    grid, values = cal
    base = (1.0 + grid) ** -2 - 1.0 if model.mistuning == "mass" else (1.0 + grid) ** 2 - 1.0
    corr = values - base
    seg = np.diff(corr) / np.diff(grid)
    i = np.searchsorted(grid, d, side="right") - 1
    inside = (i >= 0) & (i < len(seg))
    return exact + np.where(inside, seg[np.clip(i, 0, len(seg) - 1)], 0.0)


def _cyclic_system(model, d, eos) -> DynamicSystem:
    cyc = getattr(model, "cyclic", model)
    k, m = cyc.matrices(d)
    nb, n = cyc.n_blades, cyc.n_sector_dofs
    idx = (np.arange(nb)[:, None] * n + cyc.response_dofs[None, :]).ravel()
    resp = np.zeros((len(idx), nb * n))
    resp[np.arange(len(idx)), idx] = 1.0
    slope = _slope(cyc, d)  # (B, N)

    def block_form(mat):
        def f(a, x, rows):
            ab = a.reshape(a.shape[0], nb, n)
            xb = x.reshape(x.shape[0], nb, n)
            return slope[rows] * np.einsum("bjp,pq,bjq->bj", ab, mat, xb)

        return f

    dk = block_form(cyc.blade_stiffness_matrix) if cyc.mistuning == "stiffness" else None
    dm = block_form(cyc.blade_mass_matrix) if cyc.mistuning == "mass" else None
    rotating = {}
    if getattr(cyc, "rotating", False):  # G_j = G0 + u_j Gb: moves with mass mistuning
        rotating = {
            "gyroscopic": assembled_gyroscopic(cyc, d),
            "omega_rotation": float(cyc.omega_rotation),
            "dgyroscopic": (
                block_form(cyc.blade_gyroscopic_matrix) if cyc.mistuning == "mass" else None
            ),
        }
    return DynamicSystem(
        k,
        m,
        cyc._force(eos),
        resp,
        cyc.n_response,
        cyc.loss_factor,
        dstiffness=dk,
        dmass=dm,
        **rotating,
    )


def _family_system(model, d, eos) -> DynamicSystem:

    n = model.n_blades
    basis, nd = real_fourier_basis(n)
    w = model.tuned_frequencies[nd]
    g = np.sqrt(model.participation[nd])
    values = model.mistuning_values(d)  # (B, N)
    b = d.shape[0]
    eye = np.broadcast_to(np.eye(n), (b, n, n))
    if model.mistuning == "stiffness":
        p = basis * (g * w)[None, :]
        k = np.diag(w**2)[None] + np.einsum("jm,bj,jn->bmn", p, values, p)
        m = eye.copy()
    else:
        p = basis * g[None, :]
        k = np.broadcast_to(np.diag(w**2), (b, n, n)).copy()
        m = eye + np.einsum("jm,bj,jn->bmn", p, values, p)
    slope = _slope(model, d)

    def rank_one(a, x, rows):
        return slope[rows] * (a @ p.T) * (x @ p.T)

    resp = basis * model.blade_amplitude[nd][None, :]
    return DynamicSystem(
        k,
        m,
        model._force(eos),
        resp,
        1,
        model.loss_factor,
        dstiffness=rank_one if model.mistuning == "stiffness" else None,
        dmass=rank_one if model.mistuning == "mass" else None,
    )


def rotation_problem(model) -> str | None:
    """Why :func:`sensitivity` refuses ``model`` (a rotating one), or None.

    Rotating cyclic models (and their wrappers) have the exact left-solve adjoint. Any
    other model that reports ``rotating`` (a reduced or family model of a rotating disc)
    has no dense gyroscopic matrices here and is refused: never a wrong number.
    """
    if getattr(model, "speed_range", None) is not None:  # a speed sweep (order tracking)
        return (
            "sweep = 'speed': sensitivities and gradients need a fixed speed (run them on the "
            "model at one omega_rotation)"
        )
    inner = getattr(model, "cyclic", model)
    if isinstance(inner, CyclicModel) and not hasattr(model, "dynamic_system"):
        return None  # rotating cyclic models: the exact adjoint with the left solve
    if getattr(inner, "rotating", False) or getattr(model, "rotating", False):
        omega = getattr(inner, "omega_rotation", getattr(model, "omega_rotation", None))
        return (
            f"omega_rotation: sensitivity does not support rotating models yet (omega_rotation "
            f"= {omega:g} with Coriolis coupling: the exact adjoint of the non-symmetric "
            "system is not implemented); allowed: omega_rotation = 0"
        )
    return None


def dynamic_system(model, deviations, engine_orders) -> DynamicSystem:
    """Dense dynamic matrices of a batch and the derivatives of its mistuning.

    Parameters
    ----------
    model : LumpedDisc, CyclicModel or FamilyModel, or any model with a
        ``dynamic_system(deviations, engine_orders)`` method returning a
        :class:`DynamicSystem`.
    deviations : ndarray, shape (B, N)
    engine_orders : ndarray of int, shape (E,)

    Returns
    -------
    DynamicSystem
    """

    d = np.atleast_2d(np.asarray(deviations, dtype=float))
    eos = np.asarray(engine_orders, dtype=int)
    problem = rotation_problem(model)
    if problem is not None:
        raise ValueError(problem)
    if hasattr(model, "dynamic_system"):
        return model.dynamic_system(d, eos)
    if isinstance(model, (CyclicModel, LumpedDisc)) or isinstance(
        getattr(model, "cyclic", None), CyclicModel
    ):  # LumpedDisc, FanDisc and other wrappers of a cyclic model
        return _cyclic_system(model, d, eos)
    if isinstance(model, FamilyModel):
        return _family_system(model, d, eos)
    raise ValueError(
        f"sensitivity: model type {type(model).__name__} has no dense dynamic matrices "
        "(supported: LumpedDisc, FanDisc, CyclicModel, FamilyModel, or a model with a "
        "dynamic_system method)"
    )


@dataclass(frozen=True)
class Sensitivity:
    """Gradient of the amplification factor with respect to the blade deviations.

    Shapes are for a (B, N) batch and n_eo engine orders; a single (N,) pattern drops
    the batch axis and a single int engine order drops the EO axis (as in
    :class:`~patopt.ForcedResponse`). ``numpy.asarray(result)`` is the gradient.

    Attributes
    ----------
    gradient : ndarray, shape (B, N, n_eo)
        ``dAF/dd_j`` (per unit deviation, so 0.01 of deviation changes AF by
        ``0.01 * gradient``) of the peak the engine attained.
    amplification : ndarray, shape (B, n_eo)
        The engine's AF.
    peak_blade : ndarray of int, shape (B, n_eo)
        The slot whose peak is the AF.
    peak_frequency : ndarray, shape (B, n_eo)
        The refined peak frequency at which the gradient is taken (model unit).
    tied : ndarray of bool, shape (B, n_eo)
        Another blade's (or response DOF's) peak is within ``TIE_RTOL`` of the AF: the
        AF is not differentiable there and ``gradient`` is that of the attained peak.
    at_band_edge : ndarray of bool, shape (B, n_eo)
        The peak sits on the band edge (not stationary; gradient not exact).
    engine_orders : ndarray of int, shape (n_eo,)
    """

    gradient: np.ndarray
    amplification: np.ndarray
    peak_blade: np.ndarray
    peak_frequency: np.ndarray
    tied: np.ndarray
    at_band_edge: np.ndarray
    engine_orders: np.ndarray

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.gradient, dtype=dtype)


def _solve(z, rhs):
    return np.linalg.solve(z, rhs[..., None])[..., 0]


def peak_gradients(sysm, pattern, blade, eo_index, frequency):
    """Gradients of chosen blade peaks, each at its own peak frequency.

    Parameters
    ----------
    sysm : DynamicSystem
        The batch (B patterns).
    pattern, blade, eo_index : ndarray of int, shape (T,)
        Which pattern, blade and engine order (column of ``sysm.force``) each peak is.
    frequency : ndarray, shape (T,)
        The engine's peak frequency of each (refined here by Newton's method).

    Returns
    -------
    gradient : ndarray, shape (T, N)
        ``d|x_r|/dd_j`` at the peak (not yet divided by the tuned peak).
    peak : ndarray, shape (T,)
        ``|x_r|`` at the refined frequency.
    frequency : ndarray, shape (T,)
        The refined peak frequency.
    dof_tied : ndarray of bool, shape (T,)
        Two response DOFs of the blade attain the peak.
    """
    if sysm.gyroscopic is not None and sysm.omega_rotation != 0:
        return _rotating_peak_gradients(sysm, pattern, blade, eo_index, frequency)
    eta, nr = sysm.loss_factor, sysm.n_response
    t = len(pattern)
    n_b = sysm.response.shape[0] // nr
    zk = sysm.stiffness[pattern] * (1.0 + 1j * eta)
    mass = sysm.mass[pattern]
    f = sysm.force[:, eo_index].T  # (T, n)
    s = np.asarray(frequency, dtype=float) ** 2
    rows = sysm.response.reshape(n_b, nr, -1)[blade]  # (T, nr, n)
    z = zk - s[:, None, None] * mass
    x = _solve(z, f)
    xr_all = np.abs(np.einsum("brn,bn->br", rows, x))
    r_sel = xr_all.argmax(axis=1)
    dof_tied = np.zeros(t, dtype=bool)
    if nr > 1:
        srt = np.sort(xr_all, axis=1)
        dof_tied = srt[:, -2] >= srt[:, -1] * (1.0 - TIE_RTOL)
    row = rows[np.arange(t), r_sel]  # (T, n)
    width = eta * s
    for _ in range(PEAK_NEWTON):
        x1 = _solve(z, np.einsum("bij,bj->bi", mass, x))
        x2 = 2.0 * _solve(z, np.einsum("bij,bj->bi", mass, x1))
        xr, xr1, xr2 = (np.einsum("bn,bn->b", row, v) for v in (x, x1, x2))
        g1 = 2.0 * np.real(np.conj(xr) * xr1)
        g2 = 2.0 * (np.abs(xr1) ** 2 + np.real(np.conj(xr) * xr2))
        step = np.where(g2 < 0, -g1 / np.where(g2 < 0, g2, 1.0), 0.0)
        step = np.where(np.abs(step) < 0.5 * width, step, 0.0)
        s = s + step
        z = zk - s[:, None, None] * mass
        x = _solve(z, f)
    a = _solve(z, row.astype(complex))  # Z symmetric: a^T dZ x = row Z^-1 dZ x
    xr = np.einsum("bn,bn->b", row, x)
    dz = np.zeros((t, n_b), dtype=complex)
    if sysm.dstiffness is not None:
        dz += (1.0 + 1j * eta) * sysm.dstiffness(a, x, pattern)
    if sysm.dmass is not None:
        dz -= s[:, None] * sysm.dmass(a, x, pattern)
    grad = np.real(np.conj(xr)[:, None] * -dz) / np.abs(xr)[:, None]
    return grad, np.abs(xr), np.sqrt(s), dof_tied


def _select_row(sysm, pattern, blade, x):
    """The response row of each peak's attaining DOF, and whether two DOFs tie."""
    nr = sysm.n_response
    n_b = sysm.response.shape[0] // nr
    rows = sysm.response.reshape(n_b, nr, -1)[blade]  # (T, nr, n)
    xr_all = np.abs(np.einsum("brn,bn->br", rows, x))
    r_sel = xr_all.argmax(axis=1)
    dof_tied = np.zeros(len(pattern), dtype=bool)
    if nr > 1:
        srt = np.sort(xr_all, axis=1)
        dof_tied = srt[:, -2] >= srt[:, -1] * (1.0 - TIE_RTOL)
    return rows[np.arange(len(pattern)), r_sel], dof_tied


def _rotating_peak_gradients(sysm, pattern, blade, eo_index, frequency):
    """:func:`peak_gradients` of a rotating system: ``Z(w) = K (1 + i eta) - w^2 M +
    i w Omega G`` is not symmetric, so the adjoint is the left solve ``a = Z^-T r``
    (``dx_r = -a^T dZ x``), and ``dZ/dd_j`` holds ``i w Omega dG/dd_j``."""
    eta, omega = sysm.loss_factor, sysm.omega_rotation
    n_b = sysm.response.shape[0] // sysm.n_response
    zk = sysm.stiffness[pattern] * (1.0 + 1j * eta)
    mass, gyro = sysm.mass[pattern], 1j * omega * sysm.gyroscopic[pattern]
    f = sysm.force[:, eo_index].T  # (T, n)
    w = np.asarray(frequency, dtype=float).copy()

    def z_of(w):
        return zk - (w**2)[:, None, None] * mass + w[:, None, None] * gyro

    z = z_of(w)
    x = _solve(z, f)
    row, dof_tied = _select_row(sysm, pattern, blade, x)
    width = eta * w
    for _ in range(PEAK_NEWTON):  # Newton on |x_r(w)|^2 in w: Z' = -2 w M + i Omega G
        dz = -2.0 * w[:, None, None] * mass + gyro
        x1 = -_solve(z, np.einsum("bij,bj->bi", dz, x))
        x2 = -_solve(
            z, 2.0 * np.einsum("bij,bj->bi", dz, x1) - 2.0 * np.einsum("bij,bj->bi", mass, x)
        )
        xr, xr1, xr2 = (np.einsum("bn,bn->b", row, v) for v in (x, x1, x2))
        g1 = 2.0 * np.real(np.conj(xr) * xr1)
        g2 = 2.0 * (np.abs(xr1) ** 2 + np.real(np.conj(xr) * xr2))
        step = np.where(g2 < 0, -g1 / np.where(g2 < 0, g2, 1.0), 0.0)
        step = np.where(np.abs(step) < 0.5 * width, step, 0.0)
        w = w + step
        z = z_of(w)
        x = _solve(z, f)
    a = _solve(np.swapaxes(z, 1, 2), row.astype(complex))  # the left solution
    xr = np.einsum("bn,bn->b", row, x)
    dzd = np.zeros((len(pattern), n_b), dtype=complex)
    if sysm.dstiffness is not None:
        dzd += (1.0 + 1j * eta) * sysm.dstiffness(a, x, pattern)
    if sysm.dmass is not None:
        dzd -= (w**2)[:, None] * sysm.dmass(a, x, pattern)
    if sysm.dgyroscopic is not None:
        dzd += (1j * omega * w)[:, None] * sysm.dgyroscopic(a, x, pattern)
    grad = np.real(np.conj(xr)[:, None] * -dzd) / np.abs(xr)[:, None]
    return grad, np.abs(xr), w, dof_tied


def _gradients(model, d, eos, res):
    """Gradients for a (B, N) batch whose engine result ``res`` has (B, ., E) arrays."""
    sysm = dynamic_system(model, d, eos)
    b, n_b = d.shape
    n_e = len(eos)
    peaks = res.blade_peaks  # (B, N, E)
    kstar = peaks.argmax(axis=1)  # (B, E)
    af = np.take_along_axis(peaks, kstar[:, None, :], axis=1)[:, 0, :]
    w = np.take_along_axis(res.blade_peak_frequency, kstar[:, None, :], axis=1)[:, 0, :]
    second = np.sort(peaks, axis=1)[:, -2, :] if n_b > 1 else np.zeros_like(af)
    tied = second >= af * (1.0 - TIE_RTOL)
    pat, eo = np.meshgrid(np.arange(b), np.arange(n_e), indexing="ij")
    g, _, w_out, dof_tied = peak_gradients(sysm, pat.ravel(), kstar.ravel(), eo.ravel(), w.ravel())
    grad = np.moveaxis(g.reshape(b, n_e, n_b), 1, 2) / res.tuned_peak[None, None, :]
    w_out = w_out.reshape(b, n_e)
    tied |= dof_tied.reshape(b, n_e)
    lo, hi = res.band[:, 0], res.band[:, 1]
    tol = EDGE_TOL * sysm.loss_factor * w_out
    edge = (w - lo[:, None] <= tol) | (hi[:, None] - w <= tol)
    return grad, af, kstar, w_out, tied, edge


def sensitivity(model, deviations, engine_order, band=None) -> Sensitivity:
    """Exact gradient of the amplification factor with respect to every deviation.

    Parameters
    ----------
    model : LumpedDisc, CyclicModel or FamilyModel
        Any model the engine supports that has dense dynamic matrices (see
        :func:`dynamic_system`); both mistuning kinds.
    deviations : array_like, shape (N,) or (B, N)
        Blade frequency deviations (fractions), slot order.
    engine_order : int or sequence of int
    band : (float, float), optional
        As in :func:`patopt.forced_response`.

    Returns
    -------
    Sensitivity
        ``gradient`` of shape (B, N, n_eo) (``dAF/dd_j``, per unit deviation), with the
        ``tied`` and ``at_band_edge`` masks; see the module docstring for ties.

    Examples
    --------
    >>> import numpy as np, patopt
    >>> disc = patopt.LumpedDisc(n_blades=7, blade_mass=1.0, disc_mass=1.0,
    ...     blade_stiffness=1.0, disc_stiffness=1.0, coupling_stiffness=0.05,
    ...     loss_factor=0.003)
    >>> d = np.linspace(-0.02, 0.03, 7) ** 2
    >>> sens = patopt.sensitivity(disc, d, engine_order=[2, 3])
    >>> sens.gradient.shape, bool(sens.tied.any())
    ((7, 2), False)
    """

    d, single = as_deviations(deviations, model.n_blades)
    eos, single_eo = as_engine_orders(engine_order)
    res = forced_response(model, d, eos, band=band)
    grad, af, kstar, w, tied, edge = _gradients(model, d, eos, res)

    def shape(a):
        if single_eo:
            a = a[..., 0]
        return a[0] if single else a

    return Sensitivity(
        gradient=shape(grad),
        amplification=shape(af),
        peak_blade=shape(kstar),
        peak_frequency=shape(w),
        tied=shape(tied),
        at_band_edge=shape(edge),
        engine_orders=eos,
    )
