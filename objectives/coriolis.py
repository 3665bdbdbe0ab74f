"""Scores with and without Coriolis forces (``[objective] coriolis = "both"``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from objectives.base import Objective, Score

__all__ = ["CoriolisBoth"]


@dataclass(frozen=True)
class CoriolisBoth(Objective):
    """Any objective on the rotating model and on the same model at rest.

    The value (what a search minimises) is the rotating one, with Coriolis forces; the
    components add ``<name>_without_coriolis`` (the same objective with
    ``omega_rotation = 0``, the same random draws) and ``coriolis_ratio`` (with over
    without, shape (B,)). On a model that does not rotate both values are equal.

    Parameters
    ----------
    inner : Objective
    """

    inner: Objective
    _still: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def name(self) -> str:
        return self.inner.name

    @property
    def aggregate(self) -> str:
        return self.inner.aggregate

    def _at_rest(self, model):
        if self._still.get("model") is not model:
            rotating = getattr(model, "rotating", False)
            still = dataclasses.replace(model, omega_rotation=0.0) if rotating else model
            self._still.update(model=model, still=still)
        return self._still["still"]

    def evaluate(self, model, deviations, engine_orders, band=None) -> Score:
        """Score a batch with and without Coriolis forces; ``deviations`` (N,) or (B, N)."""
        spin = self.inner.evaluate(model, deviations, engine_orders, band)
        still = self.inner.evaluate(self._at_rest(model), deviations, engine_orders, band)
        comps = dict(spin.components)
        comps[f"{self.name}_without_coriolis"] = still.value
        comps["coriolis_ratio"] = spin.value / np.where(still.value == 0, np.nan, still.value)
        return Score(spin.value, spin.per_eo, comps)

    def fresh(self, stream: int = 1):
        return CoriolisBoth(self.inner.fresh(stream))
