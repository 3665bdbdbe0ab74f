"""Small input checks shared by the models and the engine.

Every check raises :class:`ValueError` with a message that names the field, the
offending value and what is allowed, so that bad input fails before any long
computation starts.
"""

from __future__ import annotations

import math
import os
from numbers import Integral, Real

import numpy as np

__all__ = [
    "MAX_DEVIATION",
    "MAX_MAGNITUDE",
    "MAX_LOSS_FACTOR",
    "check_positive",
    "check_magnitude",
    "check_memory",
    "machine_memory",
    "check_int",
    "check_choice",
    "as_deviations",
    "as_engine_orders",
    "reduced_engine_orders",
    "check_finite_result",
]


#: Largest blade frequency deviation accepted (a blade 11 times the tuned frequency);
#: beyond it the mistuned mass or stiffness underflows or overflows in double precision.
MAX_DEVIATION = 10.0
#: Largest magnitude of a mass, stiffness or frequency (their squares and products must
#: stay far from the limits of double precision).
MAX_MAGNITUDE = 1e30
#: Largest structural loss factor accepted (eta = 1 is already an extreme damper).
MAX_LOSS_FACTOR = 1.0
#: Smallest structural loss factor accepted: the half-power width eta * w^2 must stay
#: far above the rounding of w^2 for the peak search.
MIN_LOSS_FACTOR = 1e-8


def check_positive(
    name: str, value, *, allow_zero: bool = False, maximum: float | None = None
) -> float:
    """Return ``value`` as a float, or raise if it is not a finite positive number.

    With ``maximum``, the value must also be ``<= maximum``.
    """
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {bound}, got {value!r}")
    if maximum is not None and value > maximum:
        low = "[0" if allow_zero else "(0"
        raise ValueError(f"{name} must be in {low}, {maximum:g}], got {value!r}")
    return value


def check_loss_factor(value) -> float:
    """A structural loss factor in [MIN_LOSS_FACTOR, MAX_LOSS_FACTOR]."""
    eta = check_positive("loss_factor", value)
    if not MIN_LOSS_FACTOR <= eta <= MAX_LOSS_FACTOR:
        raise ValueError(
            f"loss_factor must be in [{MIN_LOSS_FACTOR:g}, {MAX_LOSS_FACTOR:g}] (a structural "
            f"loss factor; 0.003 is typical), got {eta!r}"
        )
    return eta


def check_magnitude(name: str, value, *, allow_zero: bool = False) -> float:
    """A finite positive number within ``[1/MAX_MAGNITUDE, MAX_MAGNITUDE]`` (or 0)."""
    v = check_positive(name, value, allow_zero=allow_zero)
    if v == 0:
        return v
    if not (1.0 / MAX_MAGNITUDE <= v <= MAX_MAGNITUDE):
        zero = "0 or " if allow_zero else ""
        raise ValueError(
            f"{name} must be {zero}in [{1 / MAX_MAGNITUDE:g}, {MAX_MAGNITUDE:g}] (rescale "
            f"the units), got {v!r}"
        )
    return v


def machine_memory() -> int | None:
    """Physical memory of this machine in bytes (None if the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return None


def _gib(nbytes) -> str:
    g = nbytes / 2**30
    return f"{g:,.0f} GiB" if g >= 10 else f"{g:.2g} GiB"


def check_memory(name: str, nbytes: int, what: str) -> None:
    """Raise if ``nbytes`` (an up-front estimate) exceeds this machine's memory.

    Parameters
    ----------
    name : str
        The input to blame (``n_blades``, ``[mc] n_samples``).
    nbytes : int
        Estimated bytes (a Python int: no overflow).
    what : str
        What needs the memory, for the message.
    """
    total = machine_memory()
    if total is not None and nbytes > total:
        raise ValueError(
            f"{name} too large for this machine: {what} needs about {_gib(nbytes)} of memory, "
            f"this machine has {_gib(total)}"
        )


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


def as_deviations(deviations, n_blades: int, modes: int = 1) -> tuple[np.ndarray, bool]:
    """Validate blade frequency deviations.

    Parameters
    ----------
    deviations : array_like, shape (N,) or (B, N); or (N, m) or (B, N, m)
        Blade-alone natural-frequency deviations as fractions (0.02 is +2 %); with a
        last axis of ``m = modes`` values, one per blade mode (only for a model that
        mistunes its blade modes one by one, ``modes > 1``).
    n_blades : int
        Number of blades N the model has.
    modes : int
        Blade modes the model mistunes one by one (its ``deviation_modes``; 1 for every
        other model).

    Returns
    -------
    d : ndarray, shape (B, N) or (B, N, m)
        The deviations as a float64 batch.
    single : bool
        True when the input was one pattern of shape (N,) or (N, m).
    """
    try:
        d = np.asarray(deviations, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"deviations must be numbers, got {deviations!r}") from exc
    per_mode = modes > 1 and d.ndim >= 2 and d.shape[-1] == modes and d.shape[-2] == n_blades
    per_mode = per_mode and not (d.ndim == 2 and d.shape[1] == n_blades == modes)
    single = d.ndim == (2 if per_mode else 1)
    if single:
        d = d[None]
    if d.ndim != (3 if per_mode else 2):
        shapes = "(N,) or (B, N)" + (f", (N, {modes}) or (B, N, {modes})" if modes > 1 else "")
        raise ValueError(
            f"deviations must have shape {shapes} with N = {n_blades}, got shape {d.shape}"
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
    if np.any(d > MAX_DEVIATION):
        bad = np.argwhere(d > MAX_DEVIATION)[0]
        raise ValueError(
            f"deviations must be in (-1, {MAX_DEVIATION:g}] (fractions: 0.02 is +2 %), "
            f"got {d[tuple(bad)]} at pattern {bad[0]}, blade {bad[1]}"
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
        return _int_array([int(engine_order)]), True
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
    return _int_array([int(e) for e in orders]), False


def _int_array(values: list) -> np.ndarray:
    """Integers as int64, or as Python ints (object array) when one does not fit: the
    user's engine orders are kept exactly as labels, however large."""
    if all(-(2**63) <= v < 2**63 for v in values):
        return np.array(values, dtype=np.int64)
    return np.array(values, dtype=object)


def reduced_engine_orders(engine_orders, n_blades: int) -> np.ndarray:
    """Engine orders modulo N, computed exactly with Python ints, as int64 in 0..N-1.

    Engine order e and e mod N excite the same travelling wave ``exp(i 2 pi e j / N)``;
    reducing first keeps ``e * j`` from overflowing int64 and from losing the phase in
    floating point (at e = 1e15 it would be off by a fraction of a radian).
    """
    return np.array([int(e) % int(n_blades) for e in np.ravel(engine_orders)], dtype=np.int64)


def check_finite_result(what: str, values, names=None) -> None:
    """Raise naming the first pattern whose result is NaN or infinite.

    Parameters
    ----------
    what : str
        What the values are (``amplification``).
    values : array_like, shape (B, ...)
        One row per pattern.
    names : sequence of str, optional
        Pattern names for the message.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim == 0:
        v = v[None]
    bad = ~np.isfinite(v.reshape(len(v), -1)).all(axis=1)
    if bad.any():
        b = int(np.argmax(bad))
        label = f" ({names[b]!r})" if names is not None else ""
        raise ValueError(
            f"deviations: pattern {b}{label} gives a non-finite {what} (NaN or inf); its "
            "deviations are outside what the model can represent"
        )
