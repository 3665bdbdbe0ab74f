"""Scores with and without Coriolis forces (``[objective] coriolis = "both"``)."""

from __future__ import annotations

import dataclasses

import numpy as np

from .base import Objective, Score

__all__ = ["CoriolisBoth"]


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

    def __init__(self, inner: Objective):
        self.inner = inner
        self.name = inner.name
        self.aggregate = inner.aggregate
        self._still = (None, None)

    def _at_rest(self, model):
        if self._still[0] is not model:
            rotating = getattr(model, "rotating", False)
            still = dataclasses.replace(model, omega_rotation=0.0) if rotating else model
            self._still = (model, still)
        return self._still[1]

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
