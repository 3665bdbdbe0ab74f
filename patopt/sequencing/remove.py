"""Take named blades out of an assembled disc (``--replace SPARES --remove SERIAL``).

The named blades leave their slots, spares go in those slots, and at most ``max_moves``
other installed blades move (by swaps of two installed blades, so ``max_moves // 2``
swaps) to restore balance and response. A beam search over the swaps: level 0 is every
placement of the spares in the freed slots; level d + 1 applies every swap of two
installed blades to the level-d options kept (the best ``width`` within the limit by
objective and the best ``width`` by |U|, so unbalanced intermediates can be repaired).
With ``width`` at least the number of placements and one swap allowed, every option is
evaluated. The recommendation is the option that moves the fewest blades among those
within 1 % of the best objective and within the limit; its moves are listed for the
fitter.
"""

from __future__ import annotations

import itertools

import numpy as np

import objectives as _objectives
from patopt.errors import ConfigError
from patopt.sequencing.balance import unbalance
from patopt.sequencing.replace import NEAR_BEST, _Disc, validate_options
from patopt.sequencing.search import SequenceResult, _disc_complex

__all__ = ["MAX_MOVES", "check_remove", "remove_options", "choose", "remove_blades"]

#: Other blades that may move by default.
MAX_MOVES = 4


def check_remove(blades, spares, remove) -> list:
    """The canonical indices of the blades named in ``remove``; ConfigError otherwise."""
    idx = []
    for serial in remove:
        if serial not in blades.serials:
            raise ConfigError(
                f"--remove: serial {serial!r} is not on the disc ({blades.source}); "
                f"serials: {', '.join(blades.serials[:5])}, ..."
            )
        if blades.index(serial) in idx:
            raise ConfigError(f"--remove: serial {serial!r} is named twice")
        idx.append(blades.index(serial))
    if len(idx) > spares.n_blades:
        raise ConfigError(
            f"--remove: {len(idx)} blades to take out but {spares.source} has only "
            f"{spares.n_blades} spares"
        )
    return idx


def _moves(disc: _Disc, order, removed_slots) -> list:
    """What the fitter does to go from the assembled disc to ``order``."""
    cur, ser = disc.current, disc.serials
    out = [f"take out {ser[cur[s]]} (slot {s + 1})" for s in removed_slots]
    slot_of = {b: j for j, b in enumerate(cur)}
    for j, b in enumerate(order):
        if b >= disc.n:
            out.append(f"install spare {ser[b]} in slot {j + 1}")
        elif slot_of[b] != j:
            out.append(f"move {ser[b]} from slot {slot_of[b] + 1} to slot {j + 1}")
    return out


def _keep(disc, cands, vals, width):
    """The beam: best ``width`` within the limit by objective, best ``width`` by |U|."""
    u = np.array([disc.u(o) for o in cands])
    ok = np.flatnonzero(u <= disc.eff)
    by_val = ok[np.argsort(vals[ok], kind="stable")[:width]]
    by_u = np.argsort(u, kind="stable")[:width]
    return [cands[i] for i in dict.fromkeys([*by_val, *by_u])]


def remove_options(disc: _Disc, removed, max_moves=MAX_MOVES, width=8, cancel=None):
    """Every option the beam search evaluated: a list of ``(order, value, moved)``.

    Parameters
    ----------
    disc : patopt.sequencing.replace._Disc
    removed : list of int
        Canonical indices of the installed blades to take out.
    max_moves : int
        Other installed blades that may move.
    width : int
        Beam width per criterion.
    """
    n = disc.n
    slots = [int(np.flatnonzero(disc.current == b)[0]) for b in removed]
    level = []
    for spares in itertools.permutations(range(n, n + disc.p), len(slots)):
        o = disc.current.copy()
        o[slots] = spares
        level.append(o)
    stay = [j for j in range(n) if j not in slots]
    pairs = list(itertools.combinations(stay, 2))
    seen, out = {}, []

    def add(cands):
        new = [o for o in cands if o.tobytes() not in seen]
        if not new:
            return np.array([])
        vals = disc.f(np.array(new))
        for o, v in zip(new, vals):
            moved = int(np.sum((o != disc.current) & (o < n)))
            seen[o.tobytes()] = float(v)
            out.append((o, float(v), moved))
        return vals

    add(level)
    for _ in range(max_moves // 2):
        if cancel is not None and cancel.is_set():
            break
        vals = np.array([seen[o.tobytes()] for o in level])
        nxt = []
        for o in _keep(disc, level, vals, width):
            for a, b in pairs:
                c = o.copy()
                c[[a, b]] = c[[b, a]]
                if int(np.sum((c != disc.current) & (c < n))) <= max_moves:
                    nxt.append(c)
        add(nxt)
        level = nxt or level
    return out, slots


def choose(disc: _Disc, options, slots, top=20) -> dict:
    """The ``replace`` block: the options (best ``top``), the recommendation and its moves."""
    feasible = [x for x in options if disc.u(x[0]) <= disc.eff]
    feasible.sort(key=lambda x: (x[1], x[2]))
    if not feasible:
        raise ValueError("--remove: no option meets the balance limit within the moves allowed")
    best = feasible[0][1]
    near = sorted((x for x in feasible if x[1] <= best * (1 + NEAR_BEST)), key=lambda x: x[2:0:-1])
    rec = near[0]
    figs = []
    for o, v, moved in [rec] + [x for x in feasible[:top] if x is not rec]:
        f = disc.figures((), o, v)
        f.update(
            moved=moved, moves=_moves(disc, o, slots), description="; ".join(_moves(disc, o, slots))
        )
        figs.append(f)
    return {"options": figs, "recommended": 0, "chosen": rec[0]}


def _plain_exchange(disc: _Disc, options):
    """The best option that moves no other blade (within the limit when one is)."""
    plain = [x for x in options if x[2] == 0]
    ok = [x for x in plain if disc.u(x[0]) <= disc.eff]
    if ok:
        return min(ok, key=lambda x: x[1])
    return min(plain, key=lambda x: disc.u(x[0]))


def validate_removal(disc: _Disc, objective, options, chosen, seed):
    """Out-of-sample figures of the recommended option (the main result's block):
    ``balance_only`` there is the best plain exchange (the spares in the freed slots, no
    other blade moved), ``random`` the other options within the limit. Returns
    ``(validation, plain exchange option)``."""
    plain = _plain_exchange(disc, options)
    others = [x[0] for x in options if disc.u(x[0]) <= disc.eff and x[0] is not chosen]
    label = "the best plain exchange: the spares in the freed slots, no other blade moved"
    out = validate_options(disc, objective, chosen, plain[0], others, seed, label)
    return out, plain


def remove_blades(
    model,
    blades,
    spares,
    remove,
    engine_orders,
    *,
    objective=None,
    band=None,
    balance_limit=None,
    disc_unbalance=(0.0, 0.0),
    moment_weight_uncertainty=0.0,
    seed=0,
    effort=1.0,
    max_moves=MAX_MOVES,
    moment_weight_unit="g*mm",
    progress=None,
    cancel=None,
) -> SequenceResult:
    """Take the serials ``remove`` out of the assembled disc (module docstring).

    Parameters are those of :func:`patopt.sequencing.replace.replace`, plus ``remove``
    (serials) and ``max_moves``. Returns a :class:`SequenceResult` whose order is the
    recommended option's and whose ``replace`` block lists the options and their moves.
    """
    progress = progress or (lambda f, m: None)
    eos = [int(e) for e in np.atleast_1d(engine_orders)]
    if objective is None:
        objective = _objectives.Perturbed(n=20, range=0.005, seed=seed, statistic="mean")
    removed = check_remove(blades, spares, remove)
    disc = _Disc(
        model, blades, spares, eos, objective, band, balance_limit,
        _disc_complex(disc_unbalance), moment_weight_uncertainty,
    )  # fmt: skip
    width = max(8, int(8 * effort))
    options, slots = remove_options(disc, removed, max_moves, width, cancel)
    progress(0.9, f"remove: {len(options)} options evaluated")
    rep = choose(disc, options, slots)
    chosen = rep.pop("chosen")
    rec = rep["options"][0]
    validation, plain = validate_removal(disc, objective, options, chosen, seed)
    if not validation["better_than_balance_only"] and plain[0] is not chosen:
        # not better than the plain exchange with 80 %: the sheet gives the plain exchange
        rep["searched"] = rec
        chosen = plain[0]
        rec = disc.figures((), chosen, plain[1])
        rec.update(moved=0, moves=_moves(disc, chosen, slots))
        rec["description"] = "; ".join(rec["moves"])
        rep["options"].insert(0, rec)
    cur = disc.figures((), disc.current, float(disc.f(disc.current)[0]))
    keys = ("order", "objective", "nominal_amplification", "unbalance", "meets_limit")
    uc = unbalance(disc.w, chosen, disc.disc)
    rep.update(
        current=cur,
        removed=list(remove),
        max_moves=int(max_moves),
        n_options=len(options),
        moves=rec["moves"],
        rule=f"fewest moved blades among the options within {100 * NEAR_BEST:g} % of the "
        "best objective and within the balance limit",
    )
    return SequenceResult(
        order=rec["order"],
        objective=rec["objective"],
        nominal_amplification=rec["nominal_amplification"],
        unbalance=rec["unbalance"],
        balance_limit=balance_limit,
        baselines={"as_listed": {k: cur[k] for k in keys}},
        complete=not (cancel is not None and cancel.is_set()),
        deviations=[float(x) for x in disc.d[chosen]],
        moment_weights=[float(x) for x in disc.w[chosen]],
        unbalance_angle_deg=float(np.degrees(np.angle(uc))),
        effective_limit=None if balance_limit is None else float(disc.eff),
        evaluations=int(disc.f.n_evaluations),
        engine_orders=eos,
        objective_name=objective.name,
        moment_weight_unit=moment_weight_unit,
        seed=int(seed),
        effort=float(effort),
        replace=rep,
        validation=validation,
        recommended="searched" if "searched" not in rep else "plain_exchange",
    )
