"""Robust objectives for intentional-mistuning patterns (thesis 6.5.2, Tables 6-14, 6-15).

Every objective scores a batch of patterns through :func:`patopt.forced_response` and
returns a :class:`Score`: per-engine-order values (where they exist), the aggregate
(max over engine orders unless configured) and every component by name.

Common random numbers: an objective's random draws (perturbations, permutations) come
from ``SeedSequence([seed, crc32(name)])``, fixed at construction, so every candidate
design sees the same draws and two evaluations of the same pattern are identical.
``objective.fresh()`` gives the same objective on new draws, for an out-of-sample
re-score of a final design.

Example
-------
>>> import numpy as np, patopt, objectives
>>> disc = patopt.LumpedDisc(n_blades=26, blade_mass=1.0, disc_mass=1.0,
...     blade_stiffness=1.0, disc_stiffness=1.0, coupling_stiffness=0.02, loss_factor=0.003)
>>> obj = objectives.Perturbed(n=20, range=0.005, statistic="max")
>>> score = obj.evaluate(disc, np.linspace(-0.4, 0.4, 26), engine_orders=[3, 6, 13])
>>> score.per_eo.shape, score.value.shape
((1, 3), (1,))
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

import patopt
from patopt.patterns import count_blade_types

__all__ = [
    "Score",
    "Objective",
    "Nominal",
    "Perturbed",
    "Permuted",
    "Robustness",
    "BladeTypes",
    "ToleranceRange",
    "Composite",
    "STATISTICS",
    "AGGREGATES",
]

STATISTICS = ("max", "quantile", "mean")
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


def _statistic(af, statistic, q):
    """Statistic over the draws axis 1 of (B, n, E)."""
    if statistic == "max":
        return af.max(axis=1)
    if statistic == "mean":
        return af.mean(axis=1)
    return np.quantile(af, q, axis=1)


class Objective:
    """Base class. Subclasses implement ``_per_eo`` or override ``evaluate``."""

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


class Nominal(Objective):
    """Amplification factor of the pattern itself."""

    def __init__(self, name="nominal", aggregate="max"):
        self.name, self.aggregate = name, aggregate
        self._check()

    def _per_eo(self, model, d, eos, band):
        return np.atleast_2d(patopt.forced_response(model, d, eos, band=band).amplification)


class _Drawn(Objective):
    """An objective with seeded draws (common random numbers)."""

    def _rng(self):
        key = zlib.crc32(self.name.encode())
        return np.random.default_rng(np.random.SeedSequence([self.seed, key, self.stream]))

    def fresh(self, stream: int = 1):
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.stream = self.stream + stream
        new._draws = None
        return new

    def _statistic_of(self, af):
        return _statistic(af, self.statistic, self.q)

    def _check_stat(self):
        if self.statistic not in STATISTICS:
            raise ValueError(f"statistic must be one of {STATISTICS}, got {self.statistic!r}")
        if not (isinstance(self.n, int) and self.n >= 1):
            raise ValueError(f"n (draws) must be an integer >= 1, got {self.n!r}")
        if not 0 < self.q <= 1:
            raise ValueError(f"q must be in (0, 1], got {self.q!r}")
        self._check()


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
        af = patopt.forced_response(model, batch, eos, band=band).amplification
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
        af = patopt.forced_response(model, batch, eos, band=band).amplification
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


class BladeTypes(Objective):
    """Number of distinct blade types at a manufacturing resolution (default 1e-4)."""

    def __init__(self, resolution=1e-4, name="blade_types"):
        self.resolution, self.name = resolution, name

    def evaluate(self, model, deviations, engine_orders, band=None):
        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        v = np.array([count_blade_types(row, self.resolution) for row in d], dtype=float)
        return Score(v, None, {self.name: v})


class ToleranceRange(Objective):
    """``max - min`` deviation of the pattern (wider is cheaper to make)."""

    def __init__(self, name="tolerance_range"):
        self.name = name

    def evaluate(self, model, deviations, engine_orders, band=None):
        d = np.atleast_2d(np.asarray(deviations, dtype=float))
        v = d.max(axis=1) - d.min(axis=1)
        return Score(v, None, {self.name: v})


class Composite(Objective):
    """Weighted sum (``mode="sum"``) or max (``"max"``) of component objectives.

    Parameters
    ----------
    components : sequence of (Objective, weight)
    mode : {"sum", "max"}
    """

    def __init__(self, components, mode="sum", name="composite"):
        self.components = [(obj, float(w)) for obj, w in components]
        if not self.components:
            raise ValueError("components must hold at least one (objective, weight)")
        if mode not in ("sum", "max"):
            raise ValueError(f"mode must be 'sum' or 'max', got {mode!r}")
        self.mode, self.name = mode, name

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
