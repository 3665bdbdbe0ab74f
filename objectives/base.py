"""The objective protocol: :class:`Objective` scores a batch of patterns as a :class:`Score`."""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Score", "Objective", "STATISTICS", "AGGREGATES", "cvar_count"]

STATISTICS = ("max", "quantile", "mean", "cvar")
AGGREGATES = ("max", "mean")


@dataclass
class Score:
    """Scores of a batch of B patterns.

    Attributes
    ----------
    value : ndarray, shape (B,)
        The aggregate objective (to minimise).
    per_eo : ndarray, shape (B, n_eo) or None
        Per-engine-order values (None for objectives that do not depend on the EO).
    components : dict of str to ndarray (B,) or (B, n_eo)
        Every named part (a composite lists all of its components').
    """

    value: np.ndarray
    per_eo: np.ndarray | None = None
    components: dict = field(default_factory=dict)


def _aggregate(per_eo, how):
    return per_eo.max(axis=1) if how == "max" else per_eo.mean(axis=1)


def cvar_count(n: int, q: float) -> int:
    """Draws the ``"cvar"`` statistic averages: the ``ceil((1 - q) n)`` largest of ``n``
    (at least one; a small tolerance keeps ``q = 0.8, n = 50`` at 10, not 11)."""
    return max(1, min(n, int(np.ceil((1.0 - q) * n - 1e-9))))


def _statistic(af, statistic, q):
    """Statistic over the draws axis 1 of (B, n, E).

    ``"cvar"``: the conditional value at risk at level ``q``, the mean of the
    :func:`cvar_count` largest draws (the mean of the worst ``1 - q`` share).
    """
    if statistic == "max":
        return af.max(axis=1)
    if statistic == "mean":
        return af.mean(axis=1)
    if statistic == "cvar":
        k = cvar_count(af.shape[1], q)
        return np.partition(af, af.shape[1] - k, axis=1)[:, af.shape[1] - k :].mean(axis=1)
    return np.quantile(af, q, axis=1)


class Objective:
    """Base class. Subclasses implement ``_per_eo`` or override ``evaluate``.

    The built-in objectives are frozen dataclasses: immutable values like the models
    and patterns, equal when their parameters are equal.
    """

    name = "objective"
    aggregate = "max"

    def _check(self):
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {AGGREGATES}, got {self.aggregate!r}")

    def evaluate(self, model, deviations, engine_orders, band=None) -> Score:
        """Score a batch; ``deviations`` of shape (N,) or (B, N)."""
        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        per_eo = self._per_eo(model, d, list(engine_orders), band)
        return Score(_aggregate(per_eo, self.aggregate), per_eo, {self.name: per_eo})

    def __call__(self, model, deviations, engine_orders, band=None) -> np.ndarray:
        """The aggregate values, shape (B,)."""
        return self.evaluate(model, deviations, engine_orders, band).value

    def fresh(self, stream: int = 1):
        """The same objective on new random draws (out-of-sample); deterministic."""
        return self


class _Drawn(Objective):
    """An objective with seeded draws (common random numbers).

    Subclasses are frozen dataclasses with ``seed``, ``name``, ``stream`` and a
    ``_cache`` dict (the draws, made once per blade count).
    """

    def _rng(self):
        key = zlib.crc32(self.name.encode())
        return np.random.default_rng(np.random.SeedSequence([self.seed, key, self.stream]))

    def fresh(self, stream: int = 1):
        return dataclasses.replace(self, stream=self.stream + stream)

    def _statistic_of(self, af):
        return _statistic(af, self.statistic, self.q)

    def _check_stat(self):
        if self.statistic not in STATISTICS:
            raise ValueError(f"statistic must be one of {STATISTICS}, got {self.statistic!r}")
        if not (isinstance(self.n, int) and not isinstance(self.n, bool) and self.n >= 1):
            raise ValueError(f"n (draws) must be an integer >= 1, got {self.n!r}")
        if not 0 < self.q <= 1:
            raise ValueError(f"q must be in (0, 1], got {self.q!r}")
        self._check()

    def _cached(self, key, make):
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]
