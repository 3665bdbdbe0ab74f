"""Which basis lever makes CMM accurate on a solid blade under stiffness mistuning.

On the mesh plate of tests/test_fe_mesh.py (``--grid 8x2``: 24 sectors, 10-node
tetrahedra, the outer ring r >= 0.18 m the blade, stiffness mistuning, families 0 and
1), prints per basis variant the reduced size, the build and per-pattern cost (wall and
CPU, best of two, load average beside) and the AF error against the sparse exact
reference (:func:`patopt.testing.sparse_reference`) on ``--n-reference`` patterns per
range (+-5 %, +-20 %; EO 2, 3, 5 cycled). The reference does not depend on the
variant: it is computed once per pattern and kept in ``--cache`` (JSON), so a second
run only rebuilds the variants. The variants (``--levers``):

* ``before``: force + one cantilevered-mode load (``shape_loads = 0``, last round's);
* ``lmK``: K cantilevered blade-mode loads ``Kb psi`` (``load_modes = K``);
* ``fam012``: family 2 kept too;
* ``kry2``: a second Krylov step per ND, ``(K(n) - sigma M(n))^-1 Kb(n) r1`` of the
  first residuals ``r1``;
* ``tol1e-8``: the blade component basis compressed at ``BLADE_TOL = 1e-8``;
* ``slK``: K blade-shape loads of the kept modes (``shape_loads = K``; 8 is the
  default for stiffness mistuning).

Usage::

    python benchmarks/bench_fe_levers.py --n-reference 1 --cache /tmp/plate_refs.json
    python benchmarks/bench_fe_levers.py --grid 12x3 --levers before,sl8 --n-reference 2
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import patopt
import patopt.models.cmm as cmm
from patopt.models.mesh import MeshSectorModel
from patopt.testing import plate_sector

EOS = (2, 3, 5)
RANGES = (0.05, 0.20)


@dataclass(frozen=True, kw_only=True, eq=False)
class KrylovCMM(MeshSectorModel):
    """The plate's CMM model with ``krylov - 1`` further residual steps per ND."""

    krylov: int = 1

    def _nd_bases(self, sector, families, target, dofs, bm):
        if self.krylov == 1:
            return super()._nd_bases(sector, families, target, dofs, bm)
        nf = max(families) + 1
        lam_t, vec_t = sector.tuned_families(nf, self.shift)
        kept = []
        for nd, (lam, vec) in enumerate(sector.solved_modes(nf, self.shift)):
            top = lam_t[nd, families].max() * (1 + 1e-9)
            y = np.column_stack([vec_t[nd][:, families], vec[:, lam <= top]])
            kept.append(cmm._ritz(*sector.at(nd), y))
        loads, shapes = self._loads(sector, dofs, bm), self._shape_loads(sector, kept, bm)
        out = []
        for nd, (x, theta) in enumerate(kept):
            t = sector.transform(nd)
            load = loads if shapes is None else np.column_stack([loads, t.conj().T @ shapes])
            bnd = t.conj().T @ bm @ t
            blocks = [x]
            for _ in range(self.krylov):  # r1 of the loads, then r2 = K^-1 Bm(n) r1, ...
                r = sector.solve(nd, load, self.shift)
                r = r - x @ ((x.conj().T @ load) / (theta - self.shift)[:, None])
                blocks.append(r)
                load = bnd @ r
            out.append(cmm._ritz(*sector.at(nd), np.column_stack(blocks)))
        return out, np.sqrt(lam_t[:, target])


def lever(name: str) -> dict:
    if name == "before":
        return {"shape_loads": 0}
    if name.startswith("lm"):
        return {"shape_loads": 0, "load_modes": int(name[2:])}
    if name.startswith("sl"):
        return {"shape_loads": int(name[2:])}
    if name == "fam012":
        return {"shape_loads": 0, "families": [0, 1, 2]}
    if name == "kry2":
        return {"shape_loads": 0, "krylov": 2}
    if name.startswith("tol"):
        return {"shape_loads": 0, "_tol": float(name[3:])}
    raise SystemExit(f"unknown lever {name!r}")


def build(grid: str, bricks: bool, **kw):
    nr, nc = (int(v) for v in grid.split("x"))
    return plate_sector(24, nr, nc, bricks=bricks, cls=KrylovCMM, **kw)


def references(model, n: int, cache: Path | None, seed: int, cached_only=False) -> list:
    """Patterns, bands and sparse reference AFs (computed once, cached; with
    ``cached_only`` only the cached ones)."""
    from patopt.testing import sparse_reference

    rows = json.loads(cache.read_text()) if cache and cache.exists() else []
    for r in RANGES:
        d = np.random.default_rng(np.random.SeedSequence([seed, int(r * 1000)])).uniform(
            -r, r, (n, model.n_blades)
        )
        for i in range(n):
            if cached_only or any(x["range"] == r and x["i"] == i for x in rows):
                continue
            e = EOS[i % len(EOS)]
            band = [float(v) for v in np.ravel(patopt.forced_response(model, d[i], e).band)[:2]]
            t, c = time.perf_counter(), time.process_time()
            ref = sparse_reference(model, d[i], e, band=tuple(band), details=True)
            rows.append(
                dict(range=r, i=i, eo=e, d=d[i].tolist(), band=band, af=ref["amplification"],
                     confirm=ref["confirm_error"], wall_s=time.perf_counter() - t,
                     cpu_s=time.process_time() - c, load=os.getloadavg()[0])
            )  # fmt: skip
            x = rows[-1]
            print(
                f"reference {r:.2f} #{i} EO {e}: AF {x['af']:.5f}, self-check "
                f"{x['confirm']:.0e}, {x['wall_s']:.0f} s ({x['cpu_s']:.0f} s CPU, "
                f"load {x['load']:.1f})",
                flush=True,
            )
            if cache:
                cache.write_text(json.dumps(rows))
    return [x for x in rows if x["i"] < n]


def cost(model):
    """ms per pattern x EO, wall and CPU, best of two (32 patterns at +-5 %)."""
    d = np.random.default_rng(np.random.SeedSequence(9)).uniform(-0.05, 0.05, (32, 24))
    patopt.forced_response(model, d[:2], list(EOS))
    best = (np.inf, np.inf)
    for _ in range(2):
        t, c = time.perf_counter(), time.process_time()
        patopt.forced_response(model, d, list(EOS))
        n = len(d) * len(EOS)
        best = (
            min(best[0], (time.perf_counter() - t) / n),
            min(best[1], (time.process_time() - c) / n),
        )
    return 1e3 * best[0], 1e3 * best[1]


def _cell(v) -> str:
    return f"{max(v):.1e} / {np.mean(v):.1e}" if v else "-"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", default="8x2", help="radial x circ bricks of the plate")
    ap.add_argument("--bricks", action="store_true", help="20-node bricks, not 10-node tets")
    ap.add_argument("--levers", default="before,lm2,lm4,lm8,fam012,kry2,tol1e-8,sl2,sl4,sl8")
    ap.add_argument("--n-reference", type=int, default=1, help="patterns per range")
    ap.add_argument("--cache", type=Path, help="JSON file keeping the reference AFs")
    ap.add_argument("--seed", type=int, default=22)
    ap.add_argument("--cached-only", action="store_true", help="no new reference solves")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", patopt.models.reduced.ReducedRangeWarning)
    rows = references(
        build(args.grid, args.bricks), args.n_reference, args.cache, args.seed, args.cached_only
    )
    print("| lever | reduced DOFs | blade rank | build (CPU) | per pattern x EO, wall (CPU) |"
          " AF error +-5 % worst / mean | AF error +-20 % worst / mean | load |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for name in args.levers.split(","):
        kw = lever(name)
        cmm.BLADE_TOL = kw.pop("_tol", 1e-13)
        try:
            t, c = time.perf_counter(), time.process_time()
            model = build(args.grid, args.bricks, **kw)
            t_build, c_build = time.perf_counter() - t, time.process_time() - c
            wall, cpu = cost(model)
            err = {r: [] for r in RANGES}
            for x in rows:
                af = patopt.forced_response(model, np.array(x["d"]), x["eo"], band=x["band"])
                err[x["range"]].append(abs(af.amplification.item() / x["af"] - 1))
        finally:
            cmm.BLADE_TOL = 1e-13
        print(f"| {name} | {model.n_reduced} | {model._ops['blade_rank']} | {t_build:.1f} s "
              f"({c_build:.1f} s) | {wall:.2f} ms ({cpu:.2f} ms) | {_cell(err[0.05])} | "
              f"{_cell(err[0.20])} | {os.getloadavg()[0]:.1f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
