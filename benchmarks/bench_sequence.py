"""Blade-assembly sequencing: speed and quality (``patopt sequence``).

    python benchmarks/bench_sequence.py [--convergence] [--skip-92]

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

Times are wall-clock on a shared machine (the CPU time is printed too).
"""

from __future__ import annotations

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
        ).objective

    ref, wall, _ = _timed(lambda: run(99, 10.0))
    vals = [run(s, 1.0) for s in (1, 2, 3)]
    gaps = [100 * (v / ref - 1) for v in vals]
    print(
        f"4. convergence: effort 10 -> {ref:.4f} ({wall:.0f} s); effort 1, seeds 1-3 -> "
        + ", ".join(f"{v:.4f}" for v in vals)
        + "; gaps "
        + ", ".join(f"{g:+.2f} %" for g in gaps)
    )


if __name__ == "__main__":
    example()
    if "--skip-92" not in sys.argv:
        ninety_two()
    balance_only()
    if "--convergence" in sys.argv:
        convergence()
