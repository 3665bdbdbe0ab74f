"""Bladed-disc models: cyclic sector matrices, the lumped disc, one mode family."""

from .base import BladedDiscModel
from .coriolis import CoriolisDisc
from .cyclic import CyclicModel
from .family import FamilyModel
from .fan import FanDisc
from .lumped import LumpedDisc
from .reduced import ReducedModel

__all__ = [
    "BladedDiscModel",
    "CoriolisDisc",
    "CyclicModel",
    "FamilyModel",
    "FanDisc",
    "LumpedDisc",
    "ReducedModel",
]
