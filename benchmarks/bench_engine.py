"""Throughput of the forced-response engine against a naive baseline, same process.

    python benchmarks/bench_engine.py [--patterns 2000] [--baseline-patterns 8] [--repeat 7]
    python benchmarks/bench_engine.py --fe --run     # also the FE sector and patopt run
    python benchmarks/bench_engine.py --sizes 26,92,140   # per-stage cost at sequencing sizes
    python benchmarks/bench_engine.py --chunks 26,92,140  # 512-pattern chunks vs bounded

For N = 26 blades, random +-2 % patterns and engine orders 3, 6, 13 it prints the
pattern x EO evaluations per second of :func:`patopt.forced_response` for the
``LumpedDisc`` and its ``FamilyModel``, and of a naive baseline: a dense complex solve
of the full system at each of 2,000 grid frequencies over the band, per pattern and EO.
The ratio compares the two. It also reports the baseline's own peak error (a fixed grid
is not exact), which the engine does not have, and the engine's time over the batched
eigen-decompositions alone (the target is 2x).

``--sizes`` (alone: the default section is skipped) profiles
:func:`patopt.engine.response.amplification` per (order, draw) pattern at the sequencing
sizes: the shipped 26-blade fan, and at 92 and 140 blades the ``LumpedDisc`` that
``bench_sequence.py --speed`` builds and a ``FanDisc`` with the fan's parameters (its disc
curve resampled; nobody tuned on it). Batches like the search's (1 and 2 orders x 20
draws) and like validation's (512 patterns). Per stage it prints the CPU time per
pattern of one thread (eigen-decompositions, the rest of the modal system, sampling
resolvent, sampling product, row maxima, Newton, the rest), then patterns per second of
the engine as shipped (the batch split over two threads) against the same engine
serial, two bit-identical trims of the modal system that were measured and not
adopted (a fused ``S K S`` formation and one real product for the modal force) and the
eigen-solve against ``eigvalsh`` and LAPACK ``dsyevr`` for the band's N eigenpairs only,
each with wall time, CPU time and the load average. Run it without ``nice``: niced on a
loaded machine, the two threads wait on each other's time slices and the serial engine
wins the wall time; at normal priority the split wins (see docs/theory/engine.md).

``--chunks`` (alone) times 512-pattern calls (validation's size) with the former fixed
512-pattern chunks against chunks bounded by ``CHUNK_BYTES`` (the same values, asserted)
on the same cases plus a ``FamilyModel`` of each lumped disc.

``--fe`` adds ``bench_fe.py`` in the same process (the 26 x 20 FE sector: direct path,
fast path and reduced model, speed ratios and AF errors, quick settings unless
``--fe-args`` says otherwise) and ``--run`` adds ``bench_run.py`` (200 trials of
``patopt run`` on the journal storage against the former SQLite path).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time
from pathlib import Path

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


def _cpu(fn, repeat):
    """Median and best thread CPU time of ``fn()`` over ``repeat`` calls (s)."""
    times = []
    for _ in range(repeat):
        c0 = time.thread_time()
        fn()
        times.append(time.thread_time() - c0)
    return float(np.median(times)), min(times)


def _sequencing_cases(sizes):
    """(label, model) at the sequencing sizes (see the module docstring)."""
    from patopt.config import load_config
    from patopt.models.fan import disc_stiffness_curve

    root = Path(__file__).resolve().parent.parent
    for n in sizes:
        if n == 26:
            yield "fan26 (configs)", load_config(root / "configs" / "sequence_example.toml").model
            continue
        yield f"lumped{n} (bench_sequence)", patopt.LumpedDisc(
            n_blades=n, blade_mass=1.0, disc_mass=1.0, blade_stiffness=1.0,
            disc_stiffness=1.0, coupling_stiffness=0.02, loss_factor=0.003,
        )  # fmt: skip
        # fan26's calibrated curve (configs/models/fan26.toml), resampled at N blades
        kd = disc_stiffness_curve(n, 16.3279, 16.3279 * 4.85101, 3.62819, 3.78959)
        yield f"fan{n} (fan26 curve)", patopt.FanDisc(
            n_blades=n, blade_mass=1.0, disc_mass=0.377184, blade_stiffness=1.0,
            disc_stiffness=kd, loss_factor=0.003,
        )  # fmt: skip


def _search_batch(n, orders, seed=0):
    """``orders`` arrangements of +-2 % blades, each under 20 draws of +-0.5 % (B, n)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, n, orders]))
    base = rng.uniform(-0.02, 0.02, (orders, 1, n))
    return (base + rng.uniform(-0.005, 0.005, (orders, 20, n))).reshape(-1, n)


def _stages(model, d, eos, repeat):
    """Thread CPU time per pattern (us) of each stage of amplification, serial."""
    from patopt.engine import kernels
    from patopt.engine import response as engine

    b, out = len(d), {}
    with engine._single_threaded_blas():
        cyc = getattr(model, "cyclic", model)
        a = _former_scaled(cyc, d)
        out["eigh"] = _cpu(lambda: np.linalg.eigh(a), repeat)[0]
        ms_t = _cpu(lambda: model.modal_system(d, eos), repeat)[0]
        out["rest of modal system"] = ms_t - out["eigh"]
        ms = model.modal_system(d, eos)
        s_lo, s_hi, pts = engine._band_and_seeds(ms, None)
        first, stop, _ = ms.band_modes.indices(ms.poles.shape[1])
        g = np.empty((b, stop - first, len(eos) * pts.shape[1]), np.complex64)
        out["sampling resolvent"] = _cpu(
            lambda: kernels.weighted_resolvent(
                ms.poles, ms.modal_force, pts, first, stop - first, g
            ),
            repeat,
        )[0]
        a32, g32 = ms.response[:, :, first:stop].astype(np.float32), g.view(np.float32)
        prod = np.matmul(a32, g32)  # reused, as the engine reuses its scratch buffer
        out["sampling product"] = _cpu(lambda: np.matmul(a32, g32, prod), repeat)[0]
        sampled = engine._sampled_response(ms, pts, None)
        out["row maxima"] = _cpu(lambda: kernels.row_best(sampled), repeat)[0]
        best = kernels.row_best(sampled).reshape(b, -1, len(eos))
        keep = best >= np.float32(1.0 - engine.ROW_MARGIN) * best.max(axis=1)[:, None, :]
        jobs = np.flatnonzero(keep.reshape(b, -1))
        out["Newton"] = _cpu(
            lambda: kernels.refine_rows(
                sampled, pts, ms.response, ms.modal_force, ms.poles, ms.relative_width,
                s_lo, s_hi, engine.SEED_MARGIN, engine.NEWTON_TOL, engine.MAX_NEWTON, jobs,
            ),
            repeat,
        )[0]  # fmt: skip
        serial = _serial_engine()
        with serial:
            total = _cpu(lambda: engine.amplification(model, d, eos), repeat)[0]
    out["the rest (bands, checks, Python)"] = total - sum(out.values())
    return {k: v / b * 1e6 for k, v in out.items()}, total / b * 1e6, float(keep.mean())


def _former_scaled(cyc, d):
    """The mass-normalised stiffness ``S K S`` as CyclicModel._eig forms it (B, n, n)."""
    nb, n = cyc.n_blades, cyc.n_sector_dofs
    u = (1.0 + d) ** -2 - 1.0
    diag = (
        np.diag(cyc.sector_mass)[None, None, :]
        + u[:, :, None] * np.diag(cyc.blade_mass_matrix)[None, None, :]
    )
    scale = 1.0 / np.sqrt(diag.reshape(len(d), nb * n))
    return cyc._tuned_stiffness()[None] * (scale[:, :, None] * scale[:, None, :])


class _serial_engine:
    """The engine with its two-thread split turned off (numba kernels on one thread)."""

    def __enter__(self):
        import numba

        from patopt.engine import response as engine

        self.saved = engine._modal_system, engine._matmul_two_threads, numba.get_num_threads()
        engine._modal_system = lambda model, d, eos: model.modal_system(d, eos)
        engine._matmul_two_threads = lambda a, b, out=None: np.matmul(a, b, out)
        numba.set_num_threads(1)
        return self

    def __exit__(self, *exc):
        import numba

        from patopt.engine import response as engine

        engine._modal_system, engine._matmul_two_threads, threads = self.saved
        numba.set_num_threads(threads)


def _rates(model, d, eos, repeat):
    """Patterns/s of amplification: shipped (two threads) vs serial, interleaved."""
    from patopt.engine.response import amplification

    out = {"two threads": [], "serial": []}
    results = {}
    for _ in range(repeat):
        for name in out:
            ctx = _serial_engine() if name == "serial" else contextlib.nullcontext()
            with ctx:
                t, c = time.perf_counter(), time.process_time()
                results[name] = amplification(model, d, eos)
                out[name].append((time.perf_counter() - t, time.process_time() - c))
    assert np.array_equal(results["two threads"], results["serial"])  # bit for bit
    return {k: (min(w for w, _ in v), min(c for _, c in v)) for k, v in out.items()}


def sizes_section(sizes, repeat=5):
    """Print the per-stage profile and the rates at the sequencing sizes."""
    from patopt.engine import response as engine
    from patopt.engine.response import amplification

    eos = np.array([3, 6, 13])
    print("# amplification per (order, draw) pattern, EOs 3, 6, 13 (thread CPU us/pattern)")
    for label, model in _sequencing_cases(sizes):
        n = model.n_blades
        amplification(model, _search_batch(n, 1)[:4], eos)  # compile, tuned reference
        for orders in (1, 2, 26):
            d = _search_batch(n, orders)[:512]  # 26 orders: 512 patterns, one chunk
            stages, total, kept = _stages(model, d, eos, repeat)
            parts = ", ".join(f"{k} {v:.0f} ({v / total:.0%})" for k, v in stages.items())
            load = os.getloadavg()[0]
            print(
                f"{label}, B = {len(d)}: serial total {total:.0f} us: {parts}; "
                f"rows refined {kept:.0%} (load {load:.1f})",
                flush=True,
            )
            for name, (wall, cpu) in _rates(model, d, eos, repeat).items():
                b = len(d)
                print(
                    f"    {name:11s}: {b / wall:8.0f} patterns/s wall ({wall / b * 1e3:.3f} "
                    f"ms/pattern), {cpu / b * 1e3:.3f} ms CPU/pattern, "
                    f"load {os.getloadavg()[0]:.1f}",
                    flush=True,
                )
        with engine._single_threaded_blas():  # threaded BLAS: 40x slower at load 15
            _trims(model, _search_batch(n, 2), eos, repeat)


def _trims(model, d, eos, repeat):
    """The two bit-identical trims of the modal system, A/B against the shipped forms, and
    the eigen-solve against its eigenvalues alone and the band's eigenvectors alone."""
    fused = _fused_scaled()
    cyc = getattr(model, "cyclic", model)
    a_old = _former_scaled(cyc, d)
    nb, n = cyc.n_blades, cyc.n_sector_dofs
    scale = np.sqrt(a_old.diagonal(axis1=1, axis2=2) / np.diag(cyc._tuned_stiffness()))
    assert np.allclose(fused(cyc._tuned_stiffness(), scale), a_old)
    lam, modes = cyc._eig(d)
    force = cyc._force(eos)
    mt = np.swapaxes(modes, 1, 2)
    old_mf = (mt @ force.real) + 1j * (mt @ force.imag)
    both = mt @ np.concatenate([force.real, force.imag], axis=1)
    assert np.array_equal(old_mf.real, both[..., : len(eos)])
    assert np.array_equal(old_mf.imag, both[..., len(eos) :])
    fr, fi = force.real, force.imag
    f2 = np.concatenate([fr, fi], axis=1)
    k = cyc._tuned_stiffness()
    times = {
        "S K S numpy": _cpu(lambda: _former_scaled(cyc, d), repeat)[0],
        "S K S fused": _cpu(lambda: fused(k, scale), repeat)[0],
        "modal force 2 products": _cpu(lambda: (mt @ fr) + 1j * (mt @ fi), repeat)[0],
        "modal force 1 product": _cpu(lambda: mt @ f2, repeat)[0],
        "eigh": _cpu(lambda: np.linalg.eigh(a_old), repeat)[0],
        "eigvalsh": _cpu(lambda: np.linalg.eigvalsh(a_old), repeat)[0],
        "scipy evr, band vectors only": _cpu(lambda: _band_vectors(a_old, nb), repeat)[0],
    }
    print("    trims (not adopted; us/pattern): " + ", ".join(
        f"{k} {v / len(d) * 1e6:.0f}" for k, v in times.items()) + f" (n = {nb * n}, load "
        f"{os.getloadavg()[0]:.1f})", flush=True)  # fmt: skip


def _band_vectors(a, count):
    """The lowest ``count`` eigenpairs only, by LAPACK ``dsyevr`` (one matrix at a time)."""
    import scipy.linalg

    for x in a:
        scipy.linalg.eigh(x, subset_by_index=[0, count - 1], driver="evr", check_finite=False)


def _fused_scaled():
    import numba

    @numba.njit(cache=False, nogil=True)
    def scaled_symmetric(k, scale):  # pragma: no cover - compiled
        n_b, n = scale.shape
        out = np.empty((n_b, n, n))
        for b in range(n_b):
            for i in range(n):
                si = scale[b, i]
                for j in range(n):
                    out[b, i, j] = k[i, j] * (si * scale[b, j])
        return out

    return scaled_symmetric


def chunks_section(sizes, repeat=3, patterns=512):
    """Validation-sized batches: the former fixed 512-pattern chunks against the chunks
    bounded by ``CHUNK_BYTES`` (same values, asserted), interleaved, wall and CPU."""
    from patopt.engine import response as engine
    from patopt.engine.response import amplification

    eos = np.array([3, 6, 13])
    cases = list(_sequencing_cases(sizes))
    cases += [  # a FamilyModel too (n_dof = N; its modal arrays are small)
        (f"family{m.n_blades} (of the lumped disc)", patopt.FamilyModel.from_cyclic(m))
        for label, m in cases
        if label.startswith("lumped")
    ]
    print(f"# {patterns} patterns per call (validation-like), EOs 3, 6, 13")
    for label, model in cases:
        d = _search_batch(model.n_blades, -(-patterns // 20))[:patterns]
        amplification(model, d[:20], eos)
        runs, out = {"former 512": [], "bounded": []}, {}
        for _ in range(repeat):
            for name in runs:
                saved = engine.CHUNK_BYTES
                if name == "former 512":
                    engine.CHUNK_BYTES = 2**62
                try:
                    t, c = time.perf_counter(), time.process_time()
                    out[name] = amplification(model, d, eos)
                    runs[name].append((time.perf_counter() - t, time.process_time() - c))
                finally:
                    engine.CHUNK_BYTES = saved
        assert np.array_equal(out["former 512"], out["bounded"])
        (w0, c0), (w1, c1) = (
            (np.median([w for w, _ in v]), np.median([c for _, c in v])) for v in runs.values()
        )
        step = engine._chunk_size(model.n_blades, len(eos))
        print(
            f"{label}: chunk 512 -> {step}: CPU {c0 / patterns * 1e3:.2f} -> "
            f"{c1 / patterns * 1e3:.2f} ms/pattern ({c0 / c1:.2f}x), wall "
            f"{w0 / patterns * 1e3:.2f} -> {w1 / patterns * 1e3:.2f} ms/pattern "
            f"({w0 / w1:.2f}x; median of {repeat}, load {os.getloadavg()[0]:.1f})",
            flush=True,
        )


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
    ap.add_argument(
        "--sizes", default="", help="e.g. 26,92,140: per-stage cost at sequencing sizes (alone)"
    )
    ap.add_argument(
        "--chunks", default="", help="e.g. 26,92,140: former 512-pattern chunks vs bounded (alone)"
    )
    args = ap.parse_args(argv)
    if args.sizes:
        sizes_section([int(v) for v in args.sizes.split(",")], repeat=args.repeat)
        return
    if args.chunks:
        chunks_section([int(v) for v in args.chunks.split(",")], repeat=args.repeat)
        return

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
