"""Spare-blade replacement on an assembled disc (``patopt sequence --replace SPARES.csv``).

Every blade of the disc has a ``fixed_slot``. The options are: keeping the disc as it is
(moves 0 blades), one blade exchanged for one spare in its slot (moves 1), and two blades
exchanged for two spares in their slots (moves 2). All single exchanges are evaluated;
of the pairs, those within the balance limit are ranked by the sum of their two
single-exchange gains and the best ``effort * 100 * N`` of them are evaluated. The
recommendation is the option that moves the fewest blades among those within 1 % of the
best objective (and within the limit).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

import objectives as _objectives
from patopt.errors import ConfigError
from patopt.sequencing.balance import unbalance, weight_margin
from patopt.sequencing.blades import BladeSet, read_blades
from patopt.sequencing.search import (
    EVALS_PER_BLADE,
    ArrangementObjective,
    SequenceResult,
    _disc_complex,
)

__all__ = ["read_spares", "check_replace", "replace", "NEAR_BEST"]

#: Options within this fraction of the best objective count as equally good; of those
#: the one that moves the fewest blades is recommended.
NEAR_BEST = 0.01


def read_spares(path, blades: BladeSet, settings) -> BladeSet:
    """Read the spares CSV with the same frequency reference as the disc's blades."""
    spares = read_blades(path, None, nominal_frequency=blades.nominal_frequency)
    if (spares.fixed_slots >= 0).any():
        raise ConfigError(f"{spares.source}: spares have no fixed_slot (they are not installed)")
    return spares


def check_replace(blades: BladeSet, spares: BladeSet, settings) -> None:
    """The disc is assembled (every blade fixed), serials are unique, weights given."""
    free = [s for s, f in zip(blades.serials, blades.fixed_slots) if f < 0]
    if free:
        raise ConfigError(
            f"--replace: {blades.source} must be an assembled disc (a fixed_slot for every "
            f"blade); serial {free[0]!r} has none"
        )
    both = set(blades.serials) & set(spares.serials)
    if both:
        raise ConfigError(f"--replace: serial {sorted(both)[0]!r} is both installed and a spare")
    if settings.balance_limit is not None and spares.moment_weights is None:
        raise ConfigError(f"[sequence] balance_limit: {spares.source} has no moment_weight column")
    if settings.balance_limit is not None and blades.moment_weights is None:
        raise ConfigError(f"[sequence] balance_limit: {blades.source} has no moment_weight column")


def replace(
    model,
    blades: BladeSet,
    spares: BladeSet,
    engine_orders,
    *,
    objective=None,
    band=None,
    balance_limit=None,
    disc_unbalance=(0.0, 0.0),
    moment_weight_uncertainty=0.0,
    seed=0,
    effort=1.0,
    moment_weight_unit="g*mm",
    progress=None,
    cancel=None,
    top=20,
) -> SequenceResult:
    """Which one or two installed blades to exchange for which spares.

    Parameters are those of :func:`patopt.sequencing.sequence`, plus the spares and
    ``top`` (options reported). Returns a :class:`SequenceResult` whose order is the
    recommended option's, ``baselines["as_listed"]`` the disc as assembled, and
    ``replace`` the options (``current``, ``options``, ``recommended``).
    """
    progress = progress or (lambda f, m: None)
    eos = [int(e) for e in np.atleast_1d(engine_orders)]
    n, p = blades.n_blades, spares.n_blades
    if objective is None:
        objective = _objectives.Perturbed(n=20, range=0.005, seed=seed)
    serials = blades.serials + spares.serials
    d = np.concatenate([blades.deviations, spares.deviations])
    w = np.concatenate([blades.weights, spares.weights])
    disc = _disc_complex(disc_unbalance)
    margin = weight_margin(w, moment_weight_uncertainty)
    eff = math.inf if balance_limit is None else balance_limit - margin
    delta = None
    if isinstance(objective, _objectives.Perturbed):
        # the installed blades keep the draws they have in a plain sequencing run; the
        # spares get their own stream
        delta = np.hstack([objective.draws(n), objective.fresh(1).draws(p)])
    f = ArrangementObjective(model, d, eos, objective, band, (), delta=delta)
    current = np.empty(n, int)
    current[blades.fixed_slots] = np.arange(n)
    z = np.exp(2j * np.pi * np.arange(n) / n)
    u0 = unbalance(w, current, disc)
    # single exchanges: slot s gets spare q
    singles = []
    for s in range(n):
        for q in range(p):
            o = current.copy()
            o[s] = n + q
            singles.append((((s, q),), o))
    orders = np.array([o for _, o in singles])
    v1 = f(orders)
    v0 = float(f(current)[0])
    gain = {opt[0]: v0 - v for (opt, _), v in zip(singles, v1)}
    progress(0.3, f"replace: {len(singles)} single exchanges evaluated")
    # pairs: slots s1 < s2 get spares q1 != q2; balance first (vectorised), then rank
    pairs = []
    for s1, s2 in itertools.combinations(range(n), 2):
        for q1, q2 in itertools.permutations(range(p), 2):
            pairs.append((s1, q1, s2, q2))
    budget = max(int(effort * EVALS_PER_BLADE * n), 10)
    cand = []
    if pairs:
        a = np.array(pairs)
        du = (w[n + a[:, 1]] - w[current[a[:, 0]]]) * z[a[:, 0]] + (
            w[n + a[:, 3]] - w[current[a[:, 2]]]
        ) * z[a[:, 2]]
        ok = np.abs(u0 + du) <= eff
        est = np.array([gain[(s1, q1)] + gain[(s2, q2)] for s1, q1, s2, q2 in pairs])
        idx = np.flatnonzero(ok)
        idx = idx[np.argsort(-est[idx], kind="stable")][:budget]
        for i in idx:
            s1, q1, s2, q2 = pairs[i]
            o = current.copy()
            o[s1], o[s2] = n + q1, n + q2
            cand.append((((s1, q1), (s2, q2)), o))
    complete = True
    v2 = []
    for k in range(0, len(cand), 256):
        if cancel is not None and cancel.is_set():
            complete = False
            cand = cand[:k]
            break
        v2.extend(f(np.array([o for _, o in cand[k : k + 256]])))
        progress(0.3 + 0.7 * min(1.0, (k + 256) / max(len(cand), 1)), "replace: pairs")
    nom_cache = {}

    def figures(opt, o, val):
        u = abs(unbalance(w, o, disc))
        key = o.tobytes()
        if key not in nom_cache:
            nom_cache[key] = f.nominal(o)[0]
        nom = nom_cache[key]
        desc = "; ".join(
            f"slot {s}: {serials[current[s]]} -> spare {spares.serials[q]}" for s, q in opt
        )
        return {
            "description": desc or "no change",
            "moved": len(opt),
            "removed": [serials[current[s]] for s, _ in opt],
            "installed": [spares.serials[q] for _, q in opt],
            "slots": [int(s) for s, _ in opt],
            "order": [serials[i] for i in o],
            "objective": float(val),
            "nominal_amplification": {str(e): float(x) for e, x in zip(eos, nom)},
            "unbalance": float(u),
            "meets_limit": bool(balance_limit is None or u <= balance_limit),
        }

    everything = [((), current, v0)]  # keeping the disc as it is moves nothing
    everything += [(opt, o, v) for (opt, o), v in zip(singles, v1)]
    everything += [(opt, o, v) for (opt, o), v in zip(cand, v2)]
    feasible = [x for x in everything if abs(unbalance(w, x[1], disc)) <= eff]
    feasible.sort(key=lambda x: (x[2], len(x[0])))
    cur_fig = figures((), current, v0)
    options = [figures(*x) for x in feasible[:top]]
    rec = None
    if feasible:
        best = feasible[0][2]
        near = [x for x in feasible if x[2] <= best * (1 + NEAR_BEST)]
        near.sort(key=lambda x: (len(x[0]), x[2]))
        rec_x = near[0]
        rec_fig = figures(*rec_x)
        hits = [i for i, o in enumerate(options) if o["order"] == rec_fig["order"]]
        rec = hits[0] if hits else None
        if rec is None:
            options.append(rec_fig)
            rec = len(options) - 1
        chosen = rec_x[1]
    else:
        rec_fig, chosen = cur_fig, current
    uc = unbalance(w, chosen, disc)
    return SequenceResult(
        order=rec_fig["order"],
        objective=rec_fig["objective"],
        nominal_amplification=rec_fig["nominal_amplification"],
        unbalance=rec_fig["unbalance"],
        balance_limit=balance_limit,
        baselines={
            "as_listed": {
                k: cur_fig[k]
                for k in ("order", "objective", "nominal_amplification", "unbalance", "meets_limit")
            }
        },
        worst=None,
        complete=complete,
        deviations=[float(x) for x in d[chosen]],
        moment_weights=[float(x) for x in w[chosen]],
        unbalance_angle_deg=float(np.degrees(np.angle(uc))),
        effective_limit=None if balance_limit is None else float(eff),
        symmetries=[],
        evaluations=int(f.n_evaluations),
        engine_orders=eos,
        objective_name=objective.name,
        moment_weight_unit=moment_weight_unit,
        seed=int(seed),
        effort=float(effort),
        replace={
            "current": cur_fig,
            "options": options,
            "recommended": rec,
            "n_single": len(singles),
            "n_pairs_evaluated": len(cand),
            "n_pairs_total": len(pairs),
            "rule": f"fewest moved blades among the options within {100 * NEAR_BEST:g} % of "
            "the best objective and within the balance limit",
        },
    )
