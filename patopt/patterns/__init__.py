"""Intentional-mistuning pattern families and optimal quantisation to k blade types."""

from patopt.patterns.families import (
    FAMILIES,
    Alternate,
    Arrangement,
    Damaged,
    Explicit,
    Harmonic,
    Linear,
    NPeriodic,
    Parameter,
    Pattern,
    PseudoHarmonic,
    PseudoLinear,
    Random,
    make_pattern,
)
from patopt.patterns.quantize import count_blade_types, quantize

__all__ = [
    "FAMILIES",
    "Alternate",
    "Arrangement",
    "Damaged",
    "Explicit",
    "Harmonic",
    "Linear",
    "NPeriodic",
    "Parameter",
    "Pattern",
    "PseudoHarmonic",
    "PseudoLinear",
    "Random",
    "count_blade_types",
    "make_pattern",
    "quantize",
]
