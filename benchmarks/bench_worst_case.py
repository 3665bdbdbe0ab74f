"""Cost and result of the searched worst case against sampled worst cases.

    python benchmarks/bench_worst_case.py

On configs/fan26.toml (3, 6, 13EO, +-0.5 % box) for the tuned disc and a seeded random
+-2 % disc: the worst of 100 draws (``Perturbed``), the worst of 10,000 draws, and
``WorstCase(starts=4, budget=60)`` (its 100 draws plus a gradient search from the 4 worst
per EO). Prints each one's worst AF (max over EOs), seconds per pattern and the cost
ratios. Seconds are CPU-load dependent; the ratios much less so.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import objectives
from patopt.config import load_config

ROOT = Path(__file__).resolve().parent.parent


def timed(obj, model, d, eos, reps=1):
    """(score, seconds per evaluation) of ``obj`` on one pattern."""
    t0 = time.perf_counter()
    for _ in range(reps):
        out = obj.evaluate(model, d, eos)
    return out, (time.perf_counter() - t0) / reps


def main():
    cfg = load_config(ROOT / "configs" / "fan26.toml")
    model, eos = cfg.model, [3, 6, 13]
    rng = np.random.default_rng(np.random.SeedSequence(2026))
    discs = {"tuned": np.zeros(26), "random +-2 %": rng.uniform(-0.02, 0.02, 26)}
    p100 = objectives.Perturbed(n=100, range=0.005, seed=0)
    p10k = objectives.Perturbed(n=10_000, range=0.005, seed=1)
    wc = objectives.WorstCase(range=0.005, starts=4, budget=60, n=100, seed=0)
    print("| disc | worst of 100 | worst of 10,000 | WorstCase | WC / 100 draws cost")
    print("|---|---|---|---|---|")
    wc.evaluate(model, discs["tuned"], eos)  # warm up (compile, cache)
    ratios = []
    for name, d in discs.items():
        s100, t100 = timed(p100, model, d, eos, reps=10)
        s10k, t10k = timed(p10k, model, d, eos)
        swc, twc = timed(wc, model, d, eos, reps=3)
        ratios.append((twc / t100, twc / t10k))
        print(
            f"| {name} | {s100.value[0]:.3f} ({1e3 * t100:.0f} ms) | {s10k.value[0]:.3f} "
            f"({t10k:.2f} s) | {swc.value[0]:.3f} ({1e3 * twc:.0f} ms) | {twc / t100:.1f}x "
            f"(vs 10,000 draws {twc / t10k:.2f}x) |"
        )
    worst = max(r[0] for r in ratios)
    print(f"WorstCase costs at most {worst:.1f}x the worst of 100 draws (goal: <= 20x)")


if __name__ == "__main__":
    main()
