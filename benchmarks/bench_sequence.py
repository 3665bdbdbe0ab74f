"""Blade-assembly sequencing: speed and quality (``patopt sequence``).

    python benchmarks/bench_sequence.py [--convergence] [--skip-92] [--effort] [--hit-rate]
        [--quick] [--default-path] [--speed] [--former]
    python benchmarks/bench_sequence.py --speed-only [--sizes 26,92,140] [--cap SECONDS]
        [--former-scoring]

``--former`` runs the ``--speed`` items a second time with the incremental estimates
switched on (``patopt.sequencing.search.USE_ESTIMATES = True``; the default is the
bound screen, every kept candidate evaluated exactly), in the same process.

1. The shipped example (configs/sequence_example.toml, 26 measured blades, worst of 20
   +-0.5 % perturbations, 3, 6 and 13EO, balance limit 50 g*mm): wall and CPU time,
   the recommendation against the as-listed, balance-only and 1,000 random balanced
   orders, and the worst balanced order (``--worst``).
2. 92 blades (a 92-blade lumped disc, same parameters; nominal AF, 3 EOs): wall time
   and the best and worst balanced orders.
3. Balance only, 40 blades: residual |U| and time of the pairwise-swap search, and its
   ratio to the classic fixed-opposition heuristic.
4. ``--convergence``: the 26-blade example from three seeds at effort 1 against one run at
   effort 10: the gap in per cent (the issue asks for <= 1 %).
5. ``--effort``: the quality/time curve of the example and of an untuned set over effort
   0.5, 1, 2, 5, 10 (best search only, default objective: distinct orders evaluated,
   searched objective, wall and CPU time, load).
6. ``--hit-rate`` (``--hit-only``: this alone, see its block for the options): search
   (never enumerating; ``--default-path``: the default, which enumerates where the
   feasible orders fit the budget, fully or bound-pruned) against enumeration at N = 9, 10,
   11, 12 (``--quick``: N = 9 only), blade sets 10-14 x 5 seeds, free and under a tight
   limit (the 3 % quantile of |U| over random orders: about 3 % of orders feasible): how
   often the search at default effort finds the proven best, and the mean and largest
   gap. The truths are read from ``benchmarks/data/sequence_truth.json`` (committed;
   ``benchmarks/sequence_truth.py`` computes missing ones); a set without one is left
   out of its cell.
8. ``--speed`` (``--speed-only``: this alone): 26, 92 and 140 blades (the perturbed
   default objective, mean of 20 draws, 3 EOs; best with every baseline and the
   out-of-sample validation) at default effort against the targets 5 s, 30 s and 60 s,
   end to end (wall, CPU, load, the search and the rest separately; a run is cancelled
   after ``--cap`` seconds, default 600), beside the former 26-blade figure, and the
   engine's cost per (order, draw) pattern: the former full engine against the AF-only
   path on the same patterns. ``--former-scoring`` first runs each size with the former
   scoring path patched in (:class:`_FormerScoring`), in the same process.
7. Out of sample (always, from 1.): the recommendation, balance-only and the random
   median re-scored on 10 fresh draw sets.
10. ``--screen`` (alone): the reduced evaluator of :mod:`patopt.sequencing.screen`
   against the exact engine (error, cost per order), the best search with the screen off
   and on (objective, exact and reduced evaluations, CPU, wall), and the hit rate with
   it off and on (see the section at the end of this file).

Times are wall-clock on a shared machine (the CPU time is printed too).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

import objectives
import patopt
from patopt.config import load_config
from patopt.sequencing import (
    balance_search,
    blade_set,
    fixed_opposition,
    read_blades,
    unbalance,
)

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from make_sequence_blades import make_blades  # noqa: E402
from sequence_truth import TRUTH_FILE, small_case  # noqa: E402
from sequence_truth import key as truth_key  # noqa: E402
from sequence_truth import load as truth_load  # noqa: E402


def _timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def _blades(n, seed=2026):
    rows = make_blades(n, seed)
    table = [
        (i + 2, {"serial": s, "frequency": str(f), "moment_weight": str(w)})
        for i, (s, f, w) in enumerate(rows)
    ]
    return blade_set(table, n)


def example(worst=True):
    cfg = load_config(ROOT / "configs" / "sequence_example.toml")
    blades = read_blades(ROOT / "configs" / "sequence_blades.csv", 26)
    seq = cfg.raw["sequence"]
    obj = objectives.Perturbed(n=20, range=seq["frequency_uncertainty"], seed=seq["seed"])
    patopt.forced_response(cfg.model, blades.deviations, [3])  # compile
    res, wall, cpu = _timed(
        lambda: patopt.sequence(
            cfg.model,
            blades,
            cfg.engine_orders,
            objective=obj,
            balance_limit=seq["balance_limit"],
            seed=seq["seed"],
            worst=worst,
        )
    )
    b = res.baselines
    print(f"1. 26 blades, worst-of-20, 3 EOs{' (best and worst)' if worst else ''}:")
    print(f"   {wall:.1f} s wall, {cpu:.1f} s CPU, {res.evaluations} orders evaluated")
    print(
        f"   recommended {res.objective:.4f} (|U| {res.unbalance:.3g} g*mm); as listed "
        f"{b['as_listed']['objective']:.4f} (|U| {b['as_listed']['unbalance']:.4g}); balance "
        f"only {b['balance_only']['objective']:.4f} (|U| {b['balance_only']['unbalance']:.3g})"
    )
    r = b["random"]
    print(
        f"   gain over as listed {100 * (1 - res.objective / b['as_listed']['objective']):.1f} %,"
        f" over balance only {100 * (1 - res.objective / b['balance_only']['objective']):.1f} %;"
        f" random balanced orders 5/50/95 % {r['p5']:.4f} / {r['p50']:.4f} / {r['p95']:.4f},"
        f" recommendation at percentile {r['percentile']:.1f} (min of 1000 random"
        f" {r['min']:.4f})"
    )
    out_of_sample(res)
    if res.worst:
        nom = res.worst["nominal_amplification"]
        ratio = res.worst["objective"] / res.objective
        print(
            f"   worst balanced order {res.worst['objective']:.4f} (nominal AF max "
            f"{max(nom.values()):.4f}); ratio worst/best {ratio:.2f}"
        )
    return res


def ninety_two():
    m = patopt.LumpedDisc(
        n_blades=92,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=0.02,
        loss_factor=0.003,
    )
    blades = _blades(92)
    patopt.forced_response(m, blades.deviations, [3])
    res, wall, cpu = _timed(
        lambda: patopt.sequence(
            m,
            blades,
            [3, 6, 13],
            objective=objectives.Nominal(),
            balance_limit=50.0,
            seed=1,
            worst=True,
        )
    )
    print("2. 92 blades, nominal AF, 3 EOs, best and worst:")
    print(
        f"   {wall:.1f} s wall, {cpu:.1f} s CPU, {res.evaluations} orders evaluated; best "
        f"{res.objective:.4f}, worst {res.worst['objective']:.4f}, balance only "
        f"{res.baselines['balance_only']['objective']:.4f}, random 50 % "
        f"{res.baselines['random']['p50']:.4f} (Whitehead bound {patopt.whitehead_bound(92):.2f})"
    )


def balance_only():
    blades = _blades(40)
    w = blades.weights
    balance_search(w, np.arange(40), restarts=1)  # warm up
    reps = 5
    t, c = time.perf_counter(), time.process_time()
    for _ in range(reps):
        order, residual = balance_search(w, np.arange(40), seed=0)
    dt = (time.perf_counter() - t) / reps
    dc = (time.process_time() - c) / reps
    fo = abs(unbalance(w, fixed_opposition(w)))
    rnd = np.median(
        np.abs(
            unbalance(w, np.array([np.random.default_rng(k).permutation(40) for k in range(1000)]))
        )
    )
    print(
        f"3. balance only, 40 blades (moment weights 1.6e5 g*mm, scatter 640): |U| "
        f"{residual:.3g} g*mm in {1e3 * dt:.1f} ms ({1e3 * dc:.1f} ms CPU); fixed opposition "
        f"{fo:.1f} g*mm (ratio {fo / residual:.0f}); random median {rnd:.0f}"
    )


def convergence():
    cfg = load_config(ROOT / "configs" / "sequence_example.toml")
    blades = read_blades(ROOT / "configs" / "sequence_blades.csv", 26)
    seq = cfg.raw["sequence"]
    obj = objectives.Perturbed(n=20, range=seq["frequency_uncertainty"], seed=seq["seed"])

    def run(seed, effort):
        return patopt.sequence(
            cfg.model,
            blades,
            cfg.engine_orders,
            objective=obj,
            balance_limit=seq["balance_limit"],
            seed=seed,
            effort=effort,
            n_random=0,
        )

    ref, wall, _ = _timed(lambda: searched(run(99, 10.0)))
    vals = [searched(run(s, 1.0)) for s in (1, 2, 3)]
    gaps = [100 * (v / ref - 1) for v in vals]
    print(
        f"4. convergence: effort 10 -> {ref:.4f} ({wall:.0f} s); effort 1, seeds 1-3 -> "
        + ", ".join(f"{v:.4f}" for v in vals)
        + "; gaps "
        + ", ".join(f"{g:+.2f} %" for g in gaps)
    )


def searched(res) -> float:
    """The searched order's objective (also when balance-only is recommended instead)."""
    return (res.searched or {"objective": res.objective})["objective"]


def out_of_sample(res):
    v = res.validation

    def f(x):
        return f"{x['mean']:.4f} [{x['ci95'][0]:.4f}, {x['ci95'][1]:.4f}]"

    pb, pr = v["p_beats_balance_only"], v["p_beats_random_median"]
    print(
        f"   out of sample ({v['n_sets']} sets x {v['n_draws']} fresh draws): searched "
        f"{f(v['recommended'])}, balance only {f(v['balance_only'])}, random median "
        f"{f(v['random_median'])}; percentile {v['percentile']['mean']:.1f} (in sample "
        f"{res.baselines['random']['percentile']:.1f}); P(beats balance only) "
        f"{100 * pb['p']:.0f} % [{100 * pb['ci95'][0]:.0f}, {100 * pb['ci95'][1]:.0f}], "
        f"P(beats random median) {100 * pr['p']:.0f} %; sheet gives: {res.recommended}"
    )
    print("   former: no out-of-sample figure (in-sample percentile 0 reported as the result)")


def effort_curve(efforts=(0.5, 1, 2, 5, 10)):
    cfg = load_config(ROOT / "configs" / "sequence_example.toml")
    seq = cfg.raw["sequence"]
    for label, blades in (
        ("the example", read_blades(ROOT / "configs" / "sequence_blades.csv", 26)),
        ("an untuned set (make_sequence_blades seed 77)", _blades(26, 77)),
    ):
        _effort_rows(cfg, seq, blades, label, efforts)
    print("   former: effort 1, 10 and 10^6 all stopped after about 820 orders, same objective")


def _effort_rows(cfg, seq, blades, label, efforts):
    """One line per effort: the best search alone (no random baseline), the default
    objective (mean of 20 draws), seed 2026."""
    print(f"5. effort on {label} (seed 2026, mean of 20 draws, best search only):")
    patopt.forced_response(cfg.model, blades.deviations, [3])  # compile
    for e in efforts:
        obj = objectives.Perturbed(
            n=20, range=seq["frequency_uncertainty"], seed=seq["seed"], statistic="mean"
        )
        res, wall, cpu = _timed(
            lambda obj=obj, e=e: patopt.sequence(
                cfg.model,
                blades,
                cfg.engine_orders,
                objective=obj,
                balance_limit=seq["balance_limit"],
                seed=seq["seed"],
                effort=e,
                n_random=0,
            )
        )
        print(
            f"   effort {e:g}: objective {searched(res):.6f}, {res.evaluations} orders "
            f"evaluated (cost {res.exact['cost']:.0f}), {wall:.0f} s wall, {cpu:.0f} s CPU, "
            f"load {os.getloadavg()[0]:.1f}",
            flush=True,
        )


def _small(n, k):
    """The hit-rate blade set k at N = n (:func:`sequence_truth.small_case`)."""
    return small_case(n, k)


def _truth(n, k, tight):
    """The enumerated truth of blade set k at N = n (free or tight) from the committed
    :data:`sequence_truth.TRUTH_FILE`, or None when it was never computed there
    (``python benchmarks/sequence_truth.py N:free|tight:K0-K1`` computes it)."""
    return truth_load()["cases"].get(truth_key(n, k, tight))


def hit_rate(sizes=(9, 10, 11, 12), n_sets=5, n_seeds=5, first_set=10, exact=False, limits=None):
    """The search (``exact=False``: never enumerating) or the default path (``exact=True``:
    enumerating, fully or bound-pruned, where :func:`patopt.sequencing.exact.plan` says)
    at default effort against the committed truths; a cell without a truth for a set
    leaves that set out. ``limits``: the cells (False: free, True: tight; default both)."""
    what = "the default path" if exact else "the search alone (never enumerating)"
    print(f"6. {what} vs enumeration (lumped disc, coupling 0.05, 2 and 3EO, nominal AF):")
    print(f"   blade sets {first_set}..{first_set + n_sets - 1} (small_case(n, k)); ground truths")
    print(f"   from {TRUTH_FILE.relative_to(ROOT)} (benchmarks/sequence_truth.py computes them)")
    print(
        "   N  limit  best found  mean gap  max gap  feasible  CPU/run  wall/run  load  sets"
        "  method (runs)  proven  truth"
    )
    for n in sizes:
        for tight in (False, True) if limits is None else limits:
            _hit_cell(n, tight, range(first_set, first_set + n_sets), n_seeds, exact)
    print("   former: N = 9, sets 5-9 (which informed MIN_SEARCH_EVALS = 2600): 25/25 free and")
    print("   25/25 tight; issue 21: 13/25 free and 7/25 tight at N = 9, 9/25 and 1/25 at N = 10;")
    print("   main at 62a701c (default path, sets 10-14): N = 10 free 25/25 (search), N = 11")
    print("   free 10/10 (search), N = 12 tight 9/25 (search: mean gap 0.87 %, worst 3.3 %)")


def _hit_cell(n, tight, sets, n_seeds, exact):
    hits, gaps, cpus, walls, feas, n_done = 0, [], [], [], [], 0
    methods, proven, truths = {}, 0, set()
    for k in sets:
        truth = _truth(n, k, tight)
        if truth is None:
            continue
        model, blades, lim = _small(n, k)
        n_done += 1
        truths.add(truth.get("method", "full"))
        feas.append(truth["n_feasible"] / truth["n_distinct"])
        for s in range(n_seeds):
            r, wall, cpu = _timed(
                lambda s=s, model=model, blades=blades, lim=lim: patopt.sequence(
                    model, blades, [2, 3], objective=objectives.Nominal(), seed=s, n_random=0,
                    balance_limit=lim if tight else None, exact=exact,
                )
            )  # fmt: skip
            b = searched(r)
            hits += b <= truth["best"] * (1 + 1e-9)
            gaps.append(100 * (b / truth["best"] - 1))
            cpus.append(cpu)
            walls.append(wall)
            methods[r.exact["method"]] = methods.get(r.exact["method"], 0) + 1
            proven += bool(r.optimal)
    label = "tight" if tight else "none "
    if not n_done:
        print(f"   {n:2d}  {label}  not measured (no enumerated truth)")
        return
    how = ", ".join(f"{m} ({c})" for m, c in methods.items())
    print(
        f"   {n:2d}  {label}  {hits:2d}/{n_done * n_seeds:<2d}       {np.mean(gaps):.3f} %  "
        f"{np.max(gaps):.3f} %  {100 * np.mean(feas):5.1f} %  {np.mean(cpus):5.1f} s  "
        f"{np.mean(walls):6.1f} s  {os.getloadavg()[0]:4.1f}  {n_done}  {how}  {proven}"
        f"  {'/'.join(sorted(truths))}",
        flush=True,
    )


def _hit_sets(text):
    k0, k1 = (int(x) for x in text.split("-"))
    return k0, k1 - k0 + 1


if __name__ == "__main__" and "--hit-only" in sys.argv:
    #     python benchmarks/bench_sequence.py --hit-only [--default-path] [--hit-sizes 12]
    #         [--hit-sets 10-14] [--hit-limit tight|free] [--hit-seeds 5]
    def _opt(name, default):
        return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default

    _first, _count = _hit_sets(_opt("--hit-sets", "10-14"))
    _lim = _opt("--hit-limit", "both")
    hit_rate(
        tuple(int(x) for x in _opt("--hit-sizes", "9,10,11,12").split(",")),
        n_sets=_count, n_seeds=int(_opt("--hit-seeds", "5")), first_set=_first,
        exact="--default-path" in sys.argv,
        limits=None if _lim == "both" else (_lim == "tight",),
    )  # fmt: skip
    raise SystemExit(0)


def _speed_case(n, seed=2026):
    if n == "26u":  # the fan with a blade set nobody tuned on (make_sequence_blades seed 77)
        cfg = load_config(ROOT / "configs" / "sequence_example.toml")
        return cfg.model, _blades(26, 77)
    if n == 26:
        cfg = load_config(ROOT / "configs" / "sequence_example.toml")
        return cfg.model, read_blades(ROOT / "configs" / "sequence_blades.csv", 26)
    m = patopt.LumpedDisc(
        n_blades=n,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=0.02,
        loss_factor=0.003,
    )
    return m, _blades(n, seed)


#: The former figures of the 26-blade example (main at 9b70dc7, before the AF-only
#: scoring path and the compiled swap bounds): measured by seqspeed's step 0, one run
#: under cProfile at load 3.7 -> 5.4, and by the previous session (issue 21 item 5).
FORMER_26 = (
    "former 26 blades: 89.1 s wall, 80.9 s CPU (cProfile on, load 3.7 -> 5.4; search 69.4 s, "
    "random baseline 2.1 s, validation 9.4 s; eigh 21.3 s, peak search 30 s, bound screen "
    "12.2 s); previous session: 176 s wall, 98 s CPU at load 7.7; main at 62a701c (before "
    "seqbudget): 252.4 s wall, 41.2 s CPU at load 12.8, the same orders"
)
#: Seconds after which an end-to-end run is cancelled (its rate is still measured).
SPEED_CAP = 600.0


def _per_solve(model, n):
    """Engine cost per (order, draw) pattern: the former full engine against the AF-only
    path, the same 240 patterns in this process (and the two equal bit for bit)."""
    from patopt.engine.response import amplification

    d = np.random.default_rng(np.random.SeedSequence([2026, n])).uniform(-0.02, 0.02, (240, n))
    eos = [3, 6, 13]
    amplification(model, d[:8], eos)  # compile, tuned reference
    full, w0, c0 = _timed(lambda: patopt.forced_response(model, d, eos).amplification)
    fast, w1, c1 = _timed(lambda: amplification(model, d, eos))
    print(
        f"   {n:3d} blades, engine per pattern: former forced_response {1e3 * w0 / 240:.2f} ms "
        f"wall ({1e3 * c0 / 240:.2f} ms CPU), amplification {1e3 * w1 / 240:.2f} ms wall "
        f"({1e3 * c1 / 240:.2f} ms CPU), CPU ratio {c0 / c1:.2f}, load "
        f"{os.getloadavg()[0]:.1f}; identical: {bool(np.array_equal(full, fast))}",
        flush=True,
    )
    return c1 / 240


def _phases():
    """A progress callback that notes when each phase starts (wall clock)."""
    marks = {"start": time.perf_counter()}

    def progress(fraction, message):
        for key, prefix in (
            ("random", "sequence random"),
            ("search", "sequence best"),
            ("validation", "sequence validation"),
        ):
            if key not in marks and message.startswith(prefix):
                marks[key] = time.perf_counter()

    return marks, progress


def _arg_early(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


class _FormerScoring:
    """The scoring path before this round, patched in (same process, same load): the
    full engine for every objective value and validation, the numpy Woodbury bounds,
    100 random orders re-scored out of sample. (Not undone: OMP_WAIT_POLICY, read when
    OpenMP starts.)"""

    def __enter__(self):
        from patopt.sequencing import incremental, search, validation

        def full(model, d, eos, band=None):
            return patopt.forced_response(model, d, eos, band=band).amplification

        def bounds(ev, st, slots, new):
            x = ev._moved(st, np.atleast_2d(slots), new)
            return np.abs(x).max(axis=(-1, -2)) / ev.tuned[None, None, :]

        self.saved = [
            (search, "amplification", search.amplification),
            (validation, "amplification", validation.amplification),
            (validation, "N_RANDOM_FRESH", validation.N_RANDOM_FRESH),
            (incremental.SwapEvaluator, "bounds", incremental.SwapEvaluator.bounds),
        ]
        search.amplification = validation.amplification = full
        validation.N_RANDOM_FRESH = 100
        incremental.SwapEvaluator.bounds = bounds
        return self

    def __exit__(self, *exc):
        for owner, name, value in self.saved:
            setattr(owner, name, value)


def speed(sizes=(26, 92, 140), former=False, cap=SPEED_CAP, former_scoring=False):
    """Best + baselines + validation at default effort, the default objective, end to
    end; each run cancelled after ``cap`` seconds (then its rate is what is measured)."""
    import threading

    from patopt.sequencing import search as _search

    targets = {26: 5.0, 92: 30.0, 140: 60.0}
    print("8. speed (default objective: mean of 20 draws, 3, 6, 13EO, limit 50 g*mm):")
    print(f"   {FORMER_26}")
    for n in sizes:
        model, blades = _speed_case(n)
        _per_solve(model, model.n_blades)
        variants = [(False, False)] + [(True, False)] * former + [(False, True)] * former_scoring
        for use, old in variants[::-1]:
            _search.USE_ESTIMATES = use
            scoring = _FormerScoring() if old else contextlib.nullcontext()
            obj = objectives.Perturbed(n=20, range=0.005, seed=2026, statistic="mean")
            marks, progress = _phases()
            cancel = threading.Event()
            timer = threading.Timer(cap, cancel.set)
            timer.start()
            with scoring:
                res, wall, cpu = _timed(
                    lambda model=model, blades=blades, obj=obj, pr=progress, ev=cancel: (
                        patopt.sequence(
                            model, blades, [3, 6, 13], objective=obj, balance_limit=50.0,
                            seed=2026, progress=pr, cancel=ev,
                        )
                    )
                )  # fmt: skip
            timer.cancel()
            t_end = marks["start"] + wall
            search_s = marks.get("random", t_end) - marks["start"]
            rest = t_end - marks.get("random", t_end)
            random_s = marks.get("validation", t_end) - marks.get("random", t_end)
            budget = _search._search_budget(model.n_blades)
            state = "complete" if res.complete else f"CANCELLED after {cap:g} s"
            print(
                f"   {n!s:>3} blades{' (estimated annealing)' if use else ''}"
                f"{' (FORMER scoring path)' if old else ''}: {wall:.1f} s wall "
                f"({cpu:.1f} s CPU, load {os.getloadavg()[0]:.1f}; target "
                f"{targets.get(model.n_blades, float('nan')):g} s), {state}: search "
                f"{search_s:.1f} s, "
                f"random baseline + validation + report {rest:.1f} s (random baseline "
                f"{random_s:.1f} s, {res.baselines['random']['n']} orders); {res.evaluations} "
                f"orders evaluated exactly (budget {budget}), {res.exact['estimates']} "
                f"estimated, objective {searched(res):.4f}, recommended {res.objective:.6f} "
                f"({res.recommended})",
                flush=True,
            )
        _search.USE_ESTIMATES = False


if __name__ == "__main__" and "--speed-only" in sys.argv:
    speed(
        tuple(
            n if n.endswith("u") else int(n) for n in _arg_early("--sizes", "26,92,140").split(",")
        ),
        former="--former" in sys.argv,
        cap=float(_arg_early("--cap", SPEED_CAP)),
        former_scoring="--former-scoring" in sys.argv,
    )
elif __name__ == "__main__" and "--generalise" not in sys.argv and "--screen" not in sys.argv:
    example()
    if "--skip-92" not in sys.argv:
        ninety_two()
    balance_only()
    if "--convergence" in sys.argv:
        convergence()
    if "--effort" in sys.argv:
        effort_curve()
    if "--hit-rate" in sys.argv:
        sizes = (9,) if "--quick" in sys.argv else (9, 10, 11, 12)
        hit_rate(sizes, exact="--default-path" in sys.argv)
    if "--speed" in sys.argv:
        speed(former="--former" in sys.argv)


# -- 9. --generalise: the objective that generalises (issue 21, item 3) ------------------
#
#     python benchmarks/bench_sequence.py --generalise [--sets shipped,untuned,n20]
#         [--candidates 0,1,2] [--gen-effort 0.3] [--measurement K] [--meas-candidate I]
#         [--meas-factor F] [--skip-table]
#
# For each candidate statistic of the perturbed objective (+-0.5 % measurement error,
# the draws follow the blades) and each blade set: the searched order's percentile among
# GEN_RANDOM random balanced orders in sample, and on the 10 fresh draw sets of the same
# statistic (sequence.json's validation: streams 100..109); the criterion is the
# fresh rank within 5 percentiles of the in-sample one. Beside it, one yardstick common
# to every candidate: the nominal response of the built disc on 200 fresh possible true
# discs (measured deviations plus fresh errors, stream 500), the searched order against
# balance-only. The blade sets: ``shipped`` (configs/sequence_blades.csv, the one the
# example was tuned on), ``untuned`` (make_sequence_blades seed 77, 26 blades, fan26)
# and ``n20`` (seed 5, 20 blades on a lumped disc, coupling 0.02, loss 0.003).

GEN_CANDIDATES = (
    ("worst of 20", {"n": 20, "statistic": "max"}),
    ("mean of 20", {"n": 20, "statistic": "mean"}),
    ("mean of 50", {"n": 50, "statistic": "mean"}),
    ("90 % quantile of 50", {"n": 50, "statistic": "quantile", "q": 0.9}),
    ("CVaR 20 % of 50", {"n": 50, "statistic": "cvar", "q": 0.8}),
)
#: Effort of each run (small: the table has many runs) and random balanced orders.
GEN_EFFORT = 0.3
GEN_RANDOM = 100
GEN_RANGE = 0.005
GEN_EOS = [3, 6, 13]
GEN_LIMIT = 50.0


def _lumped(n):
    return patopt.LumpedDisc(
        n_blades=n,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=0.02,
        loss_factor=0.003,
    )


def _gen_set(name):
    """``(model, blades, seed)`` of a named blade set."""
    if name == "shipped":
        cfg = load_config(ROOT / "configs" / "sequence_example.toml")
        return cfg.model, read_blades(ROOT / "configs" / "sequence_blades.csv", 26), 2026
    if name == "untuned":
        cfg = load_config(ROOT / "configs" / "sequence_example.toml")
        return cfg.model, _blades(26, 77), 77
    if name == "n20":
        return _lumped(20), _blades(20, 5), 5
    raise SystemExit(f"--sets: unknown set {name!r}; allowed: shipped, untuned, n20")


def _true_af(model, d, orders, delta):
    """Nominal AF (max over GEN_EOS) of each order on each true disc, shape (O, R)."""
    orders = np.atleast_2d(orders)
    batch = d[orders][:, None, :] + delta[:, orders].transpose(1, 0, 2)
    af = patopt.forced_response(model, batch.reshape(-1, d.size), GEN_EOS).amplification
    return np.asarray(af).reshape(len(orders), len(delta), -1).max(axis=2)


def _index(blades, serials):
    pos = {s: i for i, s in enumerate(blades.serials)}
    return np.array([pos[s] for s in serials])


def _gen_run(model, blades, seed, kw, effort):
    obj = objectives.Perturbed(range=GEN_RANGE, seed=seed, **kw)
    res, wall, cpu = _timed(
        lambda: patopt.sequence(
            model, blades, GEN_EOS, objective=obj, balance_limit=GEN_LIMIT, seed=seed,
            effort=effort, n_random=GEN_RANDOM,
        )
    )  # fmt: skip
    v = res.validation
    rec = _index(blades, (res.searched or {"order": res.order})["order"])
    bal = _index(blades, res.baselines["balance_only"]["order"])
    yard = objectives.Perturbed(n=200, range=GEN_RANGE, seed=seed, stream=500)
    true = _true_af(model, blades.deviations, np.vstack([rec, bal]), yard.draws(blades.n_blades))
    return {
        "in": res.baselines["random"]["percentile"],
        "fresh": v["percentile"]["mean"],
        "sets": v["percentile_sets"],
        "p_bal": v["p_beats_balance_only"],
        "gain": v["gain_vs_balance_only"]["mean"],
        "yard_gain": float(1 - true[0].mean() / true[1].mean()),
        "yard_win": float(np.mean(true[0] < true[1])),
        "sheet": res.recommended,
        "wall": wall,
        "cpu": cpu,
        "evals": res.evaluations,
        "load": os.getloadavg()[0],
    }


def generalise(sets, candidates, effort=GEN_EFFORT):
    """The table of item 3 (see the section comment)."""
    print(
        f"9. the objective that generalises: effort {effort:g}, {GEN_RANDOM} random balanced "
        f"orders, 10 fresh sets of the same statistic; +-{100 * GEN_RANGE:g} %, EOs {GEN_EOS}, "
        f"limit {GEN_LIMIT:g} g*mm"
    )
    print(
        "   set      statistic            in-sample  fresh mean [min, max]  |diff| <= 5  "
        "P(beats bal)  gain (stat)  yardstick gain / win  sheet    wall (CPU) s  load"
    )
    rows = []
    for name in sets:
        model, blades, seed = _gen_set(name)
        patopt.forced_response(model, blades.deviations, [3])  # compile
        for i in candidates:
            label, kw = GEN_CANDIDATES[i]
            r = _gen_run(model, blades, seed, kw, effort)
            ok = abs(r["fresh"] - r["in"]) <= 5
            pb = r["p_bal"]
            print(
                f"   {name:8s} {label:20s} {r['in']:6.1f}     {r['fresh']:5.1f} "
                f"[{min(r['sets']):4.0f}, {max(r['sets']):4.0f}]       {'yes' if ok else 'NO ':3s}"
                f"          {100 * pb['p']:3.0f} % [{100 * pb['ci95'][0]:.0f}, "
                f"{100 * pb['ci95'][1]:.0f}]  {100 * r['gain']:5.1f} %     "
                f"{100 * r['yard_gain']:5.1f} % / {100 * r['yard_win']:3.0f} %       "
                f"{r['sheet']:8s} {r['wall']:5.0f} ({r['cpu']:.0f})  {r['load']:.1f}",
                flush=True,
            )
            rows.append((name, label, r))
    return rows


def _measured_blades(blades, sigma, k):
    """The blades as measured with ``sigma`` rms (normal) error on each deviation."""
    import dataclasses

    rng = np.random.default_rng(np.random.SeedSequence([2026, 21, k]))
    err = rng.normal(0.0, sigma, blades.n_blades)
    return dataclasses.replace(blades, deviations=blades.deviations + err, frequencies=None)


def measurement(k_runs=10, sigma=0.002, effort=GEN_EFFORT, n_true_random=200, kw=None, factor=None):
    """Item 3's exhibit: the shipped blades' values taken as the truth, measured with
    ``sigma`` rms error; the recommendation computed from the measured values (default
    objective, ``frequency_uncertainty`` the uniform range of that rms) and scored on the
    true ones: its percentile among random balanced orders and whether it beats
    balance-only, against what sequence.json reported."""
    from patopt.jobs.sequence import DEFAULT_OBJECTIVE
    from patopt.sequencing import repair
    from patopt.sequencing.validation import wilson

    cfg = load_config(ROOT / "configs" / "sequence_example.toml")
    truth = read_blades(ROOT / "configs" / "sequence_blades.csv", 26)
    model, n = cfg.model, truth.n_blades
    factor = math.sqrt(3.0) if factor is None else factor
    u = sigma * factor  # factor sqrt(3): U(-u, u) has the rms sigma of the rig's error
    rng = np.random.default_rng(np.random.SeedSequence([2026, 21, 999]))
    rnd = []
    while len(rnd) < n_true_random:
        o, ok = repair(truth.weights, rng.permutation(n), GEN_LIMIT, 0j, None, truth.deviations)
        if ok:
            rnd.append(o)
    rnd_true = _true_af(model, truth.deviations, np.array(rnd), np.zeros((1, n)))[:, 0]
    kw = dict(DEFAULT_OBJECTIVE if kw is None else kw)
    print(
        f"10. measurement error {100 * sigma:g} % rms on the shipped blades ({k_runs} "
        f"realisations; objective {kw}, frequency_uncertainty {u:.5f}; effort {effort:g}):"
    )
    print(
        "   k  reported: in-sample pct  fresh pct  P(beats bal) [CI]   true: pct  beats bal"
        "  gain vs bal   wall (CPU) s  load"
    )
    wins, ps, pcts = [], [], []
    for k in range(k_runs):
        meas = _measured_blades(truth, sigma, k)
        obj = objectives.Perturbed(range=u, seed=k, **kw)
        res, wall, cpu = _timed(
            lambda meas=meas, obj=obj, k=k: patopt.sequence(
                model, meas, GEN_EOS, objective=obj, balance_limit=GEN_LIMIT, seed=k,
                effort=effort, n_random=GEN_RANDOM,
            )
        )  # fmt: skip
        rec = _index(truth, (res.searched or {"order": res.order})["order"])
        bal = _index(truth, res.baselines["balance_only"]["order"])
        t = _true_af(model, truth.deviations, np.vstack([rec, bal]), np.zeros((1, n)))[:, 0]
        pct = 100 * float(np.mean(rnd_true < t[0]))
        v = res.validation
        pb = v["p_beats_balance_only"]
        wins.append(bool(t[0] < t[1]))
        ps.append(pb["p"])
        pcts.append(pct)
        print(
            f"   {k}  {res.baselines['random']['percentile']:6.1f}             "
            f"{v['percentile']['mean']:5.1f}      {100 * pb['p']:3.0f} % [{100 * pb['ci95'][0]:.0f}"
            f", {100 * pb['ci95'][1]:.0f}]        {pct:5.1f}  {'yes' if wins[-1] else 'no ':3s}"
            f"        {100 * (1 - t[0] / t[1]):+5.1f} %      {wall:5.0f} ({cpu:.0f})  "
            f"{os.getloadavg()[0]:.1f}",
            flush=True,
        )
    lo, hi = wilson(sum(wins), len(wins))
    print(
        f"   reported P(beats balance only), mean {100 * np.mean(ps):.0f} %; on the true values "
        f"it beat balance-only in {sum(wins)}/{len(wins)} ({100 * lo:.0f} to {100 * hi:.0f} % "
        f"Wilson); true percentile mean {np.mean(pcts):.1f} (range {min(pcts):.0f} to "
        f"{max(pcts):.0f}) against {n_true_random} random balanced orders on the true values"
    )
    print(
        "   former (issue 21, worst of 20): true percentile 24 (2 to 48), beats balance-only "
        "7/10, reported percentile 0"
    )


def _arg(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


if __name__ == "__main__" and "--generalise" in sys.argv:
    eff = float(_arg("--gen-effort", GEN_EFFORT))
    if "--skip-table" not in sys.argv:
        generalise(
            _arg("--sets", "shipped,untuned").split(","),
            [int(i) for i in _arg("--candidates", "0,1,2,3,4").split(",")],
            eff,
        )
    if "--measurement" in sys.argv:
        i = _arg("--meas-candidate", None)
        kw = None if i is None else GEN_CANDIDATES[int(i)][1]
        factor = float(_arg("--meas-factor", math.sqrt(3.0)))
        measurement(int(_arg("--measurement", 10)), effort=eff, kw=kw, factor=factor)


# -- 10. --screen: the reduced evaluator that screens (issue 21, item 5) ---------------
#
#     python benchmarks/bench_sequence.py --screen [--screen-parts accuracy,search,hit]
#         [--screen-reference nominal|tuned]
#         [--screen-cases 26,26u,92,140] [--screen-effort 26:1,26u:1,92:0.1,140:0.1]
#
# a. Accuracy: the reduced AF (patopt.sequencing.screen.ReducedEvaluator, draw sharing)
#    against the exact engine (patopt.engine.response.amplification) on SCREEN_ORDERS
#    random orders x 20 draws (+-0.5 %, following the blades) of each blade set: the
#    AF error per (pattern, EO), the objective error (mean of the draws, max over EOs),
#    and the CPU and wall time per order of each, with the load. The sets marked
#    "built on" are those the evaluator was developed and its options chosen on; the
#    others were not looked at before this table.
# b. Search: the best search alone (no enumeration, no baselines) at the given effort
#    with the screen off (the current path) and on, same process: objective, exact and
#    reduced evaluations, CPU and wall time, load.
# c. Hit rate: the --hit-rate --quick table (N = 9) and the N = 10 free cell with the
#    screen on and off (a nominal objective: the screen does not engage there).

SCREEN_ORDERS = 100


def _screen_sets():
    """``(label, model, deviations, built_on)`` of the accuracy table."""
    cfg = load_config(ROOT / "configs" / "sequence_example.toml")
    shipped = read_blades(ROOT / "configs" / "sequence_blades.csv", 26).deviations
    return [
        ("fan26, random normal 0.7 % (built on)", cfg.model, None, True),
        ("lumped92 c=0.02, random normal (built on)", _lumped(92), None, True),
        ("lumped140 c=0.02, random normal (built on)", _lumped(140), None, True),
        ("fan26, shipped blades", cfg.model, shipped, False),
        ("fan26, make_sequence_blades seed 77", cfg.model, _blades(26, 77).deviations, False),
        ("lumped92, make_sequence_blades seed 5", _lumped(92), _blades(92, 5).deviations, False),
        ("lumped140, make_sequence_blades seed 5", _lumped(140), _blades(140, 5).deviations, False),
        ("lumped40 c=0.05 (hit-rate disc), U(-3 %, 3 %)", None, None, False),
    ]


def _screen_accuracy(reference="nominal"):
    from patopt.engine.response import amplification
    from patopt.sequencing.screen import ReducedEvaluator

    eos = [3, 6, 13]
    what = "draw sharing" if reference == "nominal" else "family modes of the tuned disc"
    print(f"10a. reduced evaluator ({what}) against the exact engine, {SCREEN_ORDERS} random")
    print("     orders x 20 draws +-0.5 % per set, 3, 6, 13EO:")
    print("     set: AF error max / median; objective error max; exact ms/order CPU (wall);")
    print("     reduced ms/order CPU (wall); CPU ratio; fallbacks; load")
    for label, model, dev, _ in _screen_sets():
        n = model.n_blades if model is not None else 40
        rng = np.random.default_rng(np.random.SeedSequence([2027, n, len(label)]))
        if model is None:
            model = patopt.LumpedDisc(
                n_blades=40, blade_mass=1.0, disc_mass=1.0, blade_stiffness=1.0,
                disc_stiffness=1.0, coupling_stiffness=0.05, loss_factor=0.003,
            )  # fmt: skip
            dev = rng.uniform(-0.03, 0.03, n)
        if dev is None:
            nom = np.clip(rng.normal(0.0, 0.007, (SCREEN_ORDERS, n)), -0.02, 0.02)
        else:
            nom = np.array([dev[rng.permutation(n)] for _ in range(SCREEN_ORDERS)])
        delta = rng.uniform(-0.005, 0.005, (20, n))
        pats = nom[:, None, :] + delta[None, :, :]
        ev = ReducedEvaluator(model, eos, reference=reference)
        ev.amplification(nom[:2], pats[:2])  # compile, tuned reference
        amplification(model, pats[0], eos)
        flat = pats.reshape(-1, n)
        ex, w0, c0 = _timed(lambda m=model, x=flat: amplification(m, x, eos))
        ex = ex.reshape(SCREEN_ORDERS, 20, -1)
        red, w1, c1 = _timed(lambda ev=ev, a=nom, x=pats: ev.amplification(a, x))
        err = np.abs(red - ex)
        obj = np.abs(red.mean(axis=1).max(axis=1) - ex.mean(axis=1).max(axis=1))
        print(
            f"     {label}: {err.max():.2e} / {np.median(err):.2e}; {obj.max():.2e}; "
            f"{1e3 * c0 / SCREEN_ORDERS:.1f} ({1e3 * w0 / SCREEN_ORDERS:.1f}); "
            f"{1e3 * c1 / SCREEN_ORDERS:.1f} ({1e3 * w1 / SCREEN_ORDERS:.1f}); {c0 / c1:.2f}; "
            f"{ev.n_fallback}; {os.getloadavg()[0]:.1f}",
            flush=True,
        )


def _screen_search_once(model, blades, effort, use):
    from patopt.sequencing import search as S

    S.USE_SCREEN = use
    try:
        obj = objectives.Perturbed(n=20, range=0.005, seed=2026, statistic="mean")
        t, c = time.perf_counter(), time.process_time()
        b, eos, obj = S._check_inputs(model, blades, [3, 6, 13], obj, effort, 2026)
        p, bal, _ = S._balanced_problem(model, b, eos, obj, None, 50.0, 0j, 0.0, 2026, "g*mm")
        best, _, _, _ = S._extremes(p, bal, 2026, 0.0, False, S._noop, None, effort)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
    finally:
        S.USE_SCREEN = True
    n_exact = p.f.n_evaluations
    check = float(patopt.sequencing.search.ArrangementObjective(
        model, b.deviations, eos, obj, None, p.symmetries
    )(best)[0])  # fmt: skip
    red = p.screen.n_reduced if p.screen is not None else 0
    return float(p.f(best)[0]), check, n_exact, red, wall, cpu


def _screen_search(cases, efforts):
    print("10b. best search alone (no enumeration, no baselines), default objective (mean of 20")
    print("     draws, 3, 6, 13EO, limit 50 g*mm), screen off (current path) then on:")
    for n in cases:
        model, blades = _speed_case(n)
        patopt.forced_response(model, np.zeros(model.n_blades), [3])  # compile
        eff = efforts.get(str(n), 1.0)
        tuned = " (the shipped example: tuned on)" if n == 26 else ""
        for use in (False, True):
            v, check, n_ex, red, wall, cpu = _screen_search_once(model, blades, eff, use)
            print(
                f"     {n!s:>3} blades{tuned}, effort {eff:g}, screen {'on ' if use else 'off'}: "
                f"objective {v:.6f} (recomputed {check:.6f}), exact {n_ex}, reduced {red}, "
                f"{cpu:.1f} s CPU, {wall:.1f} s wall, load {os.getloadavg()[0]:.1f}",
                flush=True,
            )


def _screen_hit():
    from patopt.sequencing import search as S

    for use in (False, True):
        S.USE_SCREEN = use
        print(f"10c. hit rate, screen {'on' if use else 'off'} (nominal objective: not engaged):")
        hit_rate((9,))
        print("   N = 10 free cell:")
        _hit_cell(10, False, range(10, 15), 5, False)
    S.USE_SCREEN = True


def _screen_hit_perturbed(n=9, sets=range(10, 13), n_seeds=3):
    """The search with the screen off and on against the enumerated optimum of the
    *perturbed* default objective (mean of 20 draws), on the hit-rate discs: the truth by
    the default path at an effort whose budget enumerates every order. (Measured before
    ``search.SCREEN_MIN_BLADES``: at N = 9 the screen is now off by default; pass ``n``
    of 16 or more, or lower that constant, to measure it.)"""
    from patopt.sequencing import search as S

    print(f"10d. perturbed objective (mean of 20 draws +-0.5 %), N = {n}, hit-rate discs,")
    print("     truth by enumeration; the search alone, screen off / on:")
    for tight in (False, True):
        hits = {False: 0, True: 0}
        gaps = {False: [], True: []}
        cpu = {False: 0.0, True: 0.0}
        runs = 0
        for k in sets:
            model, blades, lim = _small(n, k)
            lim = lim if tight else None
            obj = objectives.Perturbed(n=20, range=0.005, seed=k, statistic="mean")
            kw = dict(objective=obj, n_random=0, balance_limit=lim)
            truth = patopt.sequence(model, blades, [2, 3], seed=0, effort=20.0, **kw)
            assert truth.optimal, "the truth was not enumerated"
            for s in range(n_seeds):
                runs += 1
                for use in (False, True):
                    S.USE_SCREEN = use
                    r, _, c = _timed(
                        lambda s=s, m=model, b=blades, kw=kw: patopt.sequence(
                            m, b, [2, 3], seed=s, exact=False, **kw
                        )
                    )
                    v = searched(r)
                    hits[use] += v <= truth.objective * (1 + 1e-9)
                    gaps[use].append(100 * (v / truth.objective - 1))
                    cpu[use] += c
        S.USE_SCREEN = True
        for use in (False, True):
            print(
                f"     {'tight' if tight else 'free '} screen {'on ' if use else 'off'}: "
                f"{hits[use]}/{runs} optimal, mean gap {np.mean(gaps[use]):.3f} %, max "
                f"{np.max(gaps[use]):.3f} %, CPU/run {cpu[use] / runs:.1f} s, load "
                f"{os.getloadavg()[0]:.1f}",
                flush=True,
            )


if __name__ == "__main__" and "--screen" in sys.argv:
    parts = _arg("--screen-parts", "accuracy,search,hit").split(",")
    if "accuracy" in parts:
        _screen_accuracy(_arg("--screen-reference", "nominal"))
    if "search" in parts:
        cases = [
            c if c.endswith("u") else int(c)
            for c in _arg("--screen-cases", "26,26u,92,140").split(",")
        ]
        efforts = dict(
            kv.split(":") for kv in _arg("--screen-effort", "26:1,26u:1,92:0.1,140:0.1").split(",")
        )
        _screen_search(cases, {k: float(v) for k, v in efforts.items()})
    if "hit" in parts:
        _screen_hit()
    if "hitp" in parts:
        _screen_hit_perturbed()
