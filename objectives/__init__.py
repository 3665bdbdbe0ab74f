"""Robust objectives for mistuning patterns (filled in by the pattern-search work).

Every objective scores a batch of patterns through :func:`patopt.forced_response`.
For now it holds :class:`Nominal`, the amplification factor of the pattern itself.
"""

from __future__ import annotations

import numpy as np

import patopt

__all__ = ["Nominal"]


class Nominal:
    """Amplification factor of each pattern, max over the engine orders.

    Parameters
    ----------
    engine_orders : sequence of int
    band : (float, float), optional
    """

    name = "nominal"

    def __init__(self, engine_orders, band=None):
        self.engine_orders = list(engine_orders)
        self.band = band

    def per_engine_order(self, model, deviations) -> np.ndarray:
        """AF of each pattern, shape (B, n_eo)."""
        res = patopt.forced_response(
            model, np.atleast_2d(deviations), list(self.engine_orders), band=self.band
        )
        return res.amplification

    def __call__(self, model, deviations) -> np.ndarray:
        """Aggregate (max over engine orders), shape (B,)."""
        return self.per_engine_order(model, deviations).max(axis=1)
