"""Response objectives: nominal, perturbed and permuted AF, and their robustness."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from objectives.base import Objective, Score, _aggregate, _Drawn
from patopt.engine.response import forced_response

__all__ = ["Nominal", "Perturbed", "Permuted", "Robustness"]


@dataclass(frozen=True)
class Nominal(Objective):
    """Amplification factor of the pattern itself."""

    name: str = "nominal"
    aggregate: str = "max"

    def __post_init__(self):
        self._check()

    def _per_eo(self, model, d, eos, band):
        return np.atleast_2d(forced_response(model, d, eos, band=band).amplification)


@dataclass(frozen=True)
class Perturbed(_Drawn):
    """AF of the pattern plus ``n`` small random mistuning draws (thesis: ±0.5 %, 100).

    Parameters
    ----------
    n : int
        Number of draws.
    range : float
        Perturbation range: each blade gets ``U(-range, range)`` added to its deviation.
    statistic : {"max", "quantile", "mean", "cvar"}
        Over the draws, per engine order. ``"cvar"``: the mean of the worst ``1 - q``
        share of the draws (the ``ceil((1 - q) n)`` largest AFs).
    q : float
        Quantile for ``statistic="quantile"``; level for ``statistic="cvar"``.
    seed : int
    name, aggregate : str
    stream : int
        Draw stream (``fresh()`` moves to the next one, for out-of-sample checks).
    """

    n: int = 100
    range: float = 0.005
    statistic: str = "max"
    q: float = 0.99
    seed: int = 0
    name: str = "perturbed"
    aggregate: str = "max"
    stream: int = 0
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        try:
            object.__setattr__(self, "range", float(self.range))
        except (TypeError, ValueError):
            raise ValueError(f"range must be a number, got {self.range!r}") from None
        self._check_stat()
        if not self.range >= 0:
            raise ValueError(f"range must be >= 0, got {self.range}")

    def draws(self, n_blades):
        """The perturbations, shape (n, N), the same for every candidate."""
        return self._cached(
            n_blades, lambda: self._rng().uniform(-1.0, 1.0, (self.n, n_blades)) * self.range
        )

    def _per_eo(self, model, d, eos, band):
        delta = self.draws(d.shape[1])
        batch = (d[:, None, :] + delta[None]).reshape(-1, d.shape[1])
        af = forced_response(model, batch, eos, band=band).amplification
        return self._statistic_of(af.reshape(d.shape[0], self.n, len(eos)))


@dataclass(frozen=True)
class Permuted(_Drawn):
    """AF of ``n`` random rearrangements of the same blades (thesis Table 6-15)."""

    n: int = 100
    statistic: str = "max"
    q: float = 0.99
    seed: int = 0
    name: str = "permuted"
    aggregate: str = "max"
    stream: int = 0
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        self._check_stat()

    def draws(self, n_blades):
        """The permutations, shape (n, N): slot j gets blade ``perm[j]``."""

        def make():
            rng = self._rng()
            return np.array([rng.permutation(n_blades) for _ in range(self.n)])

        return self._cached(n_blades, make)

    def _per_eo(self, model, d, eos, band):
        perm = self.draws(d.shape[1])
        batch = d[:, perm].reshape(-1, d.shape[1])
        af = forced_response(model, batch, eos, band=band).amplification
        return self._statistic_of(af.reshape(d.shape[0], self.n, len(eos)))


@dataclass(frozen=True)
class Robustness(Objective):
    """``robust / nominal - 1`` per engine order: the "% diff" of Tables 6-14/6-15."""

    base: Objective | None = None
    name: str = "robustness"
    aggregate: str = "max"
    nominal: Objective = field(default_factory=Nominal, init=False, repr=False)

    def __post_init__(self):
        if self.base is None:
            object.__setattr__(self, "base", Perturbed())
        self._check()

    def evaluate(self, model, deviations, engine_orders, band=None):
        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        nom = self.nominal.evaluate(model, d, engine_orders, band).per_eo
        rob = self.base.evaluate(model, d, engine_orders, band).per_eo
        per_eo = rob / nom - 1.0
        comps = {"nominal": nom, self.base.name: rob, self.name: per_eo}
        return Score(_aggregate(per_eo, self.aggregate), per_eo, comps)

    def fresh(self, stream: int = 1):
        return Robustness(self.base.fresh(stream), self.name, self.aggregate)
