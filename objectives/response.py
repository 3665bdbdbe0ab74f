"""Response objectives: nominal, perturbed and permuted AF, and their robustness."""

from __future__ import annotations

import numpy as np

from patopt.response import forced_response

from .base import Objective, Score, _aggregate, _Drawn

__all__ = ["Nominal", "Perturbed", "Permuted", "Robustness"]


class Nominal(Objective):
    """Amplification factor of the pattern itself."""

    def __init__(self, name="nominal", aggregate="max"):
        self.name, self.aggregate = name, aggregate
        self._check()

    def _per_eo(self, model, d, eos, band):
        return np.atleast_2d(forced_response(model, d, eos, band=band).amplification)


class Perturbed(_Drawn):
    """AF of the pattern plus ``n`` small random mistuning draws (thesis: ±0.5 %, 100).

    Parameters
    ----------
    n : int
        Number of draws.
    range : float
        Perturbation range: each blade gets ``U(-range, range)`` added to its deviation.
    statistic : {"max", "quantile", "mean"}
        Over the draws, per engine order.
    q : float
        Quantile for ``statistic="quantile"``.
    seed : int
    name, aggregate : str
    """

    def __init__(
        self, n=100, range=0.005, statistic="max", q=0.99, seed=0, name="perturbed", aggregate="max"
    ):
        self.n, self.range, self.statistic, self.q = n, float(range), statistic, q
        self.seed, self.name, self.aggregate, self.stream = seed, name, aggregate, 0
        self._draws = None
        self._check_stat()
        if self.range < 0:
            raise ValueError(f"range must be >= 0, got {range}")

    def draws(self, n_blades):
        """The perturbations, shape (n, N), the same for every candidate."""
        if self._draws is None or self._draws.shape[1] != n_blades:
            self._draws = self._rng().uniform(-1.0, 1.0, (self.n, n_blades)) * self.range
        return self._draws

    def _per_eo(self, model, d, eos, band):
        delta = self.draws(d.shape[1])
        batch = (d[:, None, :] + delta[None]).reshape(-1, d.shape[1])
        af = forced_response(model, batch, eos, band=band).amplification
        return self._statistic_of(af.reshape(d.shape[0], self.n, len(eos)))


class Permuted(_Drawn):
    """AF of ``n`` random rearrangements of the same blades (thesis Table 6-15)."""

    def __init__(self, n=100, statistic="max", q=0.99, seed=0, name="permuted", aggregate="max"):
        self.n, self.statistic, self.q = n, statistic, q
        self.seed, self.name, self.aggregate, self.stream = seed, name, aggregate, 0
        self._draws = None
        self._check_stat()

    def draws(self, n_blades):
        """The permutations, shape (n, N): slot j gets blade ``perm[j]``."""
        if self._draws is None or self._draws.shape[1] != n_blades:
            rng = self._rng()
            self._draws = np.array([rng.permutation(n_blades) for _ in range(self.n)])
        return self._draws

    def _per_eo(self, model, d, eos, band):
        perm = self.draws(d.shape[1])
        batch = d[:, perm].reshape(-1, d.shape[1])
        af = forced_response(model, batch, eos, band=band).amplification
        return self._statistic_of(af.reshape(d.shape[0], self.n, len(eos)))


class Robustness(Objective):
    """``robust / nominal - 1`` per engine order: the "% diff" of Tables 6-14/6-15."""

    def __init__(self, base: Objective | None = None, name="robustness", aggregate="max"):
        self.base = Perturbed() if base is None else base
        self.nominal = Nominal()
        self.name, self.aggregate = name, aggregate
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
