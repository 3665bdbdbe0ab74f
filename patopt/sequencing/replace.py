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
from types import SimpleNamespace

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
from patopt.sequencing.validation import N_RANDOM_FRESH, validate

__all__ = ["read_spares", "check_replace", "replace", "NEAR_BEST"]

#: Options within this fraction of the best objective count as equally good; of those
#: the one that moves the fewest blades is recommended.
NEAR_BEST = 0.01


def read_spares(path, blades: BladeSet, settings, *, base=None, where="spares file") -> BladeSet:
    """Read the spares CSV, given the way the disc's blades are (frequencies or
    deviations), frequencies measured against the disc's reference frequency (never the
    spares' own mean); ``base`` and ``where`` as in :func:`read_blades`."""
    spares = read_blades(path, None, reference=blades, base=base, where=where)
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


class _Disc:
    """The assembled disc and the spares: pooled deviations, weights and the objective."""

    def __init__(self, model, blades, spares, eos, objective, band, limit, disc, uncertainty):
        n, p = blades.n_blades, spares.n_blades
        self.n, self.p, self.eos, self.limit = n, p, eos, limit
        self.serials = blades.serials + spares.serials
        self.spare_serials = spares.serials
        self.d = np.concatenate([blades.deviations, spares.deviations])
        self.w = np.concatenate([blades.weights, spares.weights])
        self.disc = disc
        self.margin = weight_margin(self.w, uncertainty)
        self.eff = math.inf if limit is None else limit - self.margin
        delta = None
        if isinstance(objective, _objectives.Perturbed):
            # the installed blades keep the draws they have in a plain sequencing run;
            # the spares get their own stream
            delta = np.hstack([objective.draws(n), objective.fresh(1).draws(p)])
        self.f = ArrangementObjective(model, self.d, eos, objective, band, (), delta=delta)
        self.current = np.empty(n, int)
        self.current[blades.fixed_slots] = np.arange(n)
        self.z = np.exp(2j * np.pi * np.arange(n) / n)
        self.nom_cache: dict = {}

    def u(self, order) -> float:
        return float(abs(unbalance(self.w, order, self.disc)))

    def figures(self, opt, o, val) -> dict:
        """One option's figures: what moves, the order, objective, AF and unbalance."""
        key = o.tobytes()
        if key not in self.nom_cache:
            self.nom_cache[key] = self.f.nominal(o)[0]
        nom = self.nom_cache[key]
        cur, ser, sp = self.current, self.serials, self.spare_serials
        desc = "; ".join(f"slot {s + 1}: {ser[cur[s]]} -> spare {sp[q]}" for s, q in opt)
        u = self.u(o)
        return {
            "description": desc or "no change",
            "moved": len(opt),
            "removed": [ser[cur[s]] for s, _ in opt],
            "installed": [sp[q] for _, q in opt],
            "slots": [int(s) + 1 for s, _ in opt],  # numbered from 1, as in the files
            "order": [ser[i] for i in o],
            "objective": float(val),
            "nominal_amplification": {str(e): float(x) for e, x in zip(self.eos, nom)},
            "unbalance": u,
            "meets_limit": bool(self.limit is None or u <= self.limit),
        }


def validate_options(disc: _Disc, objective, chosen, comparator, others, seed, label) -> dict:
    """The out-of-sample block of :func:`patopt.sequencing.validation.validate` for a
    spare option: ``chosen`` against ``comparator`` (in the ``balance_only`` fields, named
    by ``label``) and a sample of the ``others`` (the ``random`` fields), all re-scored on
    fresh draws of the measurement error of every blade, spares included."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 21]))
    if len(others) > N_RANDOM_FRESH:
        others = [others[i] for i in rng.choice(len(others), N_RANDOM_FRESH, replace=False)]
    view = SimpleNamespace(n=disc.n, d=disc.d, model=disc.f.model, eos=disc.eos, f=disc.f)
    rnd = np.array(others, dtype=int).reshape(-1, disc.n)
    out = validate(view, chosen, comparator, rnd, objective, seed, n_blades=len(disc.d))
    out["comparators"] = {"balance_only": label, "random": "other options within the limit"}
    if "label" in out:
        out["label"] = out["label"].replace("balance-only", label.split(":")[0])
    return out


def _singles(disc: _Disc):
    """Every single exchange (slot s gets spare q): options, values, gains, current value."""
    singles = []
    for s in range(disc.n):
        for q in range(disc.p):
            o = disc.current.copy()
            o[s] = disc.n + q
            singles.append((((s, q),), o))
    v1 = disc.f(np.array([o for _, o in singles]))
    v0 = float(disc.f(disc.current)[0])
    gain = {opt[0]: v0 - v for (opt, _), v in zip(singles, v1)}
    return singles, v1, v0, gain


def _pair_candidates(disc: _Disc, gain, budget):
    """Pairs of exchanges within the limit (vectorised), best ``budget`` by summed gains."""
    n, w, cur = disc.n, disc.w, disc.current
    pairs = [
        (s1, q1, s2, q2)
        for s1, s2 in itertools.combinations(range(n), 2)
        for q1, q2 in itertools.permutations(range(disc.p), 2)
    ]
    cand = []
    if pairs:
        a = np.array(pairs)
        du = (w[n + a[:, 1]] - w[cur[a[:, 0]]]) * disc.z[a[:, 0]] + (
            w[n + a[:, 3]] - w[cur[a[:, 2]]]
        ) * disc.z[a[:, 2]]
        ok = np.abs(unbalance(w, cur, disc.disc) + du) <= disc.eff
        est = np.array([gain[(s1, q1)] + gain[(s2, q2)] for s1, q1, s2, q2 in pairs])
        idx = np.flatnonzero(ok)
        for i in idx[np.argsort(-est[idx], kind="stable")][:budget]:
            s1, q1, s2, q2 = pairs[i]
            o = cur.copy()
            o[s1], o[s2] = n + q1, n + q2
            cand.append((((s1, q1), (s2, q2)), o))
    return pairs, cand


def _evaluate(disc: _Disc, cand, progress, cancel):
    """The candidates' objectives in batches of 256: ``(values, candidates kept, complete)``."""
    v2 = []
    for k in range(0, len(cand), 256):
        if cancel is not None and cancel.is_set():
            return v2, cand[:k], False
        v2.extend(disc.f(np.array([o for _, o in cand[k : k + 256]])))
        progress(0.3 + 0.7 * min(1.0, (k + 256) / max(len(cand), 1)), "replace: pairs")
    return v2, cand, True


def _choose(disc: _Disc, everything, top):
    """The feasible options (best ``top``), the recommendation and its order."""
    feasible = [x for x in everything if disc.u(x[1]) <= disc.eff]
    feasible.sort(key=lambda x: (x[2], len(x[0])))
    options = [disc.figures(*x) for x in feasible[:top]]
    if not feasible:
        return options, None, None, disc.current
    best = feasible[0][2]
    near = [x for x in feasible if x[2] <= best * (1 + NEAR_BEST)]
    near.sort(key=lambda x: (len(x[0]), x[2]))
    rec_fig = disc.figures(*near[0])
    hits = [i for i, o in enumerate(options) if o["order"] == rec_fig["order"]]
    rec = hits[0] if hits else None
    if rec is None:
        options.append(rec_fig)
        rec = len(options) - 1
    return options, rec, rec_fig, near[0][1]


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
    if objective is None:
        objective = _objectives.Perturbed(n=20, range=0.005, seed=seed, statistic="mean")
    disc = _Disc(
        model, blades, spares, eos, objective, band, balance_limit,
        _disc_complex(disc_unbalance), moment_weight_uncertainty,
    )  # fmt: skip
    singles, v1, v0, gain = _singles(disc)
    progress(0.3, f"replace: {len(singles)} single exchanges evaluated")
    budget = max(int(effort * EVALS_PER_BLADE * disc.n), 10)
    pairs, cand = _pair_candidates(disc, gain, budget)
    v2, cand, complete = _evaluate(disc, cand, progress, cancel)
    everything = [((), disc.current, v0)]  # keeping the disc as it is moves nothing
    everything += [(opt, o, v) for (opt, o), v in zip(singles, v1)]
    everything += [(opt, o, v) for (opt, o), v in zip(cand, v2)]
    cur_fig = disc.figures((), disc.current, v0)
    options, rec, rec_fig, chosen = _choose(disc, everything, top)
    rec_fig = rec_fig or cur_fig
    uc = unbalance(disc.w, chosen, disc.disc)
    keys = ("order", "objective", "nominal_amplification", "unbalance", "meets_limit")
    others = [x[1] for x in everything if disc.u(x[1]) <= disc.eff and x[1] is not chosen]
    validation = None
    if complete:
        validation = validate_options(
            disc, objective, chosen, disc.current, others, seed, "the disc as assembled"
        )
    return SequenceResult(
        order=rec_fig["order"],
        objective=rec_fig["objective"],
        nominal_amplification=rec_fig["nominal_amplification"],
        unbalance=rec_fig["unbalance"],
        balance_limit=balance_limit,
        baselines={"as_listed": {k: cur_fig[k] for k in keys}},
        worst=None,
        complete=complete,
        deviations=[float(x) for x in disc.d[chosen]],
        moment_weights=[float(x) for x in disc.w[chosen]],
        unbalance_angle_deg=float(np.degrees(np.angle(uc))),
        effective_limit=None if balance_limit is None else float(disc.eff),
        symmetries=[],
        evaluations=int(disc.f.n_evaluations),
        engine_orders=eos,
        objective_name=objective.name,
        moment_weight_unit=moment_weight_unit,
        seed=int(seed),
        effort=float(effort),
        validation=validation,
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
