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

With ``--sizes`` it measures the sparse path at scale instead: for each sector size
(the example generator refined, a grillage blade of ``size // 200`` strips of 100
elements; 26 sectors) the component-mode-mistuning model (:class:`patopt.CMMModel`,
families 0 and 1, mass mistuning): its build time and peak memory (each size in its own
process, ``ru_maxrss``), the per-pattern cost (ms per pattern and engine order, and its
ratio to the smallest size's in the same run), and the AF error at +-5 % and +-20 %
(worst and mean over ``--n-reference`` patterns per range, e.g. ``3,2``, each at every
engine order of ``--reference-eos``) against the sparse exact reference
(:func:`patopt.testing.sparse_reference`: the whole mistuned disc's modes around the
band plus the series of the others from one sparse LU, confirmed by a sparse LU solve
at the peak; its self-check and time per pattern are printed beside, and every result
to stderr as it comes). ``--max-gb`` skips, with a printed note, a reference pattern
that would pass it or the machine's available memory (the first call's need
extrapolated from the disc LU's entries, :func:`reference_gb`), and a watchdog stops
the process if its resident memory passes it anyway.
``--sector close`` and ``--sector rim`` run the same sizes on two sectors nothing was
tuned on (a soft disc web: families 0 and 1 close; a thin rim: a disc-dominated first
family); ``--mesh ... --mesh-reference`` adds the same AF error columns to the mesh
plate's table.

With ``--mesh`` (needs the ``mesh`` extra) it measures the mesh path on the flat annular
plate of tests/test_fe_mesh.py (24 sectors, 10-node tetrahedra, or 20-node bricks with
``--bricks``; a sector nothing was
tuned on): per mesh (``radial x circ`` bricks) the assembly and CMM build time, the
per-pattern cost, and the error of the 12 lowest mistuned frequencies at +-5 % against
shift-invert Lanczos on the whole sparse mistuned disc.

Usage::

    python benchmarks/bench_fe.py                 # 1,000 patterns at +-5 %, 200 elsewhere
    python benchmarks/bench_fe.py --mesh 8x2,12x3
    python benchmarks/bench_fe.py --mesh 8x2,12x3 --bricks
    python benchmarks/bench_fe.py --n-target 200 --n 50 --quick
    python benchmarks/bench_fe.py --sizes 200,2000,20000 --n-reference 3,2 --max-gb 11
    python benchmarks/bench_fe.py --sizes 200,2000 --n-reference 3 --sector close
    python benchmarks/bench_fe.py --mesh 8x2 --mesh-reference --n-reference 2
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import os
import resource
import subprocess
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


def _example_module():
    spec = importlib.util.spec_from_file_location(
        "make_example_sector", ROOT / "studies/make_example_sector.py"
    )
    mes = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mes)
    return mes


#: Sector variants of ``--sizes`` (``--sector``): the generator's beam/grillage sector, and
#: two it was not tuned on (the CMM accuracy tests' unseen sectors at scale): a soft disc
#: web (families 0 and 1 close: family 1 inside family 0's range at low ND) and a thin
#: rim (a disc-dominated first family).
SECTORS = {
    "grillage": {},
    "close": {"web_stiffness": 4.0e5},
    "rim": {"ring_section": (0.030, 0.006)},
}
#: Mistuning ranges of the AF error columns.
ERROR_RANGES = (0.05, 0.20)


def _cmm_of_size(mes, size: int, sector: str = "grillage"):
    strips, elements = (1, max(1, (size - 6) // 2)) if size < 400 else (size // 200, 100)
    s = mes.example_sector(
        sparse=True, blade_elements=elements, blade_strips=strips, **SECTORS[sector]
    )
    keys = ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs")
    return patopt.CMMModel(
        n_blades=26,
        sector_stiffness=s["stiffness"],
        sector_mass=s["mass"],
        loss_factor=0.003,
        blade_mass_matrix=s["blade_mass"],
        families=[0, 1],
        **{k: s[k] for k in keys},
    )


def af_errors(
    model,
    n_reference,
    n_blades: int,
    eos,
    seed: int = 5,
    max_gb=None,
    expect_gb: float = 0.0,
    every_eo: bool = False,
    start: int = 0,
) -> dict:
    """AF error of ``model`` against :func:`patopt.testing.sparse_reference` at each of
    :data:`ERROR_RANGES`: ``n_reference`` patterns per range (an int, or one count per
    range), engine orders ``eos`` cycled (``every_eo``: each pattern at every one of
    them); the worst and mean
    ``|AF / AF_ref - 1|``, the reference's own self-check (largest ``confirm_error``)
    and its time per pattern and engine order. The ranges' patterns are interleaved
    (+-5 % #1, +-20 % #1, +-5 % #2, ...) and every result is printed to stderr as it
    comes (a long run cut short keeps what it measured). With ``max_gb``, a pattern is
    skipped with a printed note when the memory it is expected to reach would pass
    ``max_gb``, or its growth over the resident memory now the machine's available
    memory less 1 GB (a shared machine): before the first call, the resident memory
    plus ``expect_gb`` (:func:`reference_gb`); after it, the peak so far (every call
    on one model needs about the same; the first one also holds the tuned disc).
    ``start``: the first pattern per range (a later run continuing an earlier one)."""
    from patopt.testing import sparse_reference

    counts = [n_reference] * len(ERROR_RANGES) if np.ndim(n_reference) == 0 else n_reference
    draws = {
        r: np.random.default_rng(np.random.SeedSequence([seed, int(r * 1000)])).uniform(
            -r, r, (int(c), n_blades)
        )
        for r, c in zip(ERROR_RANGES, counts, strict=True)
    }
    rows = {r: dict(errors=[], confirm=[], times=[], cpu=[], skipped=0) for r in ERROR_RANGES}
    done = 0
    for i in range(int(start), max(counts, default=0)):
        for r in ERROR_RANGES:
            if i >= len(draws[r]):
                continue
            for e in eos if every_eo else [eos[i % len(eos)]]:
                now, free = _resident_gb(), _available_gb()
                need = _peak_gb() if done else now + float(expect_gb)
                if max_gb is not None and (need > max_gb or need - now > free - 1.0):
                    rows[r]["skipped"] += 1
                    _note(
                        f"skipped +-{r:.0%} #{i} EO {e}: expected {need:.2f} GB (resident "
                        f"{now:.2f} GB) > {max_gb} GB, or its growth more than the machine's "
                        f"{free:.1f} GB available - 1"
                    )
                    continue
                af = patopt.forced_response(model, draws[r][i], e).amplification.item()
                t, c = time.perf_counter(), time.process_time()
                ref = sparse_reference(model, draws[r][i], e, details=True)
                row = rows[r]
                row["times"].append(time.perf_counter() - t)
                row["cpu"].append(time.process_time() - c)
                row["errors"].append(abs(af / ref["amplification"] - 1))
                row["confirm"].append(ref["confirm_error"])
                done += 1
                _note(
                    f"+-{r:.0%} #{i} EO {e}: AF {af:.7f}, reference {ref['amplification']:.7f}, "
                    f"error {row['errors'][-1]:.1e}, self-check {ref['confirm_error']:.0e}; "
                    f"{row['times'][-1]:.0f} s wall, {row['cpu'][-1]:.0f} s CPU, load "
                    f"{os.getloadavg()[0]:.1f}, peak {_peak_gb():.2f} GB"
                )
    out = {}
    for r, row in rows.items():
        key = f"{round(100 * r)}"
        errors = row["errors"]
        out[f"err{key}_max"] = max(errors) if errors else float("nan")
        out[f"err{key}_mean"] = float(np.mean(errors)) if errors else float("nan")
        out[f"err{key}_n"] = len(errors)
        out[f"err{key}_skipped"] = row["skipped"]
        out[f"ref{key}_confirm"] = max(row["confirm"]) if errors else float("nan")
        out[f"ref{key}_s"] = float(np.mean(row["times"])) if errors else float("nan")
        out[f"ref{key}_cpu_s"] = float(np.mean(row["cpu"])) if errors else float("nan")
    return out


def _resident_gb() -> float:
    page = os.sysconf("SC_PAGE_SIZE")
    return int(Path("/proc/self/statm").read_text().split()[1]) * page / 2**30


def _peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def _watch_memory(max_gb: float, every: float = 0.5) -> None:
    """Stop the process (exit code 3, a note on stderr) as soon as its resident memory
    passes ``max_gb`` or the machine's available memory falls below 1 GB: a watchdog
    thread, since an address-space cap does not fit SuperLU (its virtual size was 4x
    its resident peak on the 20,006-DOF disc: 11.4 GB against 2.9 GB)."""
    import threading

    def watch():
        while True:
            rss = _resident_gb()
            free = _available_gb()
            if rss > max_gb or free < 1.0:
                _note(
                    f"memory watchdog: resident {rss:.2f} GB (cap {max_gb} GB), "
                    f"{free:.1f} GB available"
                )
                os._exit(3)
            time.sleep(every)

    threading.Thread(target=watch, daemon=True).start()


def _available_gb() -> float:
    """The machine's available memory (``MemAvailable``, GB; infinite if unknown)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) / 2**20
    except OSError:
        pass
    return float("inf")


def _note(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


#: Engine orders of the AF error columns (every pattern at each).
REFERENCE_EOS = (3, 6)
#: Bytes of reference memory per entry of the disc's LU factor (:func:`reference_gb`),
#: from the growth of the process's peak over the first reference call (the tuned and a
#: mistuned disc, each window's real LU kept, a complex LU for the confirmation): 2.2 GB
#: at 32.0 M entries (20,006 DOFs, grillage), 0.22 GB at 1.6 M (2,006 DOFs).
BYTES_PER_ENTRY = 70.0


def reference_gb(model) -> tuple[float, int]:
    """The reference's expected memory growth on its first call (GB) and the disc LU's
    entries, from one sector interior's minimum-degree factor times the sectors (the
    sector-by-sector order of :func:`patopt.testing.disc_order`)."""
    import scipy.sparse
    import scipy.sparse.linalg

    sector = model._ops["sector"]
    inner = np.setdiff1d(np.arange(sector.n_dofs), sector._cache["pos"])
    full = sector._cache["keep"][inner]
    a = abs(scipy.sparse.csr_array(sector.stiffness)) + abs(scipy.sparse.csr_array(sector.mass))
    block = scipy.sparse.csc_array(a[full][:, full])
    block = block + scipy.sparse.diags_array(np.asarray(block.sum(axis=1)).ravel() + 1.0)
    lu = scipy.sparse.linalg.splu(
        scipy.sparse.csc_array(block),
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )
    entries = model.n_blades * (lu.L.nnz + lu.U.nnz)
    return 0.2 + BYTES_PER_ENTRY * entries / 2**30, int(entries)


def one_size(
    size: int,
    n_reference,
    sector: str = "grillage",
    n_patterns: int = 64,
    eos=REFERENCE_EOS,
    max_gb=None,
    start: int = 0,
) -> dict:
    """Build, time and check the CMM model of one sector size (run in its own process)."""
    if max_gb is not None:
        _watch_memory(max_gb)
    mes = _example_module()
    load0 = os.getloadavg()[0]
    t, c = time.perf_counter(), time.process_time()
    model = _cmm_of_size(mes, size, sector)  # the sector's assembly included
    t_build, c_build = time.perf_counter() - t, time.process_time() - c
    load1 = os.getloadavg()[0]
    d = patterns(n_patterns, 0.05, 5)
    patopt.forced_response(model, d[:4], EOS)  # warm
    t = time.perf_counter()
    patopt.forced_response(model, d, EOS)
    per = (time.perf_counter() - t) / (len(d) * len(EOS))
    warnings.simplefilter("ignore", patopt.models.reduced.ReducedRangeWarning)
    expect, entries = reference_gb(model) if np.any(np.asarray(n_reference)) else (0.0, 0)
    _note(
        f"{size} DOFs ({sector}): built in {t_build:.1f} s ({c_build:.1f} s CPU, load "
        f"{load0:.1f} / {load1:.1f}), peak {_peak_gb():.2f} GB; {1e3 * per:.2f} ms per pattern "
        f"x EO; the reference's disc LU {entries:,} entries, expected growth {expect:.2f} GB"
    )
    return dict(
        size=int(model._ops["sector"].n_dofs),
        sector=sector,
        build_s=t_build,
        build_cpu_s=c_build,
        load_before_after=[load0, load1],
        peak_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        ms_per_pattern_eo=1e3 * per,
        n_reduced=model.n_reduced,
        n_reference=n_reference,
        reference_eos=list(eos),
        load=os.getloadavg()[0],
        reference_entries=entries,
        reference_expected_gb=expect,
        reference_start=int(start),
        **af_errors(
            model, n_reference, 26, eos, max_gb=max_gb, expect_gb=expect, every_eo=True, start=start
        ),
        reference_peak_gb=_peak_gb(),
        reference_load=os.getloadavg()[0],
    )


def interleaved(sizes, repeat: int = 3) -> None:
    """Per-pattern cost of several sizes in one process, interleaved, best of ``repeat``
    (a loaded machine slows them alike): the mesh-independence ratio."""
    mes = _example_module()
    models = {size: _cmm_of_size(mes, size) for size in sizes}
    d = patterns(64, 0.05, 5)
    best = dict.fromkeys(models, np.inf)
    for m in models.values():
        patopt.forced_response(m, d[:4], EOS)
    for _ in range(repeat):
        for size, m in models.items():
            t = time.perf_counter()
            patopt.forced_response(m, d, EOS)
            best[size] = min(best[size], (time.perf_counter() - t) / (len(d) * len(EOS)))
    base = best[sizes[0]]
    for size, m in models.items():
        print(
            f"{size:>7,} DOFs: reduced {m.n_reduced}, {1e3 * best[size]:.2f} ms per pattern x EO, "
            f"{best[size] / base:.2f}x the first"
        )


def sizes_table(sizes, n_reference, sector: str = "grillage", extra=()) -> None:
    """One process per size (its own peak memory), then the table."""
    rows = []
    counts = ",".join(str(v) for v in np.atleast_1d(n_reference))
    for size in sizes:
        argv = [sys.executable, __file__, "--one-size", str(size)]
        argv += ["--n-reference", counts, "--sector", sector, *extra]
        out = subprocess.run(argv, stdout=subprocess.PIPE, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), flush=True)
    base = rows[0]["ms_per_pattern_eo"]
    print(
        f"\n{sector} sector; AF error against the sparse reference, worst / mean over "
        f"{counts} patterns per range (reference self-check, s per pattern and EO)\n"
        "| sector DOFs | whole disc | reduced DOFs | build | peak memory | per pattern x EO |"
        " vs smallest | AF error +-5 % | AF error +-20 % | load |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['size']:,} | {26 * r['size']:,} | {r['n_reduced']} | {r['build_s']:.1f} s | "
            f"{r['peak_gb']:.2f} GB | {r['ms_per_pattern_eo']:.2f} ms | "
            f"{r['ms_per_pattern_eo'] / base:.2f}x | {_err_cell(r, 5)} | {_err_cell(r, 20)} | "
            f"{r['load']:.1f} |"
        )
    build_timings(rows)


def build_timings(rows) -> None:
    """Build wall and CPU time beside the load average (a shared machine)."""
    print("\n| sector DOFs | build wall | build CPU | load average before / after |")
    print("|---|---|---|---|")
    for r in rows:
        lo, hi = r["load_before_after"]
        print(
            f"| {r['size']:,} | {r['build_s']:.1f} s | {r['build_cpu_s']:.1f} s | "
            f"{lo:.1f} / {hi:.1f} |"
        )


def _err_cell(r: dict, key: int) -> str:
    n, skipped = r.get(f"err{key}_n"), r.get(f"err{key}_skipped", 0)
    if n == 0:
        return f"not measured ({skipped} skipped: memory)" if skipped else "not measured"
    count = "" if n is None else f"{n} pattern x EO, "
    return (
        f"{r[f'err{key}_max']:.1e} / {r[f'err{key}_mean']:.1e} "
        f"({count}{r[f'ref{key}_confirm']:.0e}, {r[f'ref{key}_s']:.0f} s)"
    )


def mesh_table(grids, bricks: bool = False, n_reference: int = 0, shape_loads=None) -> None:
    """The mesh path on plate sectors of several meshes (see the module docstring); with
    ``n_reference`` the AF error against the sparse reference too (:func:`af_errors`);
    ``shape_loads`` overrides the model's default (``0``: the previous round's basis)."""
    import scipy.sparse.linalg

    from patopt.testing import plate_sector, sparse_disc

    print(
        "| bricks | sector DOFs | disc DOFs | reduced DOFs | build | per pattern x EO (CPU,"
        " load) | 12 lowest f, max / mean error | AF error +-5 % | AF error +-20 % |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for grid in grids:
        nr, nc = (int(v) for v in grid.split("x"))
        t, c = time.perf_counter(), time.process_time()
        model = plate_sector(24, nr, nc, bricks=bricks, shape_loads=shape_loads)
        t_build, c_build = time.perf_counter() - t, time.process_time() - c
        rng = np.random.default_rng(np.random.SeedSequence(22))
        d = rng.uniform(-0.05, 0.05, (16, 24))
        patopt.forced_response(model, d[:2], [2, 3, 5])
        t, c = time.perf_counter(), time.process_time()
        patopt.forced_response(model, d, [2, 3, 5])
        per = (time.perf_counter() - t) / (len(d) * 3)
        per_cpu = (time.process_time() - c) / (len(d) * 3)
        load = os.getloadavg()[0]
        k, m, _ = sparse_disc(model, d[0])
        low = model.family_table()[:, 0].min()
        lam = scipy.sparse.linalg.eigsh(k, 16, m, sigma=(0.9 * low) ** 2, return_eigenvectors=False)
        exact = np.sort(np.sqrt(lam))[:12]
        red = np.sort(np.sqrt(model.modal_system(d[:1], [3]).poles[0].real))[:12]
        err = np.abs(red / exact - 1)
        cells = ["-", "-"]
        if n_reference:
            warnings.simplefilter("ignore", patopt.models.reduced.ReducedRangeWarning)
            r = af_errors(model, n_reference, 24, [2, 3, 5], seed=22)
            cells = [_err_cell(r, 5), _err_cell(r, 20)]
        print(
            f"| {grid} | {model.sector.n_full:,} | {k.shape[0]:,} | {model.n_reduced} | "
            f"{t_build:.1f} s ({c_build:.1f} s CPU, load {os.getloadavg()[0]:.1f}) | "
            f"{1e3 * per:.2f} ms ({1e3 * per_cpu:.2f} ms, {load:.1f}) | "
            f"{err.max():.1e} / {err.mean():.1e} | {cells[0]} | "
            f"{cells[1]} |",
            flush=True,
        )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", help="sector sizes (DOFs) for the sparse CMM table, e.g. 200,2000")
    ap.add_argument("--one-size", type=int, help=argparse.SUPPRESS)
    ap.add_argument(
        "--sector", default="grillage", choices=sorted(SECTORS), help="--sizes sector variant"
    )
    ap.add_argument("--mesh", help="mesh-path plate sectors, radial x circ bricks: 8x2,12x3")
    ap.add_argument(
        "--bricks", action="store_true", help="--mesh with 20-node bricks (default 10-node tets)"
    )
    ap.add_argument(
        "--shape-loads",
        type=int,
        help="--mesh: CMM shape_loads (default the model's: 8 for stiffness; 0 = before)",
    )
    ap.add_argument(
        "--mesh-reference", action="store_true", help="--mesh: AF errors against the reference"
    )
    ap.add_argument(
        "--interleaved", help="sizes whose per-pattern cost is timed in one process, e.g. 200,2000"
    )
    ap.add_argument("--n-target", type=int, default=1000, help="patterns at +-5 %%")
    ap.add_argument("--n", type=int, default=200, help="patterns at the other ranges")
    ap.add_argument("--n-speed", type=int, default=64, help="patterns for the exact timing")
    ap.add_argument("--ranges", default="0.05,0.1,0.2,0.3,0.4")
    ap.add_argument(
        "--n-reference",
        default="4",
        help="patterns for the refined solve; --sizes: per range (+-5 %%, +-20 %%), e.g. 3,2",
    )
    ap.add_argument(
        "--reference-eos", default="3,6", help="--sizes: engine orders of every reference pattern"
    )
    ap.add_argument(
        "--reference-start",
        type=int,
        default=0,
        help="--one-size: the first reference pattern per range (continue an earlier run)",
    )
    ap.add_argument(
        "--max-gb", type=float, help="--sizes: skip reference patterns past this peak memory (GB)"
    )
    ap.add_argument("--repeat", type=int, default=3, help="interleaved timing repeats (best of)")
    ap.add_argument("--quick", action="store_true", help="speed only for mass mistuning")
    ap.add_argument("--kinds", default="mass,stiffness", help="mistuning kinds to run")
    args = ap.parse_args(argv)
    counts = [int(v) for v in str(args.n_reference).split(",")]
    args.n_reference = counts[0] if len(counts) == 1 else counts
    if args.mesh:
        mesh_table(
            args.mesh.split(","),
            args.bricks,
            args.n_reference if args.mesh_reference else 0,
            args.shape_loads,
        )
        return
    if args.one_size:
        eos = [int(v) for v in args.reference_eos.split(",")]
        print(
            json.dumps(
                one_size(
                    args.one_size,
                    args.n_reference,
                    args.sector,
                    eos=eos,
                    max_gb=args.max_gb,
                    start=args.reference_start,
                )
            )
        )
        return
    if args.sizes:
        extra = ["--reference-eos", args.reference_eos]
        extra += [] if args.max_gb is None else ["--max-gb", str(args.max_gb)]
        sizes = [int(v) for v in args.sizes.split(",")]
        sizes_table(sizes, args.n_reference, args.sector, extra)
        return
    if args.interleaved:
        interleaved([int(v) for v in args.interleaved.split(",")])
        return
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
