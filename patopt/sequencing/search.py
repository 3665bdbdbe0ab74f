"""Best and worst arrangements of a measured blade set under a hard balance limit.

The search works on orders (slot j holds blade ``order[j]``, blades in canonical serial
order). It minimises (or, for the worst order, maximises) the config's response
objective of the arranged deviations; every candidate is first repaired to the balance
limit by greedy swaps (:func:`~patopt.sequencing.balance.repair`), so balance is a hard
constraint and never a penalty.

Algorithm: a few simulated-annealing chains with swap and segment-reversal moves, all
chains' candidates evaluated in one batch through :func:`patopt.forced_response`
(batched evaluation costs a fraction of one-by-one), then a steepest-descent polish
over the full swap neighbourhood of the best order. Every evaluated order is cached
under its canonical form, so symmetric copies are never evaluated twice.

Perturbed objective: the measurement error of a blade's frequency belongs to the blade,
so perturbation draw k adds ``delta[k, b]`` to blade b wherever it sits; the objective
is then a function of the arrangement alone and the symmetries hold exactly.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field

import numpy as np

import objectives as _objectives
from patopt.engine.response import amplification
from patopt.models import CyclicModel, FamilyModel, LumpedDisc
from patopt.sequencing.balance import (
    balance_search,
    repair,
    swap_deltas,
    unbalance,
    weight_margin,
)
from patopt.sequencing.blades import BladeSet, read_blades
from patopt.sequencing.exact import PRUNED_PER_BLADE, enumerate_extremes, n_distinct, pruned_best
from patopt.sequencing.exact import plan as exact_plan
from patopt.sequencing.explain import explain
from patopt.sequencing.incremental import OrderBounds, supports
from patopt.sequencing.screen import ScreenedObjective
from patopt.sequencing.validation import LARGE_DISC, validate, wilson

__all__ = [
    "SequenceResult",
    "sequence",
    "model_symmetries",
    "exploited_symmetries",
    "canonical",
    "ArrangementObjective",
    "EVALS_PER_BLADE",
    "EXACT_PER_BLADE",
    "N_RANDOM",
    "N_RANDOM_LARGE",
]

#: Order evaluations per blade at ``effort = 1`` for one search (best or worst). Kept
#: above 26 blades too: on an untuned 60-blade set (``benchmarks/bench_sequence_budget.py``,
#: default objective) the best so far of a budget-4,000 run was 2.8 % above its end at
#: 1,000 evaluations, 1.4 % at 2,000, 0.8 % at 4,000, and a budget-500 run ended 4.3 %
#: above it: about 1 % per doubling, not flat before ``100 N``; on an untuned 92-blade set
#: a budget-2,000 run was 1.8 % above its end at 1,000 evaluations and still falling
#: (docs/guides/assembly-shop.md, "Effort on a large disc").
EVALS_PER_BLADE = 100
#: ... but at least this many (:func:`_search_budget`): below 26 blades the extra
#: budget buys restarts. Measured at N = 9 without a limit (blade sets 5-9 of the
#: ``--hit-rate`` bench, 5 seeds each): 21/25 optimal at 100 N, 25/25 with this floor.
#: Kept: the small discs it slowed down are now enumerated in less time than the search
#: took (:data:`EXACT_PER_BLADE`); where the search still runs, on blade sets 10-14 that
#: informed nothing: N = 10 free 25/25, N = 11 free 10/10 and tight 11/11, N = 12 tight
#: 9/25 (effort 3 on set 10: 3/5 against 2/5), see docs/guides/sequencing.md.
MIN_SEARCH_EVALS = 2600
#: Patterns (order x perturbation draw) enumerated per blade at ``effort = 1``: every
#: distinct feasible order is evaluated (the best and worst proven) when there are at most
#: ``effort * EXACT_PER_BLADE * N / n_draws`` (:func:`_exact_budget`). Enumeration scores
#: 4,096 orders per engine call, the search a few dozen with its balance repairs and
#: bounds: measured at N = 10 (nominal AF, one engine thread, load 15-20) 0.06 ms of CPU
#: per enumerated order against about 1 ms per searched one (2.8 s for the 2,900
#: evaluations of one search), so the budget costs about what the best and worst
#: searches cost. (Was 400 orders per blade whatever the draws: a tight 10-blade case
#: with 11,000 feasible orders, now enumerated in 1.1 s for the proven best and worst,
#: was searched.)
EXACT_PER_BLADE = 12_000
#: With a perturbed objective, each chain draws this many times more candidate moves and
#: evaluates only the most promising by the nominal objective (a twentieth of the cost
#: for 20 draws).
SCREEN = 3
#: Under screening, the polish may evaluate only this many of the best swap neighbours by
#: the nominal objective per step (0: all; screening the polish made results worse).
POLISH_KEEP = 0
#: True: search rounds continue until the effort's budget of evaluations is spent
#: (a round stops early when the annealing stalls); False: ``floor(effort)`` rounds.
FILL_BUDGET = True
#: Share of a search's budget for the annealing chains (the rest polishes).
SA_SHARE = 0.7
#: With the incremental bounds (:class:`~patopt.sequencing.incremental.OrderBounds`):
#: each chain proposes ``BOUND_PROPOSALS`` balanced moves per step, bounds them all and
#: evaluates exactly only the ``BOUND_KEEP`` with the best bounds.
BOUND_PROPOSALS = 32
BOUND_KEEP = 4
#: Share of the proposed moves that are random swaps or reversals repaired to the limit
#: (the others: swaps that keep the limit, drawn directly).
REPAIRED_SHARE = 0.0
#: Use the incremental bounds where the model allows (False: the former nominal screen).
USE_BOUNDS = True
#: With the incremental evaluator: the annealing scores its proposals by the estimates
#: of :meth:`~patopt.sequencing.incremental.OrderBounds.estimate` and calls the exact
#: engine only to confirm a would-be best (False: the bound screen, every kept
#: candidate evaluated exactly). Off by default: on an untuned 92-blade lumped disc
#: (nominal AF, effort 0.1) the estimated annealing reached 1.3628 in 27 s CPU where
#: the bound-screened one reached 1.3304 in 22 s (estimate error 1.5e-10: the
#: estimates were right; the search built on them was worse).
USE_ESTIMATES = False
#: Perturbed objectives on the models of :func:`supports` (no explicit band): the
#: annealing and the polish score candidates by the reduced evaluator
#: (:class:`~patopt.sequencing.screen.ScreenedObjective`, draw sharing) and the exact
#: engine confirms each accepted move and the polish's best few neighbours; every value
#: kept, cached as exact or reported is the exact engine's.
USE_SCREEN = True
#: ... from this many movable blades on: at N = 9 (bench_sequence.py --screen, part
#: hitp) the screened search cost the same or more CPU (9.4 against 9.6 s per run free,
#: 12.0 against 8.9 s tight: an 18 x 18 eigen-solve costs nothing to save), at 26 blades
#: 1.3 times less; between the two not measured.
SCREEN_MIN_BLADES = 16
#: Estimates that cost one order evaluation in the search budget (their measured cost
#: ratio to an exact evaluation of the same candidate, 20 draws, 3 EOs: 5 at 26 blades,
#: 20 at 92, 33 at 140).
ESTIMATE_COST = 16
#: Below this many movable blades the exact engine costs about what an estimate does
#: (and on a 9-blade disc under a tight limit the estimated annealing missed the
#: optimum by 1.8 % where the exact one found it): the estimates drive the annealing
#: only from here on.
ESTIMATE_MIN_BLADES = 40
#: Proposals each chain estimates per annealing step.
ESTIMATE_PROPOSALS = 16
#: The annealing stops after this many steps that score no new order.
STALL_STEPS = 50
#: Random balanced orders of the ``random`` baseline (each scored by the exact engine
#: on every draw: 1,000 cost 7 s of the 26-blade example's 65 s and 9 minutes at 140
#: blades). sequence.json states the recommendation's percentile with its 95 % Wilson
#: interval over these orders (``percentile_ci95``: +-3 points at the 5th percentile).
N_RANDOM = 200
#: ... above :data:`~patopt.sequencing.validation.LARGE_DISC` blades (26) this many (each
#: scored on the objective's 20 draws: 200 cost about 26 s of CPU at 92 blades and 70 s
#: at 140): the Wilson interval of the percentile widens from 0..1.9 to 0..3.7 points at
#: the 0th percentile and from 2.7..9.0 to 2.2..11.2 at the 5th.
N_RANDOM_LARGE = 100
#: Independent seed streams (SeedSequence([seed, stream])).
_STREAM_BALANCE, _STREAM_BEST, _STREAM_WORST, _STREAM_RANDOM, _STREAM_EXACT = 1, 2, 3, 4, 5


def model_symmetries(model) -> frozenset:
    """The model's order symmetries: ``"rotation"`` and possibly ``"reflection"``.

    ``"reflection"`` means: reflecting an order (slot j -> -j) equals negating the
    engine orders. Taken from ``model.symmetries()`` when the model has it; otherwise
    rotation always, and reflection for a :class:`LumpedDisc`, a :class:`FamilyModel`
    and a :class:`CyclicModel` with a symmetric sector coupling that does not rotate.
    """
    if hasattr(model, "symmetries"):
        return frozenset(model.symmetries())

    sym = {"rotation"}
    if isinstance(model, (LumpedDisc, FamilyModel)):
        sym.add("reflection")
    elif isinstance(model, CyclicModel):
        k1 = np.asarray(model.sector_coupling)
        spin = getattr(model, "omega_rotation", 0) or 0
        if np.allclose(k1, k1.T, rtol=0, atol=1e-12 * max(np.abs(k1).max(), 1.0)) and not spin:
            sym.add("reflection")
    return frozenset(sym)


def exploited_symmetries(model, engine_orders, *, fixed=False, disc=0j) -> frozenset:
    """The symmetries the search may use: none with fixed slots or a disc unbalance;
    reflection only when the model has it and the EO set is closed under negation."""
    if fixed or disc != 0:
        return frozenset()
    n = model.n_blades
    sym = model_symmetries(model)
    out = {"rotation"} & sym
    eo = {int(e) % n for e in engine_orders}
    if "reflection" in sym and eo == {(-e) % n for e in eo}:
        out.add("reflection")
    return frozenset(out)


def canonical(orders, symmetries) -> np.ndarray:
    """The canonical representative of each order under the symmetries.

    Rotation: blade 0 goes to slot 0. Reflection: then the lexicographically smaller of
    the order and its reflection (slot j -> -j).

    Parameters
    ----------
    orders : ndarray of int, shape (B, N) or (N,)
    symmetries : set of str

    Returns
    -------
    ndarray of int, same shape
    """
    o = np.asarray(orders)
    single = o.ndim == 1
    o = np.atleast_2d(o)
    if "rotation" in symmetries:
        n = o.shape[1]
        pos = np.argmax(o == 0, axis=1)
        o = np.take_along_axis(o, (np.arange(n)[None, :] + pos[:, None]) % n, axis=1)
        if "reflection" in symmetries:
            r = o[:, (-np.arange(n)) % n]
            diff = r != o
            first = np.argmax(diff, axis=1)
            rows = np.arange(len(o))
            take = diff.any(axis=1) & (r[rows, first] < o[rows, first])
            o = np.where(take[:, None], r, o)
    return o[0] if single else o


class ArrangementObjective:
    """The response objective of orders of one blade set, with a cache.

    Parameters
    ----------
    model : BladedDiscModel
    deviations : ndarray, shape (N,)
        Blade deviations, canonical blade index.
    engine_orders : list of int
    objective : objectives.Nominal or objectives.Perturbed
    band : (float, float), optional
    symmetries : set of str
        Orders equal under these share a cache entry.
    delta : ndarray, shape (n_draws, N), optional
        The perturbation of each draw and blade (default: the objective's draws).
    """

    def __init__(
        self, model, deviations, engine_orders, objective, band=None, symmetries=(), delta=None
    ):
        if not isinstance(objective, (_objectives.Nominal, _objectives.Perturbed)):
            raise ValueError(
                f"objective must be objectives.Nominal or objectives.Perturbed, got "
                f"{type(objective).__name__}"
            )
        self.model, self.d = model, np.asarray(deviations, dtype=float)
        self.eos, self.band, self.objective = list(engine_orders), band, objective
        self.symmetries = frozenset(symmetries)
        n = len(self.d)
        if delta is None and isinstance(objective, _objectives.Perturbed):
            delta = objective.draws(n)
        self.delta = delta
        self.cache: dict = {}
        self.n_evaluations = 0

    def _per_eo(self, orders):
        # the engine's AF alone (:func:`patopt.engine.response.amplification`: bit for
        # bit forced_response's, without the blade peaks nobody reads here)
        d = self.d[orders]
        if self.delta is None:
            return np.atleast_2d(amplification(self.model, d, self.eos, band=self.band))
        b, n = orders.shape
        batch = d[:, None, :] + self.delta[:, orders].transpose(1, 0, 2)
        af = amplification(self.model, batch.reshape(-1, n), self.eos, band=self.band)
        return self.objective._statistic_of(af.reshape(b, -1, len(self.eos)))

    def aggregate(self, per_eo):
        """Objective values from per-EO values, shape (B,)."""
        return per_eo.max(axis=1) if self.objective.aggregate == "max" else per_eo.mean(axis=1)

    def __call__(self, orders) -> np.ndarray:
        """Objective of each order (evaluating only the ones not cached), shape (B,)."""
        orders = np.atleast_2d(np.asarray(orders))
        keys = [c.tobytes() for c in canonical(orders, self.symmetries)]
        todo = {}
        for k, o in zip(keys, orders):
            if k not in self.cache and k not in todo:
                todo[k] = o
        if todo:
            per_eo = self._per_eo(np.array(list(todo.values())))
            for k, v in zip(todo, self.aggregate(per_eo)):
                self.cache[k] = float(v)
            self.n_evaluations += len(todo)
        return np.array([self.cache[k] for k in keys])

    def per_eo(self, orders) -> np.ndarray:
        """Per-EO objective values (not cached), shape (B, n_eo)."""
        return self._per_eo(np.atleast_2d(np.asarray(orders)))

    def nominal(self, orders) -> np.ndarray:
        """Nominal AF per EO of the arranged measured deviations, shape (B, n_eo).

        Cached like the objective (orders equal under the symmetries share an entry): the
        search screens many more candidates than it scores, and proposes the same
        neighbours of an unchanged order again and again.
        """
        orders = np.atleast_2d(np.asarray(orders))
        keys = [c.tobytes() for c in canonical(orders, self.symmetries)]
        cache = self.__dict__.setdefault("nominal_cache", {})
        todo = {}
        for k, o in zip(keys, orders):
            if k not in cache and k not in todo:
                todo[k] = o
        if todo:
            d = self.d[np.array(list(todo.values()))]
            af = amplification(self.model, d, self.eos, band=self.band)
            for k, v in zip(todo, np.atleast_2d(af)):
                cache[k] = v
        return np.array([cache[k] for k in keys])


@dataclass
class SequenceResult:
    """A recommended arrangement with its figures and baselines (what sequence.json holds).

    Attributes
    ----------
    order : list of str
        Serials by slot (slot 0 first).
    objective : float
        The response objective of the order (max over EOs unless configured).
    nominal_amplification : dict of str to float
        Nominal AF of the arranged measured deviations, keyed by EO.
    unbalance : float
        Residual static unbalance ``|U|`` (moment-weight unit).
    balance_limit : float or None
    baselines : dict
        ``as_listed``, ``balance_only`` (same figures) and ``random`` (distribution of
        the objective over random orders repaired to the limit: ``n``, ``percentile``
        of the recommendation with its 95 % Wilson interval ``percentile_ci95``,
        ``p5``, ``p50``, ``p95``, ...).
    worst : dict or None
        The worst balanced order and its figures, when asked for.
    complete : bool
        False when the search was cancelled (the best order found so far).
    deviations, moment_weights : list of float
        By slot.
    unbalance_angle_deg : float
    effective_limit : float or None
        The limit less the moment-weight-uncertainty margin (what the search enforces).
    symmetries : list of str
        The symmetries exploited.
    evaluations : int
        Distinct orders the searches evaluated.
    engine_orders : list of int
    objective_name, moment_weight_unit : str
    seed : int
    effort : float
    replace : dict or None
        The spare-replacement options (``--replace``).
    optimal : bool
        True when the best is proven: every distinct feasible order was evaluated
        (``exact.method`` "enumeration": the worst proven too), or bounded with the
        exact lower bounds and evaluated where the bound could beat the best ("pruned
        enumeration": the worst, when asked for, is searched); False for a search result.
    exact : dict or None
        How the result was found: ``method`` ("enumeration", "pruned enumeration" or
        "search"), ``n_distinct``
        (orders under the symmetries), ``n_feasible`` (within the limit; None when not
        counted), ``budget``, ``reason``, ``gap`` (0 for a proven best; None for a
        search: no lower bound on the optimum is known there), ``estimates``
        (candidates the annealing scored by the incremental estimates, never reported),
        ``cost`` (the budget spent: exact evaluations plus estimates at
        :data:`ESTIMATE_COST` each), ``estimate_error``
        (the estimates' median relative error on the engine-checked sample, None when
        not tried), ``reduced`` (distinct orders the screen scored by the reduced
        evaluator, :mod:`patopt.sequencing.screen`; never reported) and, enumerated,
        ``best`` and ``worst`` objectives (``worst`` None after a pruned enumeration)
        and ``n_evaluated`` (orders evaluated exactly).
    validation : dict or None
        Out-of-sample figures on fresh draws
        (:func:`patopt.sequencing.validation.validate`).
    recommended : str
        ``"searched"``, or ``"balance_only"`` when the searched order does not beat
        balance-only with 80 % probability (then ``order`` is the balance-only order).
    searched : dict or None
        The searched order's figures when balance-only is recommended instead.
    why : dict or None
        The slots that matter most and the nearest named pattern
        (:func:`patopt.sequencing.explain.explain`).
    """

    order: list
    objective: float
    nominal_amplification: dict
    unbalance: float
    balance_limit: float | None
    baselines: dict
    worst: dict | None = None
    complete: bool = True
    deviations: list = field(default_factory=list)
    moment_weights: list = field(default_factory=list)
    unbalance_angle_deg: float = 0.0
    effective_limit: float | None = None
    symmetries: list = field(default_factory=list)
    evaluations: int = 0
    engine_orders: list = field(default_factory=list)
    objective_name: str = ""
    moment_weight_unit: str = "g*mm"
    seed: int = 0
    effort: float = 1.0
    replace: dict | None = None
    optimal: bool = False
    exact: dict | None = None
    validation: dict | None = None
    recommended: str = "searched"
    searched: dict | None = None
    why: dict | None = None

    def to_dict(self) -> dict:
        """The JSON-serialisable result (sequence.json)."""
        return asdict(self)


class _Problem:
    """Everything the searches share: blades, balance, objective, symmetries."""

    def __init__(self, model, blades, eos, objective, band, limit, disc, margin, symmetries):
        self.model, self.blades, self.eos = model, blades, list(eos)
        self.n = blades.n_blades
        self.w = blades.weights
        self.d = blades.deviations
        self.disc = disc
        self.limit = limit
        self.eff = math.inf if limit is None else limit - margin
        self.movable = np.ones(self.n, bool)
        fixed = blades.fixed_slots
        self.movable[fixed[fixed >= 0]] = False
        self.free = np.flatnonzero(self.movable)
        base = np.full(self.n, -1)
        base[fixed[fixed >= 0]] = np.flatnonzero(fixed >= 0)
        base[self.free] = np.flatnonzero(fixed < 0)
        self.base = base
        self.listed = base.copy()
        self.listed[self.free] = [b for b in blades.listed_order if fixed[b] < 0]
        self.symmetries = symmetries
        self.f = ArrangementObjective(model, self.d, eos, objective, band, symmetries)
        self.pair_ok = self.movable[:, None] & self.movable[None, :]
        np.fill_diagonal(self.pair_ok, False)
        self.last_report = None
        self.trust, self.trust_error = None, None
        self.bounds = None
        if USE_BOUNDS and band is None and supports(model):
            self.bounds = OrderBounds(self.f)
        use_screen = USE_SCREEN and band is None and supports(model) and self.f.delta is not None
        use_screen = use_screen and len(self.free) >= SCREEN_MIN_BLADES
        self.screen = ScreenedObjective(self.f, canonical) if use_screen else None

    def repair(self, order):
        return repair(self.w, order, self.eff, self.disc, self.movable, self.d)

    def unbalance(self, order):
        return unbalance(self.w, order, self.disc)

    def random_order(self, rng):
        o = self.base.copy()
        o[self.free] = rng.permutation(o[self.free])
        return o

    def figures(self, order) -> dict:
        """order, objective, nominal_amplification, unbalance of one order."""
        order = np.asarray(order)
        u = self.unbalance(order)
        nom = self.f.nominal(order)[0]
        return {
            "order": [self.blades.serials[i] for i in order],
            "objective": float(self.f(order)[0]),
            "nominal_amplification": {str(e): float(v) for e, v in zip(self.eos, nom)},
            "unbalance": float(abs(u)),
            "meets_limit": bool(self.limit is None or abs(u) <= self.limit),
        }


def _balanced_moves(p, order, rng, k, reversal: bool) -> list:
    """``k`` random moves of ``order`` that meet the balance limit.

    A swap of slots a and b changes U by the closed form of
    :func:`~patopt.sequencing.balance.swap_deltas`, so the swaps that keep ``|U|``
    within the limit are found for all pairs at once and drawn from directly; a share
    :data:`REPAIRED_SHARE` of the moves (and all when no swap keeps the limit) are a
    random swap or reversal repaired by greedy swaps (under a tight limit the balanced
    swaps alone connect the feasible orders poorly).
    """
    u = p.unbalance(order)
    ok = np.abs(u + swap_deltas(p.w, order)) <= p.eff
    ia, ib = np.nonzero(np.triu(ok & p.pair_ok, 1))
    if REPAIRED_SHARE == 0 and len(ia):  # all balanced swaps: drawn at once
        pick = rng.integers(len(ia), size=k)
        out = np.repeat(np.asarray(order)[None, :], k, axis=0)
        rows = np.arange(k)
        a, b = ia[pick], ib[pick]
        out[rows, a], out[rows, b] = out[rows, b], out[rows, a].copy()
        return list(out)
    out = []
    for _ in range(k):
        if rng.random() < REPAIRED_SHARE or not len(ia):
            o, good = p.repair(_move(order, p.free, rng, reversal))
            if good:
                out.append(o)
            continue
        i = rng.integers(len(ia))
        o = order.copy()
        o[[ia[i], ib[i]]] = o[[ib[i], ia[i]]]
        out.append(o)
    return out


def _move(order, movable_idx, rng, reversal: bool):
    """A random swap of two movable slots, or (no fixed slots) a segment reversal."""
    o = order.copy()
    n = len(o)
    if reversal and rng.random() < 0.5:
        a, b = sorted(rng.choice(n, 2, replace=False))
        o[a : b + 1] = o[a : b + 1][::-1]
    else:
        a, b = rng.choice(movable_idx, 2, replace=False)
        o[[a, b]] = o[[b, a]]
    return o


@dataclass
class _Chains:
    """The annealing state: current orders and values of each chain, and the best."""

    cur: list
    cur_v: list
    best: np.ndarray
    best_v: float
    complete: bool = True


def _used(p) -> float:
    """The search budget spent: exact evaluations plus estimates at
    :data:`ESTIMATE_COST` per evaluation, plus the orders the screen scored by the
    reduced evaluator and the exact engine has not evaluated (an order counts once)."""
    est = p.bounds.n_estimates if p.bounds is not None else 0
    screened = p.screen.n_pending if p.screen is not None else 0  # scored, reduced only
    return p.f.n_evaluations + est / ESTIMATE_COST + screened


def _report(progress, p, used0, budget, label, best_v, phase=""):
    """Report the search's progress; a line equal to the last one is not repeated (a
    screened step that evaluates nothing new would print it again)."""
    used = int(_used(p) - used0)
    line = f"sequence {label}{phase}: {used}/{budget} evaluations, {label} objective {best_v:.4f}"
    if line == p.last_report:
        return
    p.last_report = line
    progress(min(1.0, used / budget), line)


def _proposals(p, chains, rng, m, screen, sign, reversal):
    """Each chain's ``m`` candidate moves (balanced; screened by the incremental bounds or
    the nominal objective)."""
    f = p.f
    if p.bounds is not None:
        m, screen = BOUND_KEEP, max(1, BOUND_PROPOSALS // BOUND_KEEP)
    cands, owner = [], []
    for c in range(len(chains.cur)):
        mine = _balanced_moves(p, chains.cur[c], rng, m * screen, reversal)
        cands += mine
        owner += [c] * len(mine)
    owner = np.array(owner, dtype=int)
    if screen > 1 and cands:
        pre = None
        known = np.zeros(len(cands), dtype=bool)
        if p.bounds is not None:
            pre, known = _bound_screen(p, chains, cands, owner, sign)
        else:  # the nominal objective: 1/n_draws of the cost of the perturbed one
            pre = sign * f.aggregate(f.nominal(np.array(cands)))
        keep = []
        for c in range(len(chains.cur)):
            mine = np.flatnonzero((owner == c) & ~known)
            keep.extend(mine[np.argsort(pre[mine], kind="stable")[:m]])
            keep.extend(np.flatnonzero((owner == c) & known))  # evaluated already: free
        cands = [cands[i] for i in keep]
        owner = owner[keep]
    return cands, owner


def _bound_screen(p, chains, cands, owner, sign):
    """Screening keys: the lower bound of each candidate not evaluated yet, and which
    were (those cost nothing). Returns ``(keys, known)``."""
    f = p.f
    keys = [k.tobytes() for k in canonical(np.array(cands), p.symmetries)]
    pre = np.full(len(cands), np.inf)
    known = np.array([k in f.cache if p.screen is None else p.screen.known(k) for k in keys])
    for c in range(len(chains.cur)):
        new = np.flatnonzero((owner == c) & ~known)
        if len(new):
            lb = p.bounds(chains.cur[c], np.array([cands[i] for i in new]))
            pre[new] = np.where(np.isnan(lb), np.inf, sign * lb)
    return pre, known


def _anneal(p, starts, sa_budget, rng, sign, cancel, report):
    """Simulated-annealing chains with batched evaluation; returns the :class:`_Chains`."""
    f = p.f
    used0 = _used(p)
    cur = [np.array(s) for s in starts]
    cur_v = list(f(np.array(cur)))
    i = int(np.argmin([sign * v for v in cur_v]))
    ch = _Chains(cur, cur_v, cur[i].copy(), cur_v[i])
    screen = SCREEN if f.delta is not None else 1
    reversal = len(p.free) == p.n
    t0, stall = None, 0
    while _used(p) - used0 < sa_budget and stall < 50:
        if cancel is not None and cancel.is_set():
            ch.complete = False
            break
        cands, owner = _proposals(p, ch, rng, 8, screen, sign, reversal)
        if not cands:
            stall += 1
            continue
        before = _used(p)
        vals = f(np.array(cands)) if p.screen is None else p.screen(np.array(cands))
        stall = stall + 1 if _used(p) == before else 0
        if t0 is None:
            t0 = max(float(np.median(np.abs(vals - np.array(ch.cur_v)[owner]))), 1e-6)
        temp = t0 * 0.01 ** min(1.0, (_used(p) - used0) / sa_budget)
        for c in range(len(ch.cur)):
            mine = np.flatnonzero(owner == c)
            if not len(mine):
                continue
            j = mine[np.argmin(sign * vals[mine])]
            delta = sign * (vals[j] - ch.cur_v[c])
            if delta <= 0 or rng.random() < math.exp(-delta / temp):
                if p.screen is not None:  # the exact engine confirms the accepted move
                    vals[j] = p.screen.confirm(cands[j])[0]
                if p.bounds is not None:  # the new state by a rank-r update of the old
                    p.bounds.state(cands[j], parent=ch.cur[c])
                ch.cur[c], ch.cur_v[c] = cands[j], float(vals[j])
            if sign * ch.cur_v[c] < sign * ch.best_v:
                ch.best, ch.best_v = ch.cur[c].copy(), ch.cur_v[c]
        report(ch.best_v, "")
    return ch


def _confirm(p, orders, estimates=None) -> np.ndarray:
    """Exact objectives of ``orders`` (one engine call for those not cached), shape (O,).

    An order whose exact value differs from its estimate by more than
    :data:`REANCHOR_TOL` (relative; the peak left its anchor's resonance), or that has
    no estimate, gets a fresh incremental state at its own peaks from the same call;
    the others keep the rank-r update of their parent's state (the caller's)."""
    f = p.f
    orders = np.atleast_2d(np.asarray(orders))
    keys = [k.tobytes() for k in canonical(orders, p.symmetries)]
    est = np.full(len(orders), np.nan) if estimates is None else np.asarray(estimates, float)
    known = np.array([k in f.cache for k in keys])
    near = np.abs(est - np.array([f.cache.get(k, np.nan) for k in keys]))
    fresh = ~known | ~(near <= REANCHOR_TOL * np.abs(est))
    if fresh.any():
        vals = p.bounds.fresh(orders[fresh])
        for k, v in zip(np.array(keys, dtype=object)[fresh], vals):
            if k not in f.cache:
                f.cache[k] = float(v)
                f.n_evaluations += 1
    return np.array([f.cache[k] for k in keys])


#: An estimate within this relative distance of the exact value counts as exact (the
#: chain keeps its updated state); beyond it the chain re-anchors.
REANCHOR_TOL = 1e-9


def _estimates(p, cur, cands):
    """Scores of ``cands`` near ``cur``: the exact value where cached, else the estimate
    (NaN where there is none); and which were exact."""
    keys = [k.tobytes() for k in canonical(cands, p.symmetries)]
    exact = np.array([p.f.cache.get(k, np.nan) for k in keys])
    known = ~np.isnan(exact)
    if not known.all():  # only the unknown ones are estimated (and charged)
        exact[~known] = p.bounds.estimate(cur, cands[~known])
    return exact, known


#: The estimates drive the annealing only when, on a sample of
#: :data:`TRUST_SAMPLE` balanced swaps of the first start, their median relative error
#: against the exact engine is at most this (else the bound screen of :func:`_anneal`).
#: Measured (median, objective level): 26-blade fan 7e-3 (not trusted), 92-blade lumped
#: disc 3e-4, 140 blades 1e-6.
TRUST_TOL = 1e-3
TRUST_SAMPLE = 16


def _trust_estimates(p, start, rng) -> bool:
    """Whether the incremental estimates are accurate enough here (decided once per
    problem, on swaps of the first start evaluated exactly: those stay cached)."""
    if p.bounds is None or not USE_ESTIMATES or len(p.free) < ESTIMATE_MIN_BLADES:
        return False
    if p.trust is None:
        props = _balanced_moves(p, np.array(start), rng, TRUST_SAMPLE, False)
        if not props:
            return False
        props = np.array(props)
        start = np.asarray(start)
        _confirm(p, start[None])
        est = p.bounds.estimate(start, props)
        ok = ~np.isnan(est)
        exact = p.f(props[ok])
        err = np.abs(est[ok] / exact - 1.0)
        p.trust = bool(len(err) and np.median(err) <= TRUST_TOL)
        p.trust_error = float(np.median(err)) if len(err) else None
    return p.trust


def _chain_step(p, ch, c, rng, sign, temp, reversal):
    """Chain c's proposal and Metropolis decision: ``(order, score, exact)`` or None."""
    props = _balanced_moves(p, ch.cur[c], rng, ESTIMATE_PROPOSALS, reversal)
    if not props:
        return None
    props = np.array(props)
    score, known = _estimates(p, ch.cur[c], props)
    score = np.where(np.isnan(score), np.inf * sign, score)
    j = int(np.argmin(sign * score))
    if not np.isfinite(score[j]):
        return None
    if temp[0] is None:
        fin = score[np.isfinite(score)]
        temp[0] = max(float(np.median(np.abs(fin - ch.cur_v[c]))), 1e-6)
    delta = sign * (score[j] - ch.cur_v[c])
    if delta <= 0 or rng.random() < math.exp(-delta / (temp[0] * temp[1])):
        return props[j], float(score[j]), bool(known[j])
    return None


def _anneal_estimated(p, starts, sa_budget, rng, sign, cancel, report):
    """The annealing chains of :func:`_anneal`, each step scoring
    :data:`ESTIMATE_PROPOSALS` balanced moves per chain by the incremental estimates.

    A chain takes its best-scored move by the Metropolis rule on the estimate. Moves
    that would become the new best are confirmed by the exact engine, all chains' in
    one call (:func:`_confirm`, which re-anchors a chain whose estimate was off), so
    every value the search keeps as best is the engine's; other accepted moves update
    the chain's state by a rank-r correction (refreshed from the engine every few)."""
    bnd = p.bounds
    used0 = _used(p)
    cur = [np.array(o) for o in starts]
    cur_v = list(_confirm(p, np.array(cur)))
    i = int(np.argmin([sign * v for v in cur_v]))
    ch = _Chains(cur, cur_v, cur[i].copy(), cur_v[i])
    reversal = len(p.free) == p.n
    temp, stall = [None, 1.0], 0
    while _used(p) - used0 < sa_budget and stall < STALL_STEPS:
        if cancel is not None and cancel.is_set():
            ch.complete = False
            break
        before = _used(p)
        temp[1] = 0.01 ** min(1.0, (before - used0) / sa_budget)
        moves = {c: _chain_step(p, ch, c, rng, sign, temp, reversal) for c in range(len(ch.cur))}
        moves = {c: m for c, m in moves.items() if m is not None}
        check = [c for c, (_, v, ex) in moves.items() if not ex and sign * v < sign * ch.best_v]
        for c in moves:
            if c not in check:
                bnd.state(moves[c][0], parent=ch.cur[c])
        if check:
            for c in check:  # the update first: kept unless the engine disagrees
                bnd.state(moves[c][0], parent=ch.cur[c])
            vals = _confirm(p, np.array([moves[c][0] for c in check]), [moves[c][1] for c in check])
            for c, v in zip(check, vals):
                moves[c] = (moves[c][0], float(v), True)
        for c, (o, v, ex) in moves.items():
            ch.cur[c], ch.cur_v[c] = o, v
            if ex and sign * v < sign * ch.best_v - 1e-12:
                ch.best, ch.best_v = o.copy(), v
        stall = 0 if _used(p) > before else stall + 1  # a step that scored nothing new
        report(ch.best_v, "")
    return ch


def _polish(p, best, best_v, budget, used0, rng, sign, cancel, report):
    """Steepest descent over the swap neighbourhood (512 sampled pairs for large N); at a
    swap-local optimum, one step over the larger :func:`_deep_moves` neighbourhood
    (3-cycles and insertions), then swaps again, until neither improves."""
    f = p.f
    complete, deep = True, True
    while _used(p) - used0 < budget:
        if cancel is not None and cancel.is_set():
            complete = False
            break
        cands = _swap_neighbours(p, best, rng)
        if f.delta is not None and POLISH_KEEP and len(cands) > POLISH_KEEP:
            pre = sign * f.aggregate(f.nominal(np.array(cands)))
            cands = [cands[i] for i in np.argsort(pre, kind="stable")[:POLISH_KEEP]]
        improved = False
        if cands:
            vals = _pruned(p, best, np.array(cands), sign)
            j = int(np.argmin(sign * vals))
            improved = sign * vals[j] < sign * best_v - 1e-12
        if not improved and deep:  # a swap-local optimum: the larger neighbourhood
            cands = _deep_moves(p, best, rng, int(budget - (_used(p) - used0)))
            deep = bool(len(cands))
            if deep:
                vals = _pruned(p, best, cands, sign)
                j = int(np.argmin(sign * vals))
                improved = sign * vals[j] < sign * best_v - 1e-12
                deep = improved  # after a deep step that finds nothing: stop
        if not improved:
            break
        if p.bounds is not None:
            p.bounds.state(cands[j], parent=best)
        best, best_v = np.array(cands[j]), float(vals[j])
        report(best_v, " (polish)")
    return best, best_v, complete


def _swap_neighbours(p, best, rng) -> list:
    """The swaps of two movable slots of ``best`` (512 sampled pairs beyond that many),
    each repaired to the balance limit (those that cannot be: left out)."""
    pairs = [(a, b) for i, a in enumerate(p.free) for b in p.free[i + 1 :]]
    if len(pairs) > 512:
        pairs = [pairs[i] for i in rng.choice(len(pairs), 512, replace=False)]
    cands = []
    for a, b in pairs:
        o = best.copy()
        o[[a, b]] = o[[b, a]]
        o, ok = p.repair(o)
        if ok:
            cands.append(o)
    return cands


#: The deep polish step (:func:`_deep_moves`) evaluates at most this many moves (a
#: sample beyond; every 3-cycle and insertion up to about 14 movable blades) ...
DEEP_MOVES = 1024
#: ... and runs only up to this many movable blades (above, the swap polish alone: the
#: 26-blade example's search, measured before this step existed, is unchanged).
DEEP_MAX_BLADES = 16


def _deep_moves(p, order, rng, room) -> np.ndarray:
    """The 3-cycles and insertions of the movable slots of ``order`` within the balance
    limit (not repaired), shape (C, N): at most ``min(DEEP_MOVES, room)``, sampled.

    A 3-cycle moves the blades of slots (a, b, c) to (b, c, a) or (c, a, b); an insertion
    takes the blade of slot a out and puts it in slot b, the blades between shifting by
    one slot (a and b at least 3 slots apart: nearer, it is a swap or a 3-cycle; among
    the movable slots only, so fixed slots keep their blades). Up to
    :data:`DEEP_MOVES` moves all are generated, beyond that a random sample of them."""
    free = np.asarray(p.free)
    m = len(free)
    cap = min(DEEP_MOVES, int(room))
    if m < 4 or m > DEEP_MAX_BLADES or cap <= 0:
        return np.empty((0, p.n), dtype=int)
    tri = np.array(list(itertools.combinations(range(m), 3)))
    ins = np.argwhere(np.abs(np.subtract.outer(np.arange(m), np.arange(m))) > 2)
    n_moves = 2 * len(tri) + len(ins)
    pick = np.arange(n_moves)
    if n_moves > 4 * cap:  # large N: a sample of the moves before building them
        pick = np.sort(rng.choice(n_moves, 4 * cap, replace=False))
    base = np.asarray(order)[free]
    moved = np.repeat(base[None, :], len(pick), axis=0)
    cyc = pick[pick < 2 * len(tri)]
    t = tri[cyc % len(tri)]
    src = np.where((cyc < len(tri))[:, None], t[:, [1, 2, 0]], t[:, [2, 0, 1]])
    moved[np.arange(len(t))[:, None], t] = base[src]
    i, j = ins[pick[len(t) :] - 2 * len(tri)].T[:, :, None]  # (I, 1) each
    k = np.arange(m)[None, :]
    # insertion a -> b: the slots between shift by one towards a, slot b takes a's blade
    src = k + ((i < j) & (k >= i) & (k < j)) - ((i > j) & (k > j) & (k <= i))
    moved[len(t) :] = base[np.where(k == j, i, src)]
    out = np.repeat(np.asarray(order)[None, :], len(moved), axis=0)
    out[:, free] = moved
    if math.isfinite(p.eff):
        out = out[np.abs(unbalance(p.w, out, p.disc)) <= p.eff]
    if len(out) > cap:
        out = out[np.sort(rng.choice(len(out), cap, replace=False))]
    return out


#: Candidates evaluated exactly per batch of the pruned polish.
PRUNE_BATCH = 8
#: A bound counts as above an exact value only beyond this relative margin (the exact
#: engine's own peak accuracy, a few 1e-10).
PRUNE_MARGIN = 1e-8


def _pruned(p, cur, cands, sign) -> np.ndarray:
    """Objective of ``cands``; with the incremental bounds (minimising), only of those
    that can still beat the best evaluated one (the others: +inf).

    Best-first by lower bound: the candidates are evaluated exactly in batches in
    ascending bound order until the next bound is above the lowest exact value found, so
    the lowest value is the one a full evaluation gives.
    """
    if p.screen is not None:  # reduced, the best few confirmed by the exact engine
        return p.screen.pruned(p.bounds, cur, cands, sign, PRUNE_BATCH, PRUNE_MARGIN)
    if p.bounds is None or sign < 0:
        return p.f(cands)
    lb = p.bounds(cur, cands)
    lb = np.where(np.isnan(lb), -np.inf, lb)
    order = np.argsort(lb, kind="stable")
    vals = np.full(len(cands), np.inf)
    low = np.inf
    for k in range(0, len(order), PRUNE_BATCH):
        idx = order[k : k + PRUNE_BATCH]
        if lb[idx[0]] > low * (1.0 + PRUNE_MARGIN):
            break
        vals[idx] = p.f(cands[idx])
        low = min(low, float(vals[idx].min()))
    return vals


def _search(p: _Problem, starts, budget, seed, sign, progress, cancel, label):
    """One round: simulated annealing chains, then a swap-neighbourhood descent;
    minimises ``sign * f``. Returns ``(canonical order, value, complete)``."""
    rng = np.random.default_rng(seed)
    f = p.f
    if len(p.free) < 2:
        o = starts[0]
        return o, float(f(o)[0]), True
    used0 = _used(p)

    def report(best_v, phase):
        _report(progress, p, used0, budget, label, best_v, phase)

    anneal = _anneal_estimated if _trust_estimates(p, starts[0], rng) else _anneal
    ch = anneal(p, starts, SA_SHARE * budget, rng, sign, cancel, report)
    best, best_v, complete = ch.best, ch.best_v, ch.complete
    if complete:
        best, best_v, complete = _polish(p, best, best_v, budget, used0, rng, sign, cancel, report)
    return canonical(best, p.symmetries), float(best_v), complete


def _kick(p, order, rng, n_swaps):
    """``order`` after ``n_swaps`` random swaps of movable slots, repaired to the limit."""
    o = order.copy()
    for _ in range(n_swaps):
        a, b = rng.choice(p.free, 2, replace=False)
        o[[a, b]] = o[[b, a]]
    return p.repair(o)


def _search_budget(n_blades: int) -> int:
    """Order evaluations of one search (best or worst) at ``effort = 1``:
    ``max(EVALS_PER_BLADE * N, MIN_SEARCH_EVALS)`` (small discs get more restarts)."""
    return max(EVALS_PER_BLADE * int(n_blades), MIN_SEARCH_EVALS)


def _more_rounds(p, used0, r, effort, added) -> bool:
    """Whether :func:`_search_rounds` runs round ``r``: with :data:`FILL_BUDGET` while the
    evaluations stay below ``effort * _search_budget(N)`` and the last round found new
    orders; else for ``floor(effort)`` rounds."""
    if not FILL_BUDGET:
        return r < max(1, int(math.floor(effort)))
    return added > 0 and _used(p) - used0 < effort * _search_budget(p.n)


def _search_rounds(p, starts, effort, seed, stream, sign, progress, cancel, label):
    """Rounds of :func:`_search` (see :func:`_more_rounds`), the best kept.

    Round 0 is the search of budget ``min(effort, 1) * EVALS_PER_BLADE * N``; round
    r >= 1 starts from the best so far kicked by a few random swaps and from fresh random
    balanced orders, on its own seed stream, with the same budget. The rounds do not
    depend on the effort (from effort 1 on), so those of effort k are the first of any
    larger effort: more effort never returns a worse order on the same seed.
    """
    ss = np.random.SeedSequence
    budget = max(int(min(effort, 1.0) * EVALS_PER_BLADE * p.n), 10)
    used0 = _used(p)
    best, best_v, complete = _search(
        p, starts, budget, ss([seed, stream]), sign, progress, cancel, label
    )
    r, added = 1, _used(p) - used0
    while complete and _more_rounds(p, used0, r, effort, added):
        rng = np.random.default_rng(ss([seed, stream, r, 1]))
        kicks = [_kick(p, best, rng, max(2, p.n // 6))[0] for _ in range(2)]
        fresh = [p.repair(p.random_order(rng))[0] for _ in range(2)]
        cand = [o for o in kicks + fresh if abs(p.unbalance(o)) <= p.eff] or [best]
        before = _used(p)
        o, v, complete = _search(
            p, cand, budget, ss([seed, stream, r]), sign, progress, cancel, f"{label} {r + 1}"
        )
        r, added = r + 1, _used(p) - before
        if sign * v < sign * best_v - 1e-12:
            best, best_v = o, v
    return best, best_v, complete


def _disc_complex(disc_unbalance) -> complex:
    if isinstance(disc_unbalance, complex):
        return disc_unbalance
    if np.isscalar(disc_unbalance):
        return complex(float(disc_unbalance))
    mag, ang = disc_unbalance
    return complex(mag * np.exp(1j * np.deg2rad(ang)))


def _noop(fraction, message):
    pass


def _check_inputs(model, blades, engine_orders, objective, effort, seed):
    """The blade set, engine orders and objective of a :func:`sequence` call, checked."""
    if not isinstance(blades, BladeSet):
        blades = read_blades(blades, model.n_blades)
    if blades.n_blades != model.n_blades:
        raise ValueError(
            f"blades: {blades.n_blades} blades, but the model has n_blades = {model.n_blades}"
        )
    eos = [int(engine_orders)] if np.isscalar(engine_orders) else [int(e) for e in engine_orders]
    if objective is None:
        objective = _objectives.Perturbed(n=20, range=0.005, seed=seed, statistic="mean")
    if not (isinstance(effort, (int, float)) and effort > 0):
        raise ValueError(f"effort must be a number > 0, got {effort!r}")
    return blades, eos, objective


def _balanced_problem(model, blades, eos, objective, band, limit, disc, uncertainty, seed, unit):
    """The :class:`_Problem` and its best balance-only order, or ValueError when the
    limit is unreachable."""
    fixed = bool((blades.fixed_slots >= 0).any())
    sym = exploited_symmetries(model, eos, fixed=fixed, disc=disc)
    if limit is not None and blades.moment_weights is None:
        raise ValueError("balance_limit: the blade set has no moment_weight column")
    margin = weight_margin(blades.weights, uncertainty)
    if limit is not None and limit - margin <= 0:
        raise ValueError(
            f"balance_limit: {limit:g} {unit} is unreachable: the "
            f"moment-weight uncertainty alone needs a margin of {margin:.4g}"
        )
    p = _Problem(model, blades, eos, objective, band, limit, disc, margin, sym)
    ss = np.random.SeedSequence
    bal, bal_u = balance_search(
        p.w, p.base, disc, p.movable, restarts=8, seed=ss([seed, _STREAM_BALANCE])
    )
    if bal_u > p.eff:
        raise ValueError(
            f"balance_limit: {limit:g} {unit} is unreachable: the best "
            f"balanced order found has |U| = {bal_u:.4g}"
            + (f" (limit less the weight-uncertainty margin {margin:.4g})" if margin else "")
        )
    return p, bal, bal_u


def _exact_budget(p, effort) -> int:
    """Distinct feasible orders an enumeration may evaluate at ``effort``:
    ``effort * EXACT_PER_BLADE * N / n_draws`` (``n_draws`` = 1 for a nominal objective)."""
    draws = 1 if p.f.delta is None else len(p.f.delta)
    return int(effort * EXACT_PER_BLADE * p.n / draws)


def _extremes(p, bal, seed, exact_effort, worst, progress, cancel, effort):
    """Best (and worst) order: by enumeration when the feasible orders fit the budget
    (:func:`_exact_budget` at ``exact_effort``), else by :func:`_search_rounds` at
    ``effort``. Returns ``(best, worst or None, complete, exact)``."""
    ss = np.random.SeedSequence
    rng = np.random.default_rng(ss([seed, _STREAM_EXACT]))
    pruned_budget = int(exact_effort * PRUNED_PER_BLADE * p.n)
    plan = exact_plan(p, _exact_budget(p, exact_effort), rng, pruned_budget, not worst)
    exact = {
        "method": "enumeration" if plan.enumerate else "search",
        "n_distinct": int(plan.n_distinct),
        "n_feasible": plan.n_feasible,
        "budget": plan.budget,
        "reason": plan.reason,
        "gap": None,
    }
    if plan.pruned:
        return _pruned_extremes(p, bal, seed, worst, progress, cancel, effort, rng, exact)
    if plan.enumerate:
        b, w, b_v, w_v, n_done, complete = enumerate_extremes(p, progress, cancel)
        exact.update({"optimal": complete, "best": b_v, "worst": w_v, "n_evaluated": n_done})
        exact["gap"] = 0.0 if complete else None
        if b is not None:
            return b, (w if worst else None), complete, exact
        exact["optimal"] = False  # cancelled before the first batch: fall back to balance
        return bal, None, False, exact
    rng = np.random.default_rng(ss([seed, _STREAM_BEST, 0]))
    starts = [bal] + [p.repair(p.random_order(rng))[0] for _ in range(3)]
    starts = [s for s in starts if abs(p.unbalance(s)) <= p.eff] or [bal]
    best, _, complete = _search_rounds(
        p, starts, effort, seed, _STREAM_BEST, 1.0, progress, cancel, "best"
    )
    worst_order = None
    if worst:
        worst_order, _, ok = _search_rounds(
            p, starts, effort, seed, _STREAM_WORST, -1.0, progress, cancel, "worst"
        )
        complete = complete and ok
    exact["optimal"] = False
    return best, worst_order, complete, exact


def _pruned_extremes(p, bal, seed, worst, progress, cancel, effort, rng, exact):
    """:func:`_extremes` by a bound-pruned enumeration (the best proven; the worst, when
    asked for, searched: a lower bound cannot prune for the highest objective)."""
    b, b_v, n_feas, n_exact, complete = pruned_best(
        p, bal, float(p.f(bal)[0]), rng, progress, cancel
    )
    exact.update(
        {
            "method": "pruned enumeration",
            "n_feasible": int(n_feas) if complete else None,
            "n_evaluated": int(n_exact),
            "optimal": bool(complete),
            "best": float(b_v),
            "worst": None,
            "gap": 0.0 if complete else None,
        }
    )
    worst_order = None
    if worst and complete:
        ss = np.random.SeedSequence
        wrng = np.random.default_rng(ss([seed, _STREAM_BEST, 0]))
        starts = [bal] + [p.repair(p.random_order(wrng))[0] for _ in range(3)]
        starts = [s for s in starts if abs(p.unbalance(s)) <= p.eff] or [bal]
        worst_order, _, complete = _search_rounds(
            p, starts, effort, seed, _STREAM_WORST, -1.0, progress, cancel, "worst"
        )
    return canonical(b, p.symmetries), worst_order, complete, exact


def _random_baseline(p, n_random, seed, progress, cancel):
    """Random orders repaired to the limit: ``(values (K,), orders (K, N), n_fail, complete)``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, _STREAM_RANDOM]))
    vals, orders, chunk, n_fail = [], [], [], 0
    complete = True
    progress(None, f"sequence random baseline: 0/{n_random} orders")
    for i in range(n_random):
        if cancel is not None and cancel.is_set():
            complete = False
            break
        o, ok = p.repair(p.random_order(rng))
        if ok:
            chunk.append(o)
        else:
            n_fail += 1
        if len(chunk) == 500 or (i == n_random - 1 and chunk):
            vals.extend(p.f.aggregate(p.f.per_eo(np.array(chunk))))
            orders.extend(chunk)
            chunk = []
            progress(None, f"sequence random baseline: {i + 1}/{n_random} orders")
    orders = np.array(orders, dtype=int).reshape(-1, p.n)
    return np.array(vals, dtype=float), orders, n_fail, complete


def _percentile_interval(rnd) -> None:
    """Add the 95 % Wilson interval of the recommendation's percentile among the random
    orders (``percentile_ci95``, percentile points), in place."""
    if rnd.get("n") and "percentile" in rnd:
        k = rnd["percentile"] * rnd["n"] / 100.0
        lo, hi = (100.0 * x for x in wilson(k, rnd["n"]))
        pct = rnd["percentile"]
        rnd["percentile_ci95"] = [min(lo, pct), max(hi, pct)]  # rounding at 0 and 100


def _random_figures(rand_vals, n_fail, objective_value) -> dict:
    rnd = {
        "n": int(len(rand_vals)),
        "not_repairable": int(n_fail),
        "repaired": "each random order repaired to the balance limit by greedy swaps "
        "(random orders almost never meet a tight limit)",
    }
    if len(rand_vals):
        rnd.update(
            {
                "percentile": float(100.0 * np.mean(rand_vals < objective_value)),
                "p5": float(np.percentile(rand_vals, 5)),
                "p50": float(np.percentile(rand_vals, 50)),
                "p95": float(np.percentile(rand_vals, 95)),
                "min": float(rand_vals.min()),
                "max": float(rand_vals.max()),
            }
        )
    return rnd


def sequence(
    model,
    blades,
    engine_orders,
    *,
    objective=None,
    band=None,
    balance_limit=None,
    disc_unbalance=(0.0, 0.0),
    moment_weight_uncertainty=0.0,
    seed=0,
    effort=1.0,
    worst=False,
    n_random=None,
    moment_weight_unit="g*mm",
    progress=None,
    cancel=None,
    exact=True,
) -> SequenceResult:
    """Recommend the slot of each measured blade: the lowest robust response within the
    balance limit (and, with ``worst=True``, the highest too).

    Parameters
    ----------
    model : BladedDiscModel
        Its ``n_blades`` must equal the number of blades.
    blades : BladeSet or path
        The measured blades (a path is read with :func:`read_blades`).
    engine_orders : int or list of int
    objective : objectives.Nominal or objectives.Perturbed, optional
        Default: the mean over 20 draws of ``U(-0.005, 0.005)`` added to each blade's
        deviation (measurement error, seeded from ``seed``; it generalises to fresh draws).
    band : (float, float), optional
        Excitation band (model frequency unit).
    balance_limit : float, optional
        Hard limit on the residual unbalance ``|U|`` (moment-weight unit); default: none.
    disc_unbalance : (magnitude, angle_deg) or complex
        The disc's own unbalance, added to the blades'.
    moment_weight_uncertainty : float
        Relative error ``U(-u, u)`` of each measured moment weight; the search keeps
        ``|U|`` below the limit less the 95 % margin of :func:`weight_margin`.
    seed : int
    effort : float
        At most ``effort * EXACT_PER_BLADE * N / n_draws`` distinct feasible orders: all
        evaluated (proven optimal); else, for a nominal objective on a model of the
        incremental evaluator, at most ``effort * PRUNED_PER_BLADE * N`` of them: a
        bound-pruned enumeration (the best proven; also first, from
        ``PRUNED_PREFER`` feasible orders, when no worst is asked for); else
        :func:`_search_rounds` (``floor(effort)`` rounds).
    worst : bool
        Also search the worst balanced order.
    n_random : int, optional
        Random balanced orders of the ``random`` baseline (default :data:`N_RANDOM`,
        :data:`N_RANDOM_LARGE` above 26 blades).
    moment_weight_unit : str
        Only labels the figures.
    progress : callable(fraction, message), optional
    cancel : threading.Event-like, optional
        When set, the best order so far is returned (``complete=False``).
    exact : bool
        False: always search, never enumerate (to measure the search).

    Returns
    -------
    SequenceResult
    """
    progress = progress or _noop
    blades, eos, objective = _check_inputs(model, blades, engine_orders, objective, effort, seed)
    p, bal, bal_u = _balanced_problem(
        model, blades, eos, objective, band, balance_limit, _disc_complex(disc_unbalance),
        moment_weight_uncertainty, seed, moment_weight_unit,
    )  # fmt: skip
    progress(0.0, f"sequence: {p.n} blades, best balance |U| = {bal_u:.4g} {moment_weight_unit}")
    best, worst_order, complete, exact = _extremes(
        p, bal, seed, effort if exact else 0.0, worst, progress, cancel, effort
    )
    n_searched = int(p.f.n_evaluations)  # the searches' (the baselines' not counted)
    exact["estimates"] = int(p.bounds.n_estimates) if p.bounds is not None else 0
    exact["cost"] = float(_used(p))
    exact["estimate_error"] = p.trust_error
    exact["reduced"] = int(p.screen.n_reduced) if p.screen is not None else 0
    if n_random is None:
        n_random = N_RANDOM if p.n <= LARGE_DISC else N_RANDOM_LARGE
    rand = _random_baseline(p, n_random, seed, progress, cancel)
    progress(None, "sequence validation: fresh draws, baselines, why")
    res = _assemble(p, blades, best, canonical(bal, p.symmetries), worst_order, rand, objective)
    _percentile_interval(res["baselines"]["random"])
    eff = None if balance_limit is None else float(p.eff)
    return SequenceResult(
        **res, complete=complete and rand[3], balance_limit=balance_limit, effective_limit=eff,
        evaluations=n_searched, moment_weight_unit=moment_weight_unit, seed=int(seed),
        effort=float(effort), optimal=bool(exact.pop("optimal")), exact=exact,
    )  # fmt: skip


def _assemble(p, blades, best, bal, worst_order, rand, objective) -> dict:
    """The result's figures: baselines, out-of-sample validation, and the order the
    sheet gives (balance-only when the searched order is not better with 80 %)."""
    rand_vals, rand_orders, n_fail, finished = rand
    fig = p.figures(best)
    validation = None  # an interrupted run returns at once, without the checks
    if finished:
        validation = validate(p, best, bal, rand_orders, objective, _objective_seed(objective))
    baselines = {
        "as_listed": p.figures(p.listed),
        "balance_only": p.figures(bal),
        "random": _random_figures(rand_vals, n_fail, fig["objective"]),
    }
    searched = None
    rejected = validation is not None and not validation["better_than_balance_only"]
    if rejected and not np.array_equal(best, bal):
        searched, fig, best = fig, baselines["balance_only"], bal
    u = p.unbalance(best)
    return dict(
        order=fig["order"],
        objective=fig["objective"],
        nominal_amplification=fig["nominal_amplification"],
        unbalance=fig["unbalance"],
        baselines=baselines,
        worst=None if worst_order is None else p.figures(worst_order),
        deviations=[float(x) for x in blades.deviations[best]],
        moment_weights=[float(x) for x in blades.weights[best]],
        unbalance_angle_deg=float(np.degrees(np.angle(u))),
        symmetries=sorted(p.symmetries),
        engine_orders=list(p.eos),
        objective_name=objective.name,
        validation=validation,
        recommended="searched" if searched is None else "balance_only",
        searched=searched,
        why=explain(p, best, blades.serials) if finished else None,
    )


def _objective_seed(objective) -> int:
    """The objective's seed (0 for a nominal objective), recorded with the validation."""
    return int(getattr(objective, "seed", 0))


def worst_arrangement(
    model, deviations, engine_order, *, n=100, seed=0, starts=4, budget=None, band=None
):
    """The worst order of a pattern's blades, searched (not sampled).

    The rearrangement counterpart of :class:`objectives.WorstCase`: the order of the
    same blades with the highest nominal AF at one engine order, by the sequencing
    search (annealing with swap moves, then a swap descent; no balance limit), started
    from the ``starts`` worst of the ``n`` random rearrangements that
    ``objectives.Permuted(n, seed=seed)`` draws, so it is never below that sampled worst.
    When the distinct orders (after the model's symmetries) number at most
    ``max(budget, WORST_ENUMERATE)``, every one is evaluated instead and the worst is
    proven.

    Parameters
    ----------
    model : BladedDiscModel
    deviations : array_like, shape (N,)
        The pattern's blade deviations (fractions), in slot order.
    engine_order : int
    n, seed : int
        The draws of ``objectives.Permuted``.
    starts : int
        Searches start from this many of the worst draws.
    budget : int, optional
        Order evaluations (default ``20 * N``).
    band : (float, float), optional

    Returns
    -------
    worst : float
        The highest AF found (>= ``sampled``).
    sampled : float
        The worst AF of the ``n`` draws.
    order : ndarray of int, shape (N,)
        The worst order found: slot j gets the pattern's blade ``order[j]``.
    """
    d = np.asarray(deviations, dtype=float)
    nb = len(d)
    if nb != model.n_blades:
        raise ValueError(f"deviations: {nb} blades, but the model has n_blades = {model.n_blades}")
    blades = BladeSet(
        serials=tuple(f"{j:05d}" for j in range(nb)),
        deviations=d,
        moment_weights=None,
        fixed_slots=np.full(nb, -1),
        listed_order=np.arange(nb),
    )
    eos = [int(engine_order)]
    sym = exploited_symmetries(model, eos)
    p = _Problem(model, blades, eos, _objectives.Nominal(), band, None, 0j, 0.0, sym)
    draws = _objectives.Permuted(n=n, seed=seed).draws(nb)
    values = p.f(draws)
    sampled = float(values.max())
    first = draws[np.argsort(-values, kind="stable")[: max(1, min(starts, n))]]
    budget = 20 * nb if budget is None else int(budget)
    if n_distinct(nb, sym) <= max(budget, WORST_ENUMERATE):
        _, order, _, worst, _, _ = enumerate_extremes(p)
        return max(float(worst), sampled), sampled, np.asarray(order)
    order, worst, _ = _search(p, list(first), budget, seed, -1.0, _noop, None, "worst")
    return max(worst, sampled), sampled, np.asarray(order)


#: :func:`worst_arrangement` evaluates every distinct order when there are at most this
#: many (8 blades under rotation and reflection: 2,520), so its worst is proven there; a
#: search of 20 N orders found the exhaustive worst of an 8-blade lumped disc in only 9
#: of 18 seeded cases.
WORST_ENUMERATE = 5040
