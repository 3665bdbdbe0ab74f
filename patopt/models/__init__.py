"""Bladed-disc models: cyclic sector matrices, the lumped disc, one mode family."""

from patopt.models.base import BladedDiscModel
from patopt.models.cmm import CMMModel
from patopt.models.coriolis import CoriolisDisc
from patopt.models.cyclic import CyclicModel
from patopt.models.family import FamilyModel
from patopt.models.fan import FanDisc
from patopt.models.lumped import LumpedDisc
from patopt.models.mesh import MeshSectorModel
from patopt.models.reduced import ReducedModel
from patopt.models.rotating_reduced import RotatingReducedModel

__all__ = [
    "BladedDiscModel",
    "CMMModel",
    "CoriolisDisc",
    "CyclicModel",
    "FamilyModel",
    "FanDisc",
    "LumpedDisc",
    "MeshSectorModel",
    "ReducedModel",
    "RotatingReducedModel",
]
