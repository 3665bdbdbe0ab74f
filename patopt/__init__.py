"""patopt: intentional (large) mistuning patterns for bladed discs.

The public API, in one flat namespace::

    import patopt
    disc = patopt.LumpedDisc(n_blades=26, blade_mass=1.0, disc_mass=1.0,
                             blade_stiffness=1.0, disc_stiffness=1.0,
                             coupling_stiffness=0.05, loss_factor=0.003)
    res = patopt.forced_response(disc, deviations, engine_order=[3, 6, 13])
    res.amplification
"""

import importlib

#: Public name -> module that defines it. Imported on first use, so ``import patopt``
#: and ``patopt --help`` stay fast and no layer imports a layer above it.
_LAZY = {
    "BladedDiscModel": "patopt.models",
    "CMMModel": "patopt.models",
    "CoriolisDisc": "patopt.models",
    "CyclicModel": "patopt.models",
    "FamilyModel": "patopt.models",
    "FanDisc": "patopt.models",
    "LumpedDisc": "patopt.models",
    "MeshSectorModel": "patopt.models",
    "ReducedModel": "patopt.models",
    "RotatingReducedModel": "patopt.models",
    "ModalSystem": "patopt.engine.modal",
    "load_config": "patopt.config",
    "make_pattern": "patopt.patterns",
    "quantize": "patopt.patterns",
    "ForcedResponse": "patopt.engine.response",
    "forced_response": "patopt.engine.response",
    "frequency_response": "patopt.engine.response",
    "ParetoResult": "patopt.search.pareto",
    "ParetoSpace": "patopt.search.pareto",
    "pareto_search": "patopt.search.pareto",
    "random_reference": "patopt.search.pareto",
    "MonteCarloResult": "patopt.stats",
    "fit_all": "patopt.stats",
    "moments": "patopt.stats",
    "monte_carlo": "patopt.stats",
    "random_deviations": "patopt.stats",
    # the module is "sensitivities": a submodule named like the function would replace
    # the function on the package as soon as it is imported
    "Sensitivity": "patopt.robustness.gradients",
    "sensitivity": "patopt.robustness.gradients",
    "sequence": "patopt.sequencing",
    "SequenceResult": "patopt.sequencing",
    "read_blades": "patopt.sequencing",
}
_SUBMODULES = ("patterns", "stats", "models", "testing", "runners", "jobs", "sequencing")


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    elif name in _SUBMODULES:
        value = importlib.import_module(f"patopt.{name}")
    else:
        raise AttributeError(f"module 'patopt' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_SUBMODULES))


__version__ = "0.1.0"

__all__ = [
    "BladedDiscModel",
    "CMMModel",
    "CoriolisDisc",
    "CyclicModel",
    "FamilyModel",
    "FanDisc",
    "ForcedResponse",
    "LumpedDisc",
    "MeshSectorModel",
    "MonteCarloResult",
    "ParetoResult",
    "ParetoSpace",
    "ReducedModel",
    "RotatingReducedModel",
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
    "read_blades",
    "sequence",
    "sequencing",
    "SequenceResult",
    "stats",
    "forced_response",
    "frequency_response",
    "Sensitivity",
    "sensitivity",
    "whitehead_bound",
]


def whitehead_bound(n_blades: int) -> float:
    """Whitehead's upper bound on the amplification of one mode family, (1 + sqrt(N))/2."""
    return (1.0 + n_blades**0.5) / 2.0
