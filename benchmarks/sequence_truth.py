"""Ground truths of the sequencing hit-rate table: every distinct order, enumerated.

    python benchmarks/sequence_truth.py N:LIMIT:K0-K1 [N:LIMIT:K0-K1 ...] [--max ORDERS]
    python benchmarks/sequence_truth.py N:LIMIT:K0-K1 ... --pruned   # best only, pruned
    python benchmarks/sequence_truth.py N:LIMIT:K0-K1 ... --check    # pruned vs full

``LIMIT`` is ``free`` (no balance limit) or ``tight`` (the 3 % quantile of ``|U|`` over
4,000 random orders). Each case is the blade set :func:`small_case` ``(N, k)``: a lumped
disc, 2 and 3EO, the nominal AF (max over the EOs). The result of each case is written
at once to :data:`TRUTH_FILE` (committed in the repo, read by ``bench_sequence.py
--hit-rate``), so a long run can be stopped and resumed; a case already in the file is
skipped. With rotation only (the EO set {2, 3} is not closed under negation, so the
reflection is not a symmetry) the distinct orders are ``(N - 1)!``: 40,320 at N = 9,
362,880 at 10, 3,628,800 at 11, 39,916,800 at 12 (generated in blocks of 40,320 and
filtered by the balance limit, so the memory stays bounded).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import objectives
import patopt
from patopt.sequencing import blade_set, unbalance
from patopt.sequencing.balance import balance_search

ROOT = Path(__file__).resolve().parent.parent
#: The committed ground truths (``PATOPT_TRUTH_FILE`` names another file, e.g. for
#: truths of tuning sets kept out of the committed table).
TRUTH_FILE = Path(
    os.environ.get("PATOPT_TRUTH_FILE", ROOT / "benchmarks" / "data" / "sequence_truth.json")
)
#: The engine orders and the model of every case.
EOS = [2, 3]
DISC = dict(
    blade_mass=1.0,
    disc_mass=1.0,
    blade_stiffness=1.0,
    disc_stiffness=1.0,
    coupling_stiffness=0.05,
    loss_factor=0.01,
)
DEFINITION = (
    "small_case(n, k) in benchmarks/sequence_truth.py: rng = default_rng(SeedSequence([n, k, "
    "21])); deviations = rng.uniform(-0.03, 0.03, n); moment weights = rng.normal(1000, 20, n); "
    "tight limit = the 3 % quantile of |U| over 4000 rng.permutation(n) orders (drawn after "
    "the blades); LumpedDisc(n, blade_mass=1, disc_mass=1, blade_stiffness=1, "
    "disc_stiffness=1, coupling_stiffness=0.05, loss_factor=0.01); engine orders [2, 3]; "
    "objective: objectives.Nominal() (nominal AF, max over the EOs) of the arranged "
    "deviations; symmetries: rotation (reflection is not one for the EO set {2, 3}). "
    "best/worst: the lowest/highest objective over every distinct order within the limit "
    "(orders: blade index by slot, blade 0 in slot 0). An entry with method 'pruned "
    "enumeration' (sequence_truth.py --pruned) has the best only: every order bounded "
    "from below, those that could beat the best evaluated (patopt.sequencing.exact."
    "pruned_best)."
)


def small_case(n, k):
    """``(model, blades, tight_limit)`` of blade set ``k`` at ``N = n``."""
    rng = np.random.default_rng(np.random.SeedSequence([n, k, 21]))
    dev, w = rng.uniform(-0.03, 0.03, n), rng.normal(1000.0, 20.0, n)
    rows = [
        (
            i + 2,
            {"serial": f"S{i:02d}", "deviation": repr(float(d)), "moment_weight": repr(float(x))},
        )
        for i, (d, x) in enumerate(zip(dev, w))
    ]
    tight = float(
        np.quantile(np.abs(unbalance(w, [rng.permutation(n) for _ in range(4000)])), 0.03)
    )
    return patopt.LumpedDisc(n_blades=n, **DISC), blade_set(rows, n), tight


def key(n, k, tight) -> str:
    return f"{n}/{k}/{'tight' if tight else 'free'}"


def load() -> dict:
    """The cached truths: ``{"definition": ..., "cases": {key: entry}}``."""
    if TRUTH_FILE.exists():
        return json.loads(TRUTH_FILE.read_text())
    return {"definition": DEFINITION, "cases": {}}


def _save(entry_key, entry):
    data = load()  # re-read: another run may have added cases meanwhile
    data["definition"] = DEFINITION
    data["cases"][entry_key] = entry
    data["cases"] = dict(sorted(data["cases"].items(), key=lambda kv: _sort_key(kv[0])))
    TRUTH_FILE.parent.mkdir(parents=True, exist_ok=True)
    tmp = TRUTH_FILE.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, TRUTH_FILE)


def _sort_key(k):
    n, s, lim = k.split("/")
    return (int(n), lim, int(s))


def problem(n, k, tight):
    """The search's problem of a case (the same objective the searches score)."""
    from patopt.sequencing import search as _s

    model, blades, lim = small_case(n, k)
    b, eos, obj = _s._check_inputs(model, blades, EOS, objectives.Nominal(), 1.0, 0)
    p, _, _ = _s._balanced_problem(
        model, b, eos, obj, None, lim if tight else None, 0j, 0.0, 0, "g*mm"
    )
    return p, lim


def compute(n, k, tight, max_orders=None):
    """Enumerate one case and store it; returns the entry (None when over ``max_orders``)."""
    from patopt.sequencing.exact import enumerate_extremes, feasible_count, n_distinct

    p, lim = problem(n, k, tight)
    total = n_distinct(len(p.free), p.symmetries)
    t, c = time.perf_counter(), time.process_time()
    feas = feasible_count(p) if tight else total
    if max_orders is not None and feas > max_orders:
        print(f"{key(n, k, tight)}: {feas} feasible orders > {max_orders}: skipped", flush=True)
        return None
    best, worst, best_v, worst_v, done, complete = enumerate_extremes(p)
    assert complete and done == feas
    entry = {
        "best": float(best_v),
        "worst": float(worst_v),
        "best_order": [int(x) for x in best],
        "worst_order": [int(x) for x in worst],
        "n_feasible": int(done),
        "n_distinct": int(total),
        "limit": float(lim) if tight else None,
        "symmetries": sorted(p.symmetries),
        "wall_s": round(time.perf_counter() - t, 1),
        "cpu_s": round(time.process_time() - c, 1),
        "load": round(os.getloadavg()[0], 1),
    }
    _save(key(n, k, tight), entry)
    print(
        f"{key(n, k, tight)}: {done} orders, best {best_v:.6f}, worst {worst_v:.6f}, "
        f"{entry['wall_s']} s wall, {entry['cpu_s']} s CPU, load {entry['load']}",
        flush=True,
    )
    return entry


def compute_pruned(n, k, tight):
    """One case by the bound-pruned enumeration (:func:`patopt.sequencing.exact.pruned_best`:
    the best proven, no worst), stored with ``"method": "pruned enumeration"``. For the
    cases a full enumeration cannot afford (N = 12 without a limit: 39.9 M orders, about
    80 CPU-minutes); checked against the full enumeration on every committed case it
    could be compared with (tests/test_sequence_exact.py and ``--check``)."""
    from patopt.sequencing.exact import n_distinct, pruned_best

    p, lim = problem(n, k, tight)
    total = n_distinct(len(p.free), p.symmetries)
    t, c = time.perf_counter(), time.process_time()
    start = p.base.copy()
    if tight:
        start, _ = balance_search(p.w, p.base, p.disc, p.movable, restarts=8, seed=0)
    rng = np.random.default_rng(np.random.SeedSequence([n, k, 22]))
    best, best_v, n_feas, n_exact, done = pruned_best(p, start, float(p.f(start)[0]), rng)
    assert done
    entry = {
        "best": float(best_v),
        "worst": None,
        "best_order": [int(x) for x in best],
        "worst_order": None,
        "n_feasible": int(n_feas),
        "n_distinct": int(total),
        "n_exact": int(n_exact),
        "method": "pruned enumeration",
        "limit": float(lim) if tight else None,
        "symmetries": sorted(p.symmetries),
        "wall_s": round(time.perf_counter() - t, 1),
        "cpu_s": round(time.process_time() - c, 1),
        "load": round(os.getloadavg()[0], 1),
    }
    return entry


def main(argv):
    max_orders = None
    if "--pruned" in argv:  # the best by the bound-pruned enumeration, stored
        argv = [a for a in argv if a != "--pruned"]
        for n, k, tight in _cases(argv):
            if key(n, k, tight) not in load()["cases"]:
                entry = compute_pruned(n, k, tight)
                _save(key(n, k, tight), entry)
                print(f"{key(n, k, tight)}: {entry}", flush=True)
        return
    if "--check" in argv:  # the pruned enumeration against the stored full ones
        for n, k, tight in _cases([a for a in argv if a != "--check"]):
            ref = load()["cases"].get(key(n, k, tight))
            if ref is None or ref.get("method") == "pruned enumeration":
                continue
            e = compute_pruned(n, k, tight)
            same = abs(e["best"] - ref["best"]) <= 1e-10 * ref["best"]
            same = same and e["n_feasible"] == ref["n_feasible"]
            print(
                f"{key(n, k, tight)}: pruned {e['best']:.12f} ({e['n_exact']} exact of "
                f"{e['n_feasible']}, {e['cpu_s']} s CPU, load {e['load']}) full "
                f"{ref['best']:.12f} ({ref['cpu_s']} s CPU): {'same' if same else 'DIFFERENT'}",
                flush=True,
            )
        return
    if "--max" in argv:
        i = argv.index("--max")
        max_orders = int(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    patopt.forced_response(patopt.LumpedDisc(n_blades=9, **DISC), np.zeros(9), EOS)  # compile
    for spec in argv:
        n, lim, ks = spec.split(":")
        k0, k1 = (int(x) for x in ks.split("-"))
        for k in range(k0, k1 + 1):
            if key(int(n), k, lim == "tight") in load()["cases"]:
                continue
            compute(int(n), k, lim == "tight", max_orders)


def _cases(specs):
    for spec in specs:
        n, lim, ks = spec.split(":")
        k0, k1 = (int(x) for x in ks.split("-"))
        for k in range(k0, k1 + 1):
            yield int(n), k, lim == "tight"


if __name__ == "__main__":
    main(sys.argv[1:])
