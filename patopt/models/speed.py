r"""Speed-dependent sector stiffness: centrifugal (geometric) stiffening and spin softening.

A rotating sector's stiffness depends on the rotation speed ``Omega`` (rad/s)::

    K(Omega) = K_e + Omega^2 (K_g - K_s)

with the elastic stiffness ``K_e`` (``sector_stiffness``), the geometric (stress)
stiffness per unit speed squared ``K_g`` (``sector_geometric_stiffness``: the
centrifugal prestress, from a prestressed FE solve at speed ``Omega_ref`` divided by
``Omega_ref^2``) and the spin-softening stiffness per unit speed squared ``K_s``
(``sector_spin_softening``: the mass matrix restricted to the motion in the plane of
rotation). Both are symmetric ``(n, n)`` matrices in the numbering of
``sector_stiffness``: for an FE sector with ``low_dofs``/``high_dofs`` the full sector
matrices, folded like the others (their cross-sector blocks enter ``sector_coupling``);
otherwise the own-sector block only (the coupling does not stiffen).

A :class:`~patopt.models.CyclicModel` with either matrix is the disc *at its speed*
``omega_rotation``: ``sector_stiffness`` and ``sector_coupling`` hold ``K(Omega)``
after construction, so every solver (fixed speed, reduced models, sequencing) uses it;
the elastic parts are kept in ``_speed_terms`` so that
``dataclasses.replace(model, omega_rotation=w)`` (:func:`at_speed`) rebuilds
``K(w)`` from them, not from ``K(Omega)``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse

from patopt.engine.checks import MAX_MAGNITUDE, check_magnitude

__all__ = ["apply_speed_stiffness", "at_speed", "sector_stiffness_at_speed", "fold_sector"]

SPEED_FIELDS = ("sector_geometric_stiffness", "sector_spin_softening")


def fold_sector(a: np.ndarray, low, high) -> tuple[np.ndarray, np.ndarray]:
    """Own-sector and coupling blocks of a full sector matrix with paired boundaries.

    The high-side DOFs of sector j are the low-side DOFs of sector j+1 (as
    :meth:`CyclicModel.from_sector`): returns ``(A0, A1)`` on the kept DOFs.
    """
    low, high = np.asarray(low, dtype=int), np.asarray(high, dtype=int)
    keep = np.setdiff1d(np.arange(a.shape[0]), high)
    pos = np.searchsorted(keep, low)
    a0 = a[np.ix_(keep, keep)].copy()
    a0[np.ix_(pos, pos)] += a[np.ix_(high, high)]
    a1 = np.zeros_like(a0)
    a1[:, pos] += a[np.ix_(keep, high)]
    return a0, a1


def _matrix(name: str, value, n: int) -> np.ndarray:
    if scipy.sparse.issparse(value):  # an FE file (.mtx, .npz): after the memory guard
        value = value.toarray()
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a square matrix of numbers") from exc
    if a.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}) like sector_stiffness, got {a.shape}")
    if not np.all(np.isfinite(a)) or (a.size and np.abs(a).max() > MAX_MAGNITUDE):
        raise ValueError(f"{name} must hold finite numbers of magnitude <= {MAX_MAGNITUDE:g}")
    scale = max(np.abs(a).max(), 1e-300)
    if np.abs(a - a.T).max() > 1e-10 * scale:
        raise ValueError(f"{name} must be symmetric")
    return a


def _speed_terms(model) -> dict:
    """The elastic and per-speed-squared stiffness blocks of a newly given model."""
    ke = model.sector_stiffness
    ke = ke.toarray() if scipy.sparse.issparse(ke) else np.array(ke, dtype=float)
    if ke.ndim != 2 or ke.shape[0] != ke.shape[1]:
        raise ValueError(f"sector_stiffness must be a square matrix, got shape {ke.shape}")
    n = ke.shape[0]
    d = np.zeros((n, n))
    for name, sign in zip(SPEED_FIELDS, (1.0, -1.0)):
        value = getattr(model, name)
        if value is not None:
            d += sign * _matrix(name, value, n)
    full = model.low_dofs is not None and model.high_dofs is not None
    if full:
        try:
            ke0, ke1 = fold_sector(ke, model.low_dofs, model.high_dofs)
            d0, d1 = fold_sector(d, model.low_dofs, model.high_dofs)
        except (IndexError, ValueError, TypeError):
            raise ValueError(
                f"low_dofs and high_dofs must be paired sector DOF indices in 0..{n - 1}, got "
                f"{model.low_dofs!r} and {model.high_dofs!r}"
            ) from None
    else:
        if model.sector_coupling is None:
            raise ValueError(
                "sector_coupling missing: give K1 (sector j to j+1) or the full sector "
                "matrices with low_dofs and high_dofs"
            )
        ke0, ke1 = ke, np.array(model.sector_coupling, dtype=float)
        d0, d1 = d, np.zeros_like(d)
    return {
        "stiffness": ke0,
        "coupling": ke1,
        "speed": d0,
        "speed_coupling": d1,
        "full": (ke, d) if full else None,
        "given": tuple(getattr(model, name) for name in SPEED_FIELDS),
        "blade_stiffness_given": model.blade_stiffness_matrix is not None,
    }


def apply_speed_stiffness(model) -> None:
    """Put ``K(omega_rotation)`` into the model's stiffness fields (a CyclicModel hook).

    Called first in ``CyclicModel.__post_init__``. Without speed terms it does nothing.
    """
    terms = model._speed_terms
    if terms is None:
        if all(getattr(model, name) is None for name in SPEED_FIELDS):
            return
        terms = _speed_terms(model)
    elif any(getattr(model, n) is not g for n, g in zip(SPEED_FIELDS, terms["given"])):
        raise ValueError(
            "sector_geometric_stiffness, sector_spin_softening: build a new model to change "
            "them (dataclasses.replace keeps the elastic stiffness of the first one)"
        )
    s = object.__setattr__
    omega = check_magnitude("omega_rotation", model.omega_rotation, allow_zero=True)
    s(model, "_speed_terms", terms)
    if model.low_dofs is not None and terms["full"] is not None:
        ke, d = terms["full"]
        s(model, "sector_stiffness", ke + omega**2 * d)  # folded by the model next
        return
    s(model, "sector_stiffness", terms["stiffness"] + omega**2 * terms["speed"])
    s(model, "sector_coupling", terms["coupling"] + omega**2 * terms["speed_coupling"])
    if not terms["blade_stiffness_given"]:
        s(model, "blade_stiffness_matrix", None)  # the default blade block, at this speed


def sector_stiffness_at_speed(model, nodal_diameter: int, omega_rotation: float) -> np.ndarray:
    """Complex Hermitian sector stiffness of one wave at speed ``omega_rotation`` (rad/s).

    ``K_e(n) + Omega^2 (K_g(n) - K_s(n))``; the model's own ``sector_stiffness_at`` when
    it has no speed terms (then the stiffness does not depend on speed).
    """
    terms = getattr(model, "_speed_terms", None)
    if terms is None:
        return model.sector_stiffness_at(nodal_diameter)
    theta = 2.0 * np.pi * nodal_diameter / model.n_blades
    ph = np.exp(1j * theta)
    k0 = terms["stiffness"] + omega_rotation**2 * terms["speed"]
    k1 = terms["coupling"] + omega_rotation**2 * terms["speed_coupling"]
    return k0 + k1 * ph + k1.T * np.conj(ph)


def at_speed(model, omega_rotation: float):
    """The same model at another rotation speed (rad/s): Coriolis and ``K(Omega)``."""
    return dataclasses.replace(model, omega_rotation=float(omega_rotation))
