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

from objectives.base import AGGREGATES, STATISTICS, Objective, Score
from objectives.composite import Composite
from objectives.coriolis import CoriolisBoth
from objectives.design import BladeTypes, ToleranceRange
from objectives.response import Nominal, Permuted, Perturbed, Robustness
from objectives.worst_case import WorstCase

__all__ = [
    "Score",
    "Objective",
    "Nominal",
    "Perturbed",
    "Permuted",
    "Robustness",
    "WorstCase",
    "BladeTypes",
    "ToleranceRange",
    "Composite",
    "CoriolisBoth",
    "STATISTICS",
    "AGGREGATES",
]
