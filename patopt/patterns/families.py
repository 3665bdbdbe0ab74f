"""Intentional-mistuning pattern families (thesis 6.5).

Each family is a frozen dataclass: its fields are the named parameters, ``SPACE``
gives their default search ranges, :meth:`Pattern.deviations` returns the blade
deviations for N slots (slot order, fractions), :meth:`Pattern.blade_types` counts the
distinct blade types, and ``DESCRIPTION`` says what it is in one line.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from patopt.patterns.quantize import count_blade_types, quantize

__all__ = [
    "Parameter",
    "Pattern",
    "Random",
    "Alternate",
    "Harmonic",
    "Linear",
    "NPeriodic",
    "Damaged",
    "Explicit",
    "Arrangement",
    "PseudoHarmonic",
    "PseudoLinear",
    "FAMILIES",
    "make_pattern",
]


@dataclass(frozen=True)
class Parameter:
    """A searchable parameter: ``kind`` "float" (``low``..``high``), "int" or "choice"."""

    low: float | None = None
    high: float | None = None
    kind: str = "float"
    choices: tuple = ()
    log: bool = False
    description: str = ""


@dataclass(frozen=True, kw_only=True)
class Pattern:
    """Base class of the pattern families."""

    FAMILY: ClassVar[str] = ""
    DESCRIPTION: ClassVar[str] = ""
    SPACE: ClassVar[dict] = {}

    def deviations(self, n_blades: int) -> np.ndarray:
        """Blade frequency deviations, shape (N,), slot order, as fractions."""
        raise NotImplementedError

    def blade_types(self, n_blades: int, resolution: float = 1e-4) -> int:
        """Distinct blade types at a manufacturing ``resolution`` (fraction)."""
        return count_blade_types(self.deviations(n_blades), resolution)

    def params(self) -> dict:
        """The parameter values as a plain dict."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def describe(self) -> str:
        """One line: the family, its description and the parameter values."""
        vals = ", ".join(f"{k}={_fmt(v)}" for k, v in self.params().items())
        return f"{self.FAMILY}({vals}): {self.DESCRIPTION}"


def _fmt(v):
    return f"{v:g}" if isinstance(v, float) else repr(v)


def _amp(name="amplitude", high=0.4):
    return Parameter(0.005, high, "float", description=f"{name}, fraction (±)")


@dataclass(frozen=True, kw_only=True)
class Random(Pattern):
    """Uniform random deviations U(-A, A) from a seed (scatter-controlling strategy)."""

    FAMILY: ClassVar[str] = "random"
    DESCRIPTION: ClassVar[str] = "independent uniform deviations in ±amplitude (scatter control)"
    SPACE: ClassVar[dict] = {"amplitude": _amp(), "seed": Parameter(0, 10**6, "int")}
    amplitude: float = 0.01
    seed: int = 0

    def deviations(self, n_blades):
        rng = np.random.default_rng(np.random.SeedSequence(self.seed))
        return rng.uniform(-self.amplitude, self.amplitude, n_blades)


@dataclass(frozen=True, kw_only=True)
class Alternate(Pattern):
    """High/low blades alternating: ``+high`` on even slots, ``-low`` on odd slots.

    For odd N the pattern cannot close: the last slot (even) sits next to slot 0 (even),
    so two high blades are neighbours there.
    """

    FAMILY: ClassVar[str] = "alternate"
    DESCRIPTION: ClassVar[str] = (
        "+high on even slots, -low on odd (odd N: two highs meet at the wrap)"
    )
    SPACE: ClassVar[dict] = {"high": _amp("high"), "low": _amp("low")}
    high: float = 0.05
    low: float | None = None

    def deviations(self, n_blades):
        low = self.high if self.low is None else self.low
        j = np.arange(n_blades)
        return np.where(j % 2 == 0, self.high, -low)


@dataclass(frozen=True, kw_only=True)
class Harmonic(Pattern):
    """``d_j = A sin(2 pi n j / N + phase)``."""

    FAMILY: ClassVar[str] = "harmonic"
    DESCRIPTION: ClassVar[str] = "A sin(2 pi n j / N + phase), harmonic number n"
    SPACE: ClassVar[dict] = {
        "amplitude": _amp(),
        "harmonic": Parameter(1, 13, "int"),
        "phase": Parameter(0.0, 2 * np.pi, "float"),
    }
    amplitude: float = 0.05
    harmonic: int = 1
    phase: float = 0.0

    def deviations(self, n_blades):
        j = np.arange(n_blades)
        return self.amplitude * np.sin(2 * np.pi * self.harmonic * j / n_blades + self.phase)


@dataclass(frozen=True, kw_only=True)
class Linear(Pattern):
    """Rising linearly from -A (slot 0) to +A (slot N-1); a jump at the wrap."""

    FAMILY: ClassVar[str] = "linear"
    DESCRIPTION: ClassVar[str] = "rising linearly from -amplitude to +amplitude across the slots"
    SPACE: ClassVar[dict] = {"amplitude": _amp()}
    amplitude: float = 0.4

    def deviations(self, n_blades):
        return np.linspace(-self.amplitude, self.amplitude, n_blades)


@dataclass(frozen=True, kw_only=True)
class NPeriodic(Pattern):
    """A block of ``period`` blades repeated around the disc (packeted mistuning).

    The block rises linearly from -A to +A (or is the user's ``block``); when N is not a
    multiple of the period the last packet is cut short.
    """

    FAMILY: ClassVar[str] = "n_periodic"
    DESCRIPTION: ClassVar[str] = "a block of `period` blades (-A..+A ramp) repeated around the disc"
    SPACE: ClassVar[dict] = {"amplitude": _amp(), "period": Parameter(2, 13, "int")}
    amplitude: float = 0.05
    period: int = 2
    block: tuple | None = None

    def deviations(self, n_blades):
        if self.block is not None:
            block = np.asarray(self.block, dtype=float)
        else:
            block = np.linspace(-self.amplitude, self.amplitude, self.period)
        return np.resize(block, n_blades)


@dataclass(frozen=True, kw_only=True)
class Damaged(Pattern):
    """``m`` blades at a large deviation on a random ±base pattern (thesis 6.5.1.4)."""

    FAMILY: ClassVar[str] = "damaged"
    DESCRIPTION: ClassVar[str] = "m blades at a large deviation on a seeded random ±base pattern"
    SPACE: ClassVar[dict] = {
        "deviation": Parameter(0.15, 0.4, "float"),
        "n_damaged": Parameter(1, 3, "int"),
        "first_position": Parameter(0, 25, "int"),
    }
    deviation: float = 0.15
    n_damaged: int = 1
    base: float = 0.05
    seed: int = 0
    positions: tuple | None = None
    first_position: int = 0

    def deviations(self, n_blades):
        d = Random(amplitude=self.base, seed=self.seed).deviations(n_blades)
        if self.positions is not None:
            pos = np.asarray(self.positions, dtype=int)
        else:  # evenly spread from the first position
            step = n_blades / self.n_damaged
            pos = (self.first_position + np.round(np.arange(self.n_damaged) * step)).astype(int)
        d[pos % n_blades] = self.deviation
        return d


@dataclass(frozen=True, kw_only=True)
class Explicit(Pattern):
    """A user's pattern, given as a list of N deviations."""

    FAMILY: ClassVar[str] = "explicit"
    DESCRIPTION: ClassVar[str] = "a user's list of deviations, slot order"
    SPACE: ClassVar[dict] = {}
    values: tuple = ()

    def deviations(self, n_blades):
        d = np.asarray(self.values, dtype=float)
        if d.shape != (n_blades,):
            raise ValueError(f"values must hold {n_blades} deviations, got {d.size}")
        return d


@dataclass(frozen=True, kw_only=True)
class Arrangement(Pattern):
    """A given blade set placed in a given order: slot j holds blade ``order[j]``."""

    FAMILY: ClassVar[str] = "arrangement"
    DESCRIPTION: ClassVar[str] = "a given set of blades in a given slot order"
    SPACE: ClassVar[dict] = {}
    blades: tuple = ()
    order: tuple | None = None

    def deviations(self, n_blades):
        b = np.asarray(self.blades, dtype=float)
        if b.shape != (n_blades,):
            raise ValueError(f"blades must hold {n_blades} deviations, got {b.size}")
        order = np.arange(n_blades) if self.order is None else np.asarray(self.order, dtype=int)
        if sorted(order.tolist()) != list(range(n_blades)):
            raise ValueError(f"order must be a permutation of 0..{n_blades - 1}")
        return b[order]


@dataclass(frozen=True, kw_only=True)
class _Quantised:
    """Mixin: the parent family's pattern quantised optimally to ``levels`` blade types."""

    levels: int = 3
    error: str = "l2"

    def deviations(self, n_blades):
        return quantize(super().deviations(n_blades), self.levels, self.error)


@dataclass(frozen=True, kw_only=True)
class PseudoHarmonic(_Quantised, Harmonic):
    """The harmonic pattern quantised optimally to k blade types."""

    FAMILY: ClassVar[str] = "pseudo_harmonic"
    DESCRIPTION: ClassVar[str] = "harmonic pattern quantised optimally to k blade types"
    SPACE: ClassVar[dict] = {**Harmonic.SPACE, "levels": Parameter(1, 8, "int")}


@dataclass(frozen=True, kw_only=True)
class PseudoLinear(_Quantised, Linear):
    """The linear pattern quantised optimally to k blade types."""

    FAMILY: ClassVar[str] = "pseudo_linear"
    DESCRIPTION: ClassVar[str] = "linear pattern quantised optimally to k blade types"
    SPACE: ClassVar[dict] = {**Linear.SPACE, "levels": Parameter(1, 8, "int")}


FAMILIES = {
    cls.FAMILY: cls
    for cls in (
        Random,
        Alternate,
        Harmonic,
        Linear,
        NPeriodic,
        Damaged,
        Explicit,
        Arrangement,
        PseudoHarmonic,
        PseudoLinear,
    )
}


def make_pattern(family: str, **params) -> Pattern:
    """Build a pattern of a named family.

    Parameters
    ----------
    family : str
        A key of :data:`FAMILIES` (``"harmonic"``, ``"pseudo_linear"``, ...).
    **params
        The family's parameters (see its class).

    Returns
    -------
    Pattern

    Raises
    ------
    ValueError
        An unknown family or parameter, or ``levels < 1``.
    """
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    cls = FAMILIES[family]
    names = {f.name for f in fields(cls)}
    for key in params:
        if key not in names:
            raise ValueError(
                f"{key}: not a parameter of family {family!r}; allowed: {', '.join(sorted(names))}"
            )
    if "levels" in params and (
        not isinstance(params["levels"], (int, np.integer)) or params["levels"] < 1
    ):
        raise ValueError(
            f"levels (k blade types) must be an integer >= 1, got {params['levels']!r}"
        )
    for key in ("values", "blades", "order", "positions", "block"):
        if key in params and params[key] is not None:
            params[key] = tuple(params[key])
    return cls(**params)
