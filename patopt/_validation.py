"""Small input checks shared by the models and the engine.

Every check raises :class:`ValueError` with a message that names the field, the
offending value and what is allowed, so that bad input fails before any long
computation starts.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np

__all__ = [
    "check_positive",
    "check_int",
    "check_choice",
    "as_deviations",
    "as_engine_orders",
]


def check_positive(name: str, value, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, or raise if it is not a finite positive number."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {bound}, got {value!r}")
    return value


def check_int(name: str, value, *, minimum: int | None = None) -> int:
    """Return ``value`` as an int, or raise if it is not an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return value


def check_choice(name: str, value, choices) -> str:
    """Return ``value`` if it is one of ``choices``, else raise naming them."""
    if value not in choices:
        allowed = ", ".join(repr(c) for c in choices)
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def as_deviations(deviations, n_blades: int) -> tuple[np.ndarray, bool]:
    """Validate blade frequency deviations.

    Parameters
    ----------
    deviations : array_like, shape (N,) or (B, N)
        Blade-alone natural-frequency deviations as fractions (0.02 is +2 %).
    n_blades : int
        Number of blades N the model has.

    Returns
    -------
    d : ndarray, shape (B, N)
        The deviations as a float64 batch.
    single : bool
        True when the input was one pattern of shape (N,).
    """
    try:
        d = np.asarray(deviations, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"deviations must be numbers, got {deviations!r}") from exc
    single = d.ndim == 1
    if single:
        d = d[None, :]
    if d.ndim != 2:
        raise ValueError(
            f"deviations must have shape (N,) or (B, N) with N = {n_blades}, got shape {d.shape}"
        )
    if d.shape[1] != n_blades:
        raise ValueError(
            f"deviations must have {n_blades} values per pattern (one per blade), got {d.shape[1]}"
        )
    if d.shape[0] == 0:
        raise ValueError("deviations must hold at least one pattern, got none")
    if not np.all(np.isfinite(d)):
        bad = np.argwhere(~np.isfinite(d))[0]
        raise ValueError(
            f"deviations must be finite, got {d[tuple(bad)]} at pattern {bad[0]}, blade {bad[1]}"
        )
    if np.any(d <= -1.0):
        bad = np.argwhere(d <= -1.0)[0]
        raise ValueError(
            f"deviations must be > -1 (a blade frequency cannot be zero or negative), "
            f"got {d[tuple(bad)]} at pattern {bad[0]}, blade {bad[1]}"
        )
    return d, single


def as_engine_orders(engine_order) -> tuple[np.ndarray, bool]:
    """Validate engine orders: an int or a non-empty sequence of ints.

    Returns
    -------
    orders : ndarray of int, shape (n_eo,)
    single : bool
        True when a single int was given.
    """
    if isinstance(engine_order, (Integral, np.integer)) and not isinstance(engine_order, bool):
        return np.array([int(engine_order)]), True
    try:
        orders = list(engine_order)
    except TypeError:
        raise ValueError(
            f"engine_order must be an integer or a list of integers, got {engine_order!r}"
        ) from None
    if not orders:
        raise ValueError("engine_order must hold at least one engine order, got an empty list")
    for e in orders:
        if isinstance(e, bool) or not isinstance(e, (Integral, np.integer)):
            raise ValueError(f"engine_order values must be integers, got {e!r}")
    return np.array([int(e) for e in orders]), False
