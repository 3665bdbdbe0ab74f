"""Combinations of objectives."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from objectives.base import Objective, Score

__all__ = ["Composite"]


@dataclass(frozen=True, init=False)
class Composite(Objective):
    """Weighted sum (``mode="sum"``) or max (``"max"``) of component objectives.

    Parameters
    ----------
    components : sequence of (Objective, weight)
    mode : {"sum", "max"}
    """

    components: tuple
    mode: str = "sum"
    name: str = "composite"

    def __init__(self, components, mode="sum", name="composite"):
        comps = tuple((obj, float(w)) for obj, w in components)
        if not comps:
            raise ValueError("components must hold at least one (objective, weight)")
        if mode not in ("sum", "max"):
            raise ValueError(f"mode must be 'sum' or 'max', got {mode!r}")
        object.__setattr__(self, "components", comps)
        object.__setattr__(self, "mode", mode)
        object.__setattr__(self, "name", name)

    def evaluate(self, model, deviations, engine_orders, band=None):
        scores = [
            (obj.evaluate(model, deviations, engine_orders, band), w) for obj, w in self.components
        ]
        vals = np.stack([s.value * w for s, w in scores])
        value = vals.sum(axis=0) if self.mode == "sum" else vals.max(axis=0)
        comps = {}
        for s, _ in scores:
            comps.update(s.components)
        comps[self.name] = value
        return Score(value, None, comps)

    def fresh(self, stream: int = 1):
        return Composite([(o.fresh(stream), w) for o, w in self.components], self.mode, self.name)
