"""Sequencing at large N: the best search's objective against its budget of evaluations.

    python benchmarks/bench_sequence_budget.py [--sizes 60,92] [--sets 31,32]
        [--budgets 500,1000,2000,4000] [--cap-evals 4000]

For each size and blade set (``make_sequence_blades`` seeds 31, 32: sets nobody tuned on;
the speed case is seed 2026), the default objective (mean of 20 draws of +-0.5 %, 3, 6,
13EO, limit 50 g*mm, lumped disc of ``bench_sequence._speed_case``): one best search per
budget (``effort = budget / (100 N)``, one round: the annealing schedule is set by the
budget, so a run of budget B is what a budget law of B gives), never enumerating, no
baselines. Printed per run: the objective reached, its gap to the best over all budgets
of that set (per cent), the balance-only order's objective, the evaluations, wall and CPU
time and the load; and the running best at the checkpoints of the largest run (from the
``progress`` callback). Budgets above ``--cap-evals`` are skipped (CPU).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

import objectives

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_sequence import _blades, _speed_case  # noqa: E402

from patopt.sequencing import search as _search  # noqa: E402


def _arg(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


def _run(model, blades, seed, budget):
    """One best search of ``budget`` evaluations: ``(objective, balance-only objective,
    evaluations, checkpoints [(evaluations, best)], wall, cpu)``."""
    obj = objectives.Perturbed(n=20, range=0.005, seed=seed, statistic="mean")
    eos = [3, 6, 13]
    bl, eos, obj = _search._check_inputs(model, blades, eos, obj, 1.0, seed)
    p, bal, _ = _search._balanced_problem(
        model, bl, eos, obj, None, 50.0, 0j, 0.0, seed, "g*mm"
    )  # fmt: skip
    marks = []
    best = [np.inf]

    def progress(fraction, message):
        if " objective " in message:
            v = float(message.rsplit(" ", 1)[1])
            best[0] = min(best[0], v)
            marks.append((int(p.f.n_evaluations), best[0]))
            if len(marks) % 200 == 0:  # a live line now and then (CPU, load)
                print(
                    f"      ... {marks[-1][0]} evaluations: {best[0]:.5f}, "
                    f"{time.process_time() - c:.0f} s CPU, load {os.getloadavg()[0]:.1f}",
                    flush=True,
                )

    effort = budget / (_search.EVALS_PER_BLADE * p.n)
    t, c = time.perf_counter(), time.process_time()
    order, _, _, _ = _search._extremes(p, bal, seed, 0.0, False, progress, None, effort)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    return float(p.f(order)[0]), float(p.f(bal)[0]), int(p.f.n_evaluations), marks, wall, cpu


def main():
    sizes = [int(x) for x in _arg("--sizes", "60,92").split(",")]
    sets = [int(x) for x in _arg("--sets", "31,32").split(",")]
    budgets = [int(x) for x in _arg("--budgets", "500,1000,2000,4000").split(",")]
    cap = int(_arg("--cap-evals", "4000"))
    print("best search objective against budget (default objective, limit 50 g*mm)")
    for n in sizes:
        model, _ = _speed_case(n)
        for s in sets:
            blades = _blades(n, s)
            rows = []
            for b in [b for b in budgets if b <= cap]:
                v, v_bal, ev, marks, wall, cpu = _run(model, blades, s, b)
                rows.append((b, v, ev, wall, cpu, os.getloadavg()[0], marks))
                print(
                    f"   N = {n}, set {s}, budget {b}: objective {v:.5f} (balance-only "
                    f"{v_bal:.5f}), {ev} evaluations, {wall:.1f} s wall, {cpu:.1f} s CPU, "
                    f"load {os.getloadavg()[0]:.1f}",
                    flush=True,
                )
            top = min(r[1] for r in rows)
            for b, v, *_ in rows:
                gap = 100 * (v / top - 1)
                print(f"   N = {n}, set {s}, budget {b}: gap to the best {gap:.2f} %")
            marks = rows[-1][6]
            cps = [c for c in (250, 500, 1000, 2000, 4000, 9200) if c <= rows[-1][2]]
            line = ", ".join(
                f"{c}: {min((m[1] for m in marks if m[0] <= c), default=np.nan):.5f}" for c in cps
            )
            print(f"   N = {n}, set {s}, running best of the budget-{rows[-1][0]} run at {line}")


if __name__ == "__main__":
    main()
