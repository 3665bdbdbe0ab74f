"""Throughput of the forced-response engine against a naive baseline, same process.

    python benchmarks/bench_engine.py [--patterns 2000] [--baseline-patterns 8] [--repeat 7]
    python benchmarks/bench_engine.py --fe --run     # also the FE sector and patopt run

For N = 26 blades, random +-2 % patterns and engine orders 3, 6, 13 it prints the
pattern x EO evaluations per second of :func:`patopt.forced_response` for the
``LumpedDisc`` and its ``FamilyModel``, and of a naive baseline: a dense complex solve
of the full system at each of 2,000 grid frequencies over the band, per pattern and EO.
The ratio compares the two. It also reports the baseline's own peak error (a fixed grid
is not exact), which the engine does not have, and the engine's time over the batched
eigen-decompositions alone (the target is 2x).

``--fe`` adds ``bench_fe.py`` in the same process (the 26 x 20 FE sector: direct path,
fast path and reduced model, speed ratios and AF errors, quick settings unless
``--fe-args`` says otherwise) and ``--run`` adds ``bench_run.py`` (200 trials of
``patopt run`` on the journal storage against the former SQLite path).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import patopt

EOS = [3, 6, 13]


def naive_peaks(model, d, eos, band, n_grid=2000):
    """Dense direct solve at n_grid frequencies; max over the grid per blade and EO."""
    k, m = model.matrices(d[None])[0][0], model.matrices(d[None])[1][0]
    w = np.linspace(band[0], band[1], n_grid)
    out = []
    n_dof = k.shape[0]
    blade = np.arange(0, n_dof, 2)
    for e in eos:
        f = np.zeros(n_dof, complex)
        f[blade] = np.exp(2j * np.pi * e * np.arange(model.n_blades) / model.n_blades)
        a = k[None] * (1 + 1j * model.loss_factor) - (w**2)[:, None, None] * m[None]
        x = np.linalg.solve(a, np.broadcast_to(f, (n_grid, n_dof))[..., None])[..., 0]
        out.append(np.abs(x[:, blade]).max(axis=0))
    return np.array(out)


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patterns", type=int, default=2000)
    ap.add_argument("--baseline-patterns", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=7, help="interleaved repeats (best of)")
    ap.add_argument("--fe", action="store_true", help="also run bench_fe.py")
    ap.add_argument(
        "--fe-args",
        default="--n-target 200 --n 50 --ranges 0.05,0.2,0.4",
        help="arguments for bench_fe.py (default: quick)",
    )
    ap.add_argument("--run", action="store_true", help="also run bench_run.py")
    ap.add_argument("--run-args", default="", help="arguments for bench_run.py")
    args = ap.parse_args(argv)

    lumped = patopt.LumpedDisc(
        n_blades=26,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=0.05,
        loss_factor=0.003,
    )
    fmm = patopt.FamilyModel.from_cyclic(lumped)
    d = np.random.default_rng(0).uniform(-0.02, 0.02, (args.patterns, 26))
    evals = args.patterns * len(EOS)

    # the floor: the batched eigen-decompositions alone, split over two threads as the
    # engine splits them (single-threaded BLAS, chunks of the engine's size)
    from patopt.engine import response as engine

    def eig_only():
        with engine._single_threaded_blas():
            for i in range(0, len(d), engine.CHUNK):
                c = d[i : i + engine.CHUNK]
                half = len(c) // 2
                f = engine._pool().submit(lumped._eig, c[:half])
                lumped._eig(c[half:])
                f.result()

    rates = {}
    models = (("LumpedDisc", lumped), ("FamilyModel", fmm))
    for _, model in models:
        patopt.forced_response(model, d[:8], EOS)  # compile kernels, warm caches
    eig_only()
    # interleaved repeats, best of each: a loaded machine slows both alike
    best = {name: np.inf for name, _ in models}
    t_eig = np.inf
    ratios = []  # engine / eig of adjacent runs: load bursts hit both of a pair alike
    for _ in range(args.repeat):
        for name, model in models:
            t = _timed(lambda m=model: patopt.forced_response(m, d, EOS))
            best[name] = min(best[name], t)
            if name == "LumpedDisc":
                t_engine = t
        t = _timed(eig_only)
        t_eig = min(t_eig, t)
        ratios.append(t_engine / t)
    for name, _ in models:
        rates[name] = evals / best[name]
        print(
            f"{name:12s} {args.patterns} patterns x {len(EOS)} EOs in {best[name]:.3f} s: "
            f"{rates[name]:,.0f} evaluations/s"
        )
    print(
        f"eigen-decompositions alone (LumpedDisc): {evals / t_eig:,.0f} evaluations/s; "
        f"engine / eig time: best / best {evals / rates['LumpedDisc'] / t_eig:.2f}x, "
        f"median of adjacent pairs {np.median(ratios):.2f}x "
        f"(range {min(ratios):.2f}-{max(ratios):.2f}; target <= 2)"
    )

    nb = args.baseline_patterns
    res = patopt.forced_response(lumped, d[:nb], EOS)
    t0 = time.perf_counter()
    naive = np.array([naive_peaks(lumped, d[b], EOS, res.band[b]) for b in range(nb)])
    dt = time.perf_counter() - t0
    naive_rate = nb * len(EOS) / dt
    exact = res.blade_peaks * res.tuned_peak[None, None, :]
    grid_err = np.abs(naive.transpose(0, 2, 1) / exact - 1).max()
    print(
        f"naive baseline (dense solve at 2,000 frequencies): {naive_rate:,.1f} evaluations/s "
        f"(worst peak error of the grid {grid_err:.1e})"
    )
    for name, rate in rates.items():
        print(f"ratio {name} / naive: {rate / naive_rate:,.0f}x")

    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    if args.fe:
        import bench_fe

        print("\n# FE sector (bench_fe.py " + args.fe_args + ")", flush=True)
        bench_fe.main(args.fe_args.split())
    if args.run:
        import bench_run

        print("\n# patopt run storage (bench_run.py " + args.run_args + ")", flush=True)
        bench_run.main(args.run_args.split())


if __name__ == "__main__":
    main()
