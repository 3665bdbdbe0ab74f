"""patopt: intentional (large) mistuning patterns for bladed discs.

The public API, in one flat namespace::

    import patopt
    disc = patopt.LumpedDisc(n_blades=26, blade_mass=1.0, disc_mass=1.0,
                             blade_stiffness=1.0, disc_stiffness=1.0,
                             coupling_stiffness=0.05, loss_factor=0.003)
    res = patopt.forced_response(disc, deviations, engine_order=[3, 6, 13])
    res.amplification
"""

from . import patterns, stats
from .config import load_config
from .models import BladedDiscModel, CyclicModel, FamilyModel, LumpedDisc
from .patterns import make_pattern, quantize
from .response import ForcedResponse, forced_response, frequency_response
from .search.pareto import ParetoResult, ParetoSpace, pareto_search, random_reference
from .stats import MonteCarloResult, fit_all, moments, monte_carlo, random_deviations

__version__ = "0.1.0"

__all__ = [
    "BladedDiscModel",
    "CyclicModel",
    "FamilyModel",
    "ForcedResponse",
    "LumpedDisc",
    "MonteCarloResult",
    "ParetoResult",
    "ParetoSpace",
    "load_config",
    "make_pattern",
    "pareto_search",
    "patterns",
    "quantize",
    "random_reference",
    "fit_all",
    "moments",
    "monte_carlo",
    "random_deviations",
    "stats",
    "forced_response",
    "frequency_response",
    "whitehead_bound",
]


def whitehead_bound(n_blades: int) -> float:
    """Whitehead's upper bound on the amplification of one mode family, (1 + sqrt(N))/2."""
    return (1.0 + n_blades**0.5) / 2.0
