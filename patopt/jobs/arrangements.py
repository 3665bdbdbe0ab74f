"""Best and worst arrangements of a blade file as ``patopt study`` patterns.

A ``[[study.patterns]]`` table ``{family = "arrangement", blades = "file.csv",
order = "best" | "worst" | "listed", name = ...}`` names the best (or worst, or the
file's own) arrangement of a measured blade set, found as ``patopt sequence`` finds it
(the config's ``[sequence]`` and ``[objective]``), so Table 6-15-style comparisons of
best and worst arrangements (nominal, perturbed, permuted) run from one config.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from patopt.errors import ConfigError
from patopt.io.resolver import resolver_for
from patopt.jobs.sequence import _check_limit, parse_sequence, plausible, sequence_objective
from patopt.sequencing.blades import read_blades
from patopt.sequencing.search import sequence

__all__ = ["ArrangementSpec", "arrangement_spec", "is_blade_arrangement", "resolve_arrangements"]

ORDERS = ("best", "worst", "listed")
KEYS = ("family", "name", "blades", "order")


def is_blade_arrangement(table) -> bool:
    """An ``arrangement`` study pattern that names a blade file."""
    return (
        isinstance(table, dict)
        and table.get("family") == "arrangement"
        and isinstance(table.get("blades"), str)
    )


@dataclass(frozen=True)
class ArrangementSpec:
    """A validated blade-file arrangement, resolved by :func:`resolve_arrangements`."""

    path: str
    order: str
    blades: object
    settings: object
    objective: object


def arrangement_spec(table, where, n_blades, base, raw) -> ArrangementSpec:
    """Validate the pattern table, the blade file and the ``[sequence]`` settings."""

    for key in table:
        if key not in KEYS:
            raise ConfigError(
                f"{where} {key}: unknown key for a blade-file arrangement; allowed: "
                f"{', '.join(KEYS)}"
            )
    order = table.get("order", "best")
    if order not in ORDERS:
        raise ConfigError(f"{where} order: got {order!r}; allowed: {', '.join(ORDERS)}")
    settings = parse_sequence((raw or {}).get("sequence"))
    objective = sequence_objective((raw or {}).get("objective"), settings)
    path = resolver_for(base).path(table["blades"], f"{where} blades")  # the file resolver
    blades = read_blades(
        table["blades"],
        n_blades,
        nominal_frequency=settings.nominal_frequency,
        base=base,
        where=f"{where} blades",
    )
    plausible(blades, None, settings)
    _check_limit(blades, settings)
    return ArrangementSpec(str(path), order, blades, settings, objective)


def resolve_arrangements(specs, cfg, log=None) -> list:
    """Deviations (slot order) of each spec; one search per blade file (best and worst)."""

    results = {}
    out = []
    for spec in specs:
        b = spec.blades
        if spec.order == "listed":
            out.append(b.deviations[b.listed_order])
            continue
        want_worst = any(s.path == spec.path and s.order == "worst" for s in specs)
        if spec.path not in results:
            st = spec.settings
            results[spec.path] = sequence(
                cfg.model,
                b,
                cfg.engine_orders,
                objective=spec.objective,
                band=cfg.band,
                balance_limit=st.balance_limit,
                disc_unbalance=st.disc_unbalance,
                moment_weight_uncertainty=st.moment_weight_uncertainty,
                seed=st.seed,
                effort=st.effort,
                worst=want_worst,
                n_random=0,
                progress=(lambda f, m: log(m)) if log else None,
            )
        res = results[spec.path]
        serials = res.worst["order"] if spec.order == "worst" else res.order
        out.append(np.array([b.deviations[b.index(s)] for s in serials]))
    return out
