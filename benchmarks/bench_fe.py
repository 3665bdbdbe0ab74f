"""FE sectors: the exact engine (direct and fast path) and the reduced model, same run.

On the example sector (studies/make_example_sector.py: a beam blade on a ring-disc
segment, 26 sectors x 20 DOFs = 520 DOFs, consistent mass) with mass and with stiffness
mistuning, prints

1. throughput of ``forced_response`` (3 EOs) with the direct path (``fast_path=False``:
   per-pattern Cholesky, inverse and products), the fast path, and the reduced model
   (two families + residual), as ratios;
2. the eigen stage alone: direct ``_eig``, fast ``_eig`` (all DOFs) and the fast
   ``modal_system`` (vectors only at the force/response DOFs);
3. the largest AF difference fast vs direct path, and of each against a refined dense
   solve (LU with iterative refinement in extended precision, ``tests/reference.py``:
   no eigen-decomposition) on a few patterns; the reduced model's AF error against the
   exact engine on random patterns at several ranges.

Usage::

    python benchmarks/bench_fe.py                 # 1,000 patterns at +-5 %, 200 elsewhere
    python benchmarks/bench_fe.py --n-target 200 --n 50 --quick
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import patopt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from reference import refined_peaks  # noqa: E402  (the independent reference)

EOS = [3, 6, 13]


def example_models(kind):
    """The example sector's exact model, with the fast path and with the direct one."""
    spec = importlib.util.spec_from_file_location(
        "make_example_sector", ROOT / "studies/make_example_sector.py"
    )
    mes = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mes)
    exact = mes.example_model(kind)
    return exact, dataclasses.replace(exact, fast_path=False)


def rate(n, fn, *args, repeat=2):
    """Calls of ``fn(*args)`` (n patterns each) per second, best of ``repeat``."""
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - t)
    return n / best


def patterns(n, r, seed):
    return np.random.default_rng(np.random.SeedSequence([seed, int(r * 1000)])).uniform(
        -r, r, (n, 26)
    )


def reference_errors(fast, slow, n):
    """Largest AF error of the fast and direct paths against refined dense solves."""
    d = np.vstack([np.zeros(26), patterns(n, 0.05, 11)])
    out = []
    for model in (fast, slow):
        res = patopt.forced_response(model, d, EOS)
        ref = refined_peaks(model, d, EOS, res)
        out.append(np.abs(res.amplification[1:] / (ref[1:] / ref[0]) - 1).max())
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-target", type=int, default=1000, help="patterns at +-5 %%")
    ap.add_argument("--n", type=int, default=200, help="patterns at the other ranges")
    ap.add_argument("--n-speed", type=int, default=64, help="patterns for the exact timing")
    ap.add_argument("--ranges", default="0.05,0.1,0.2,0.3,0.4")
    ap.add_argument("--n-reference", type=int, default=4, help="patterns for the refined solve")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved timing repeats (best of)")
    ap.add_argument("--quick", action="store_true", help="speed only for mass mistuning")
    ap.add_argument("--kinds", default="mass,stiffness", help="mistuning kinds to run")
    args = ap.parse_args(argv)
    ranges = [float(r) for r in args.ranges.split(",")]
    warnings.simplefilter("ignore", patopt.models.reduced.ReducedRangeWarning)
    from threadpoolctl import threadpool_limits

    for kind in args.kinds.split(","):
        fast, slow = example_models(kind)
        red = patopt.ReducedModel.from_cyclic(fast, families=[0, 1], residual=True)
        d = patterns(max(args.n_speed, 8), 0.05, 1)
        nb = args.n_speed
        for m in (fast, slow, red):
            patopt.forced_response(m, d[:8], EOS)  # warm caches, compile kernels
        print(f"\n== {kind} mistuning, 26 x {fast.n_sector_dofs} DOFs, reduced {red.n_reduced}")
        if not (args.quick and kind == "stiffness"):
            dr = patterns(1000, 0.05, 2)
            runs = {"direct": (slow, d[:nb]), "fast": (fast, d[:nb]), "reduced": (red, dr)}
            best = dict.fromkeys(runs, np.inf)
            for _ in range(args.repeat):  # interleaved: a loaded machine slows all alike
                for key, (model, dd) in runs.items():
                    t = time.perf_counter()
                    patopt.forced_response(model, dd, EOS)
                    best[key] = min(best[key], (time.perf_counter() - t) / len(dd))
            r_slow, r_fast, r_red = (1.0 / best[k] for k in runs)
            print(
                f"forced_response, patterns/s: direct {r_slow:.1f}, fast path {r_fast:.1f}, "
                f"reduced {r_red:.0f}"
            )
            print(
                f"  fast / direct {r_fast / r_slow:.2f}x; reduced / fast {r_red / r_fast:.0f}x; "
                f"reduced / direct {r_red / r_slow:.0f}x"
            )
            eos = np.array(EOS)
            with threadpool_limits(1, "blas"):
                e_slow = rate(16, slow._eig, d[:16])
                e_fast = rate(16, fast._eig, d[:16])
                e_ms = rate(16, fast.modal_system, d[:16], eos)
            print(
                f"eigen stage (one thread), patterns/s: direct {e_slow:.1f}, fast all DOFs "
                f"{e_fast:.1f} ({e_fast / e_slow:.2f}x), fast modal_system at the force/"
                f"response DOFs {e_ms:.1f} ({e_ms / e_slow:.2f}x)"
            )
        a = patopt.forced_response(fast, d[:nb], EOS).amplification
        b = patopt.forced_response(slow, d[:nb], EOS).amplification
        print(f"AF fast vs direct path: max relative difference {np.abs(a / b - 1).max():.1e}")
        err_fast, err_slow = reference_errors(fast, slow, args.n_reference)
        print(
            f"AF against a refined dense solve ({args.n_reference} patterns + tuned, 3 EOs): "
            f"fast path {err_fast:.1e}, direct path {err_slow:.1e}"
        )
        print("reduced model (families 0, 1 + residual) AF error vs the exact engine:")
        print("  range   patterns   max error   mean error   exact max AF")
        for r in ranges:
            n = args.n_target if r == 0.05 else args.n
            dd = patterns(n, r, 3)
            ex = patopt.forced_response(fast, dd, EOS).amplification
            rd = patopt.forced_response(red, dd, EOS).amplification
            err = np.abs(rd / ex - 1)
            print(
                f"  +-{r:4.0%}   {n:8d}   {err.max():9.3%}   {err.mean():10.4%}   {ex.max():.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
