"""Speed of the robust objective and of a full optimisation run, same process.

    python benchmarks/bench_objectives.py

1. The worst-of-100 perturbed objective (±0.5 %) for one pattern and three EOs on
   configs/fan26.toml: milliseconds per evaluation, and the ratio against a naive
   baseline that evaluates the 100 perturbed patterns one call (one EO) at a time.
2. A 200-trial TPE optimisation of the harmonic family under that objective
   (``patopt run configs/fan26.toml`` without plots): wall time.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

import objectives
import patopt
from patopt.config import load_config

ROOT = Path(__file__).resolve().parent.parent


def main():
    cfg = load_config(ROOT / "configs" / "fan26.toml")
    model, eos = cfg.model, [3, 6, 13]
    d = np.linspace(-0.4, 0.4, 26)
    obj = objectives.Perturbed(n=100, range=0.005, seed=0)
    obj.evaluate(model, d, eos)  # warm up (compile, cache)
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        obj.evaluate(model, d, eos)
    fast = (time.perf_counter() - t0) / reps
    t0 = time.perf_counter()
    naive = max(
        patopt.forced_response(model, d + delta, e).amplification
        for delta in obj.draws(26)
        for e in eos
    )
    slow = time.perf_counter() - t0
    assert np.isclose(naive, obj.evaluate(model, d, eos).value[0])
    print(
        f"worst-of-100 perturbed, 3 EOs, one pattern: {1000 * fast:.1f} ms "
        f"(naive one-at-a-time: {1000 * slow:.0f} ms, ratio {slow / fast:.1f}x)"
    )

    from patopt.jobs.run import run_config

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_config(cfg, out_dir=Path(tmp), log=lambda m: None)
        wall = time.perf_counter() - t0
    print(
        f"200-trial patopt run on fan26 (harmonic, TPE): {wall:.1f} s wall, "
        f"best {res['best']['objective']:.4f} ({res['best']['description'].split(':')[0]})"
    )


if __name__ == "__main__":
    main()
