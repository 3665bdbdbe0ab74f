"""Blade-assembly sequencing: best and worst arrangements of a measured blade set.

``patopt.sequence(model, blades, engine_orders, ...)`` recommends the order of a set of
measured blades (frequencies, moment weights, fixed slots) that minimises the robust
forced response within a hard static-balance limit; ``worst=True`` finds the worst
balanced order too. See :mod:`patopt.sequencing.search`.
"""

from patopt.sequencing.balance import (
    balance_search,
    fixed_opposition,
    repair,
    slot_phasors,
    swap_deltas,
    unbalance,
    weight_margin,
)
from patopt.sequencing.blades import COLUMNS, BladeSet, blade_set, read_blades
from patopt.sequencing.search import (
    ArrangementObjective,
    SequenceResult,
    canonical,
    exploited_symmetries,
    model_symmetries,
    sequence,
)

__all__ = [
    "ArrangementObjective",
    "BladeSet",
    "COLUMNS",
    "SequenceResult",
    "balance_search",
    "blade_set",
    "canonical",
    "exploited_symmetries",
    "fixed_opposition",
    "model_symmetries",
    "read_blades",
    "repair",
    "sequence",
    "slot_phasors",
    "swap_deltas",
    "unbalance",
    "weight_margin",
]
