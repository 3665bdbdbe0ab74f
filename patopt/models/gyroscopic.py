r"""Exact forced response of rotating cyclic models with Coriolis (gyroscopic) forces.

In the rotating frame the mistuned forced response at frequency ``w`` is (thesis eq. 5-6)::

    (K (1 + i eta) - w^2 M + i w Omega G) x = f

with ``G`` skew-symmetric. The gyroscopic modes do not diagonalise ``K (1 + i eta)``
together with ``M``, so nothing like the real modal sum of the non-rotating engine holds.
It is exact on the 2n poles of the state-space form in ``z = w``: with ``M = L L^T``,
``u = L^T x``, ``Kt = L^-1 K (1 + i eta) L^-T``, ``Gt = L^-1 G L^-T`` and ``y = w u / c``
(``c`` a frequency scale for conditioning)::

    S = [[0,     c I      ],      (S - w) [u; y] = [0; L^-1 f / c]
         [Kt/c,  i Omega Gt]]

so with ``S = V diag(p) W`` (``W = V^-1``)::

    x(w) = sum_m  (L^-T V_u)[:, m] * (W[m, n:] L^-1 f / c) / (p_m - w)

exactly, damping included (the eigenproblem is solved once per loss factor). The left
vectors are the rows of the inverse of the right-vector matrix: separate left
eigenvector solves mis-pair the (near) double roots of a tuned disc. All 2n poles are
kept; the positive-frequency ones have positive imaginary parts (``eta > 0``).
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from patopt.engine.checks import as_deviations, as_engine_orders
from patopt.engine.modal import ModalSystem
from patopt.models.speed import sector_stiffness_at_speed

__all__ = [
    "assembled_gyroscopic",
    "rotating_modal_system",
    "state_space_modal_system",
    "sector_frequencies",
    "campbell_table",
    "campbell_crossings",
    "excited_wave",
    "evaluate",
]

#: Patterns per batched complex eig (bounds memory: 64 x 192 x 192 complex is 38 MB).
EIG_CHUNK = 64


def assembled_gyroscopic(model, deviations) -> np.ndarray:
    """Assembled mistuned gyroscopic matrix per unit rotation speed.

    Parameters
    ----------
    model : CyclicModel
        With ``sector_gyroscopic``.
    deviations : ndarray, shape (B, N)

    Returns
    -------
    ndarray, shape (B, N*n, N*n)
        Block diagonal: ``G0 + u_j Gb`` on sector j, ``u_j = (1 + d_j)^-2 - 1`` for mass
        mistuning (the blade's gyroscopic block scales with its mass), ``G0`` otherwise.
    """
    d = np.asarray(deviations, dtype=float)
    nb, n = model.n_blades, model.n_sector_dofs
    b = d.shape[0]
    g = np.zeros((b, nb, n, nb, n))
    idx = np.arange(nb)
    g[:, idx, :, idx, :] = model.sector_gyroscopic
    if model.mistuning == "mass":
        u = (1.0 + d) ** -2 - 1.0
        g[:, idx, :, idx, :] += u.T[:, :, None, None] * model.blade_gyroscopic_matrix
    return g.reshape(b, nb * n, nb * n)


def _mass_factor(mass: np.ndarray):
    """``L^-1`` for ``M = L L^T`` as a scale vector (diagonal M) or a matrix stack."""
    diag = np.diagonal(mass, axis1=1, axis2=2)
    if np.count_nonzero(mass - diag[:, :, None] * np.eye(mass.shape[1])) == 0:
        return 1.0 / np.sqrt(diag), None
    return None, np.linalg.inv(np.linalg.cholesky(mass))


def _state_space_eig(k, mass, g, omega_rotation, loss_factor):
    """Sorted poles and the right / left vectors in x of the state-space form.

    Parameters
    ----------
    k, mass, g : ndarray, shape (B, n, n)
        Stiffness, mass and gyroscopic matrices (per unit rotation speed).
    omega_rotation, loss_factor : float

    Returns
    -------
    poles : ndarray, shape (B, 2n), complex
        Sorted by real part.
    x_right : ndarray, shape (B, n, 2n)
        Right vectors in the physical coordinates x.
    x_left : ndarray, shape (B, 2n, n)
        Left vectors (rows of the inverse right-vector matrix, the y-part, divided by
        the frequency scale), in x: ``x(w) = x_right diag(1 / (p - w)) x_left f``.
    """
    b, n, _ = k.shape
    scale, linv = _mass_factor(mass)
    if scale is not None:
        kt = k * (scale[:, :, None] * scale[:, None, :])
        gt = g * (scale[:, :, None] * scale[:, None, :])
    else:
        lt = np.swapaxes(linv, 1, 2)
        kt = linv @ k @ lt
        gt = linv @ g @ lt
    # frequency scale for conditioning: the rms of the undamped frequencies
    c = np.sqrt(np.maximum(np.trace(kt, axis1=1, axis2=2) / n, 1e-300))  # (B,)
    ci = c[:, None, None]
    a = np.zeros((b, 2 * n, 2 * n), dtype=complex)
    a[:, :n, n:] = ci * np.eye(n)
    a[:, n:, :n] = kt * ((1.0 + 1j * loss_factor) / ci)
    a[:, n:, n:] = (1j * omega_rotation) * gt
    poles, right = np.linalg.eig(a)
    left = np.linalg.inv(right)
    order = np.argsort(poles.real, axis=1, kind="stable")
    poles = np.take_along_axis(poles, order, axis=1)
    right = np.take_along_axis(right, order[:, None, :], axis=2)
    left = np.take_along_axis(left, order[:, :, None], axis=1)
    ru = right[:, :n, :]  # (B, n, 2n): u-part of the right vectors
    lw = left[:, :, n:] / ci  # (B, 2n, n): y-part of the left vectors, / c
    if scale is not None:
        return poles, scale[:, :, None] * ru, lw * scale[:, None, :]
    return poles, np.swapaxes(linv, 1, 2) @ ru, lw @ linv


def state_space_modal_system(
    stiffness,
    mass,
    gyroscopic,
    omega_rotation,
    loss_factor,
    force,
    response_index,
    band_modes=None,
    n_response=1,
    blade_index=None,
) -> ModalSystem:
    """Pole-residue form of ``(K (1 + i eta) - w^2 M + i w Omega G) x = f`` in ``z = w``.

    Parameters
    ----------
    stiffness, mass, gyroscopic : ndarray, shape (B, n, n)
        Real ``K`` (symmetric), ``M`` (symmetric positive definite), ``G`` (skew, per unit
        rotation speed) of each pattern.
    omega_rotation : float
        ``Omega``, rad/s (0 is allowed: then the poles are ``+-sqrt(lambda (1 + i eta))``).
    loss_factor : float
        ``eta`` > 0.
    force : ndarray, shape (n, E), complex
        One force vector per engine order.
    response_index : ndarray of int, shape (R,)
        The DOFs whose response is returned (blade by blade).
    band_modes : slice, optional
        Indices into the sorted poles the default band targets; default all the
        positive-frequency poles ``slice(n, 2n)``.
    n_response : int
        Response DOFs per blade.
    blade_index : ndarray of int, optional
        Mistuned blade DOFs: return right and left vectors there as well.

    Returns
    -------
    ModalSystem
        ``variable = "w"``, 2n poles sorted by real part (n negative, n positive).
    """
    k = np.asarray(stiffness, dtype=float)
    n = k.shape[1]
    f = np.asarray(force, dtype=complex)
    poles, x_right, x_left = _state_space_eig(
        k, np.asarray(mass, dtype=float), np.asarray(gyroscopic, dtype=float),
        omega_rotation, loss_factor,
    )  # fmt: skip
    if np.any(poles[:, n - 1].real >= 0) or np.any(poles[:, n].real <= 0):
        raise ValueError(
            "the rotating system has a pole on the imaginary axis (a rigid-body mode or an "
            "unstable rotation speed): omega_rotation is too high for this model"
        )
    modal_force = x_left @ f  # (B, 2n, E)
    ms = ModalSystem(
        poles=poles,
        response=x_right[:, np.asarray(response_index), :],
        modal_force=modal_force,
        variable="w",
        band_modes=slice(n, 2 * n) if band_modes is None else band_modes,
        loss_factor=float(loss_factor),
        n_response=int(n_response),
        blade_right=None if blade_index is None else x_right[:, blade_index, :],
        blade_left=None if blade_index is None else x_left[:, :, blade_index],
    )
    return ms


def rotating_modal_system(model, deviations, engine_orders, blade_vectors=False):
    """:class:`ModalSystem` of a rotating :class:`~patopt.models.CyclicModel`.

    Parameters
    ----------
    model : CyclicModel
        With ``sector_gyroscopic`` and ``omega_rotation`` > 0.
    deviations : array_like, shape (B, N)
        Blade frequency deviations (fractions).
    engine_orders : array_like of int, shape (E,)
        Engine orders; the sign is the travelling direction (blade j forced by
        ``exp(i 2 pi e j / N)``).
    blade_vectors : bool
        Also return right and left vectors at the mistuned blade DOFs.

    Returns
    -------
    ModalSystem
        ``variable = "w"``; 2 N n poles; ``band_modes`` the targeted family's N
        positive-frequency poles.
    """
    d, _ = as_deviations(deviations, model.n_blades)
    eos, _ = as_engine_orders(engine_orders)
    nb, n = model.n_blades, model.n_sector_dofs
    n_dof = nb * n
    force = model._force(eos)
    resp = (np.arange(nb)[:, None] * n + model.response_dofs[None, :]).ravel()
    blade = (np.arange(nb)[:, None] * n + model.blade_dofs[None, :]).ravel()
    fam = slice(n_dof + model.family * nb, n_dof + (model.family + 1) * nb)
    parts = []
    for i in range(0, len(d), EIG_CHUNK):
        di = d[i : i + EIG_CHUNK]
        k, m = model.matrices(di)
        g = assembled_gyroscopic(model, di)
        parts.append(
            state_space_modal_system(
                k,
                m,
                g,
                model.omega_rotation,
                model.loss_factor,
                force,
                resp,
                band_modes=fam,
                n_response=model.n_response,
                blade_index=blade if blade_vectors else None,
            )
        )
    return ModalSystem.concatenate(parts)


def evaluate(ms: ModalSystem, frequencies) -> np.ndarray:
    """Responses from the pole sum at given frequencies.

    Parameters
    ----------
    ms : ModalSystem
    frequencies : array_like, shape (F,)
        Frequencies ``w`` (the model's unit).

    Returns
    -------
    ndarray, shape (B, F, R, E), complex
        ``x_r(z) = sum_m response[b, r, m] modal_force[b, m, e] / (poles[b, m] - z)``.
    """
    z = ms.to_variable(np.asarray(frequencies, dtype=float))
    h = 1.0 / (ms.poles[:, None, :] - z[None, :, None])  # (B, F, m)
    return np.einsum("brm,bfm,bme->bfre", ms.response, h, ms.modal_force, optimize=True)


def sector_frequencies(model, nodal_diameter: int, omega_rotation: float | None = None):
    """Undamped tuned frequencies of one travelling nodal diameter in the rotating frame.

    Parameters
    ----------
    model : CyclicModel
    nodal_diameter : int
        Signed: ``n`` is the wave ``exp(i 2 pi n j / N)`` that engine order ``e = n``
        excites; ``-n`` travels the other way.
    omega_rotation : float, optional
        Rotation speed (rad/s); default the model's. The Coriolis term and, when the
        model has speed terms, the stiffness ``K(Omega)`` are evaluated at it.

    Returns
    -------
    ndarray, shape (n_sector_dofs,)
        Positive frequencies (rad/s), ascending: one per mode family.
    """
    omega = model.omega_rotation if omega_rotation is None else float(omega_rotation)
    kn = sector_stiffness_at_speed(model, nodal_diameter, omega)
    n = model.n_sector_dofs
    g0 = np.zeros((n, n)) if model.sector_gyroscopic is None else model.sector_gyroscopic
    # the sector mass at this wave (M0 + M1 e^{i theta} + c.c.: FE sectors couple masses)
    linv = np.linalg.inv(np.linalg.cholesky(model.sector_mass_at(nodal_diameter)))
    kt = linv @ kn @ linv.conj().T
    gt = linv @ g0 @ linv.conj().T
    c = np.sqrt(np.trace(kt).real / n)
    a = np.zeros((2 * n, 2 * n), dtype=complex)
    a[:n, n:] = c * np.eye(n)
    a[n:, :n] = kt / c
    a[n:, n:] = 1j * omega * gt
    w = np.linalg.eigvals(a)
    return np.sort(w.real[w.real > 0])


def campbell_table(model, speeds) -> list[dict]:
    """Tuned backward / forward frequencies of every nodal diameter and family.

    Parameters
    ----------
    model : CyclicModel
        With ``sector_gyroscopic``.
    speeds : array_like, shape (S,)
        Rotation speeds, rad/s.

    Returns
    -------
    list of dict
        One row per (speed, nodal diameter, family): ``omega_rotation``,
        ``nodal_diameter``, ``family``, ``backward``, ``forward`` (rad/s) and
        ``split_percent``.
    """
    rows = []
    for omega in np.asarray(speeds, dtype=float):
        for nd in range(model.n_blades // 2 + 1):
            back = sector_frequencies(model, nd, omega)
            fwd = sector_frequencies(model, -nd, omega)
            for fam, (b, f) in enumerate(zip(back, fwd)):
                rows.append(
                    {
                        "omega_rotation": float(omega),
                        "nodal_diameter": nd,
                        "family": fam,
                        "backward": float(b),
                        "forward": float(f),
                        "split_percent": float(200.0 * abs(b - f) / (b + f)),
                    }
                )
    return rows


def excited_wave(engine_order: int, n_blades: int) -> tuple[int, int, str]:
    """The travelling wave an engine order excites.

    Parameters
    ----------
    engine_order : int
        Signed (blade j forced by ``exp(i 2 pi e j / N)``).
    n_blades : int

    Returns
    -------
    wave : int
        The signed wave index ``+n`` (backward, as :func:`sector_frequencies`) or ``-n``
        (forward).
    nodal_diameter : int
        ``n`` in ``0..N/2``: ``e mod N`` folded.
    branch : {"backward", "forward", "standing"}
        ``"standing"`` for nodal diameter 0 and N/2 (no travelling pair).
    """
    r = int(engine_order) % n_blades
    nd = min(r, n_blades - r)
    if nd == 0 or 2 * nd == n_blades:
        return nd, nd, "standing"
    return (nd, nd, "backward") if r == nd else (-nd, nd, "forward")


def _branch_roots(model, wave, family, slope, speeds, table):
    """Speeds in ``speeds`` where family ``family`` of wave ``wave`` meets ``slope * Omega``."""
    h = table[:, family] - slope * speeds
    roots = [float(speeds[i]) for i in np.flatnonzero(h == 0.0)]

    def gap(omega):
        return sector_frequencies(model, wave, omega)[family] - slope * omega

    for i in np.flatnonzero(h[:-1] * h[1:] < 0):
        roots.append(float(scipy.optimize.brentq(gap, speeds[i], speeds[i + 1], xtol=1e-13)))
    return sorted(roots)


def campbell_crossings(model, speeds, engine_orders) -> list[dict]:
    """Every crossing of an engine-order line with a tuned branch of the same diameter.

    The engine-order line of ``e`` is ``w = |e| Omega`` (rotating frame). It meets the
    families of nodal diameter ``n = e mod N`` (folded to ``0..N/2``) on the backward
    (wave ``+n``) and on the forward (wave ``-n``) branch; ``excited`` says which of the
    two the engine order forces (:func:`excited_wave`): a positive ``e <= N/2`` forces
    the backward wave, its aliases above N/2 the forward one. Sign changes of
    ``w_branch(Omega) - |e| Omega`` on the speed grid are refined by Brent's method on
    the exact tuned frequencies (to 1e-13 rad/s); a branch that touches the line
    without crossing it between two grid speeds is missed.

    Parameters
    ----------
    model : CyclicModel
        With ``sector_gyroscopic``.
    speeds : array_like, shape (S,)
        Ascending rotation speeds spanning the range, rad/s (S >= 2).
    engine_orders : sequence of int
        Engine orders (0 is skipped: its line is w = 0).

    Returns
    -------
    list of dict
        One row per crossing, by engine order then speed: ``speed`` (rad/s),
        ``engine_order``, ``nodal_diameter``, ``family``, ``branch``
        (``"backward"``, ``"forward"`` or ``"standing"``), ``frequency`` (rad/s, the
        rotating frame: ``|e| * speed``) and ``excited`` (bool).
    """
    speeds = np.asarray(speeds, dtype=float)
    nb = model.n_blades
    tables = {}
    rows = []
    for e in engine_orders:
        if int(e) == 0:
            continue
        wave, nd, branch = excited_wave(e, nb)
        waves = [(wave, branch)] if branch == "standing" else [(nd, "backward"), (-nd, "forward")]
        for w_index, name in waves:
            if w_index not in tables:
                tables[w_index] = np.array([sector_frequencies(model, w_index, o) for o in speeds])
            table = tables[w_index]
            for fam in range(table.shape[1]):
                for omega in _branch_roots(model, w_index, fam, abs(int(e)), speeds, table):
                    rows.append(
                        {
                            "speed": omega,
                            "engine_order": int(e),
                            "nodal_diameter": nd,
                            "family": fam,
                            "branch": name,
                            "frequency": abs(int(e)) * omega,
                            "excited": name in ("standing", branch),
                        }
                    )
    rows.sort(key=lambda r: (r["engine_order"], r["speed"]))
    return rows
