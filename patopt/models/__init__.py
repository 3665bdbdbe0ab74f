"""Bladed-disc models: cyclic sector matrices, the lumped disc, one mode family."""

from .base import BladedDiscModel
from .cyclic import CyclicModel
from .family import FamilyModel
from .lumped import LumpedDisc
from .reduced import ReducedModel

__all__ = ["BladedDiscModel", "CyclicModel", "FamilyModel", "LumpedDisc", "ReducedModel"]
