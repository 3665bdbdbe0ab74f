"""Design objectives that do not need a forced response: blade types, tolerance range."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from objectives.base import Objective, Score
from patopt.patterns import count_blade_types

__all__ = ["BladeTypes", "ToleranceRange"]


@dataclass(frozen=True)
class BladeTypes(Objective):
    """Number of distinct blade types at a manufacturing resolution (default 1e-4)."""

    resolution: float = 1e-4
    name: str = "blade_types"

    def evaluate(self, model, deviations, engine_orders, band=None):
        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        v = np.array([count_blade_types(row, self.resolution) for row in d], dtype=float)
        return Score(v, None, {self.name: v})


@dataclass(frozen=True)
class ToleranceRange(Objective):
    """``max - min`` deviation of the pattern (wider is cheaper to make)."""

    name: str = "tolerance_range"

    def evaluate(self, model, deviations, engine_orders, band=None):
        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        v = d.max(axis=1) - d.min(axis=1)
        return Score(v, None, {self.name: v})
