"""Thesis Tables 6-1 and 6-10 to 6-15 on a model, side by side with the thesis, in Markdown.

Nothing here is fitted: the model comes from a TOML model file (default: the shipped
default fan, ``configs/models/fan26.toml``)::

    PYTHONPATH=. python studies/thesis_tables.py                      # about 2 min on 2 cores
    PYTHONPATH=. python studies/thesis_tables.py --model configs/models/fan26_weak.toml
    PYTHONPATH=. python studies/thesis_tables.py --output results/thesis_tables.md

Table 6-1: 1,000 uniform random discs per range (seed 2026), max / min / mean blade AF.
Tables 6-10 to 6-13: nominal AF of the deterministic patterns (damaged blades on a seeded
random +-5 % base, the thesis' base being unknown). Table 6-14: worst of 100 +-0.5 %
perturbations and its % diff. Table 6-15: worst of 100 random rearrangements of the best
and worst random discs of Table 6-1's samples (+-0.5 % at 3EO, +-15 % and +-40 % at 6EO)
and of the damaged-blade patterns.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import objectives
import patopt
from patopt.config import build_model
from patopt.patterns import make_pattern

sys.path.insert(0, str(Path(__file__).resolve().parent))
import thesis_data as T  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EOS = list(T.ENGINE_ORDERS)
SEED = 2026
PERTURBED = objectives.Perturbed(n=100, range=0.005, seed=614)
PERMUTED = objectives.Permuted(n=100, seed=615)


def load_model(path: Path):
    """A model from a TOML model table (``[model]`` or top level)."""
    return build_model({"file": str(path.resolve())})


def _pct(x: float) -> str:
    return f"{x:.1f} %"


def table_6_1(mc) -> list[str]:
    mx = mc.disc_max.max(axis=2)
    mn = mc.disc_min.min(axis=2)
    me = mc.disc_mean.mean(axis=2)
    head = "| range | " + " | ".join(f"{e}EO ours | {e}EO thesis" for e in EOS) + " |"
    lines = [
        "max / min / mean blade AF of 1,000 random discs per range (seed 2026):",
        "",
        head,
        "|---" * (1 + 2 * len(EOS)) + "|",
    ]
    for r, rng in enumerate(T.RANGES):
        cells = []
        for i, e in enumerate(EOS):
            th = T.TABLE_6_1[e][r]
            cells.append(f"{mx[r, i]:.2f} / {mn[r, i]:.2f} / {me[r, i]:.2f}")
            cells.append(f"{th[0]:.2f} / {th[1]:.2f} / {th[2]:.2f}")
        lines.append(f"| ±{rng * 100:g} % | " + " | ".join(cells) + " |")
    cells = []
    for i, e in enumerate(EOS):
        peak = int(np.argmax(mx[:, i]))
        ours = 100 * (1 - mx[-1, i] / mx[peak, i])
        th = np.array([row[0] for row in T.TABLE_6_1[e]])
        tpeak = int(np.argmax(th))
        cells.append(f"{ours:.1f} % (from ±{T.RANGES[peak] * 100:g} %)")
        cells.append(f"{100 * (1 - th[-1] / th[tpeak]):.1f} % (from ±{T.RANGES[tpeak] * 100:g} %)")
    lines.append("| reduction of max, peak to ±40 % | " + " | ".join(cells) + " |")
    return lines


def nominal_table(names, nominal) -> list[str]:
    head = "| pattern | " + " | ".join(f"{e}EO ours / thesis" for e in EOS) + " |"
    lines = [head, "|---" * (1 + len(EOS)) + "|"]
    for name in names:
        if name not in T.NOMINAL:
            continue
        th = T.NOMINAL[name]
        cells = [f"{nominal[name][i]:.3f} / {th[i]:.3f}" for i in range(len(EOS))]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def perturbed_table(names, nominal, perturbed) -> list[str]:
    lines = [
        "worst of 100 ±0.5 % perturbations: ours w random / w/o / % diff, then the thesis' % diff:",
        "",
        "| pattern | " + " | ".join(f"{e}EO ours | {e}EO thesis %" for e in EOS) + " |",
        "|---" * (1 + 2 * len(EOS)) + "|",
    ]
    for name in names:
        cells = []
        for i in range(len(EOS)):
            w, wo = perturbed[name][i], nominal[name][i]
            cells.append(f"{w:.3f} / {wo:.3f} / {_pct(100 * (w / wo - 1))}")
            cells.append(f"{T.PERTURBED_PCT[name][i]:.1f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def extremes(mc, samples) -> dict:
    """Best and worst random discs of the Table 6-1 samples, like the thesis' ones."""
    out = {}
    for name, (eo, rng, *_rest) in T.PERTURBED_EXTREMES.items():
        r = T.RANGES.index(rng)
        e = EOS.index(eo)
        af = mc.disc_max[r, e]
        i = int(np.argmin(af) if name.startswith("best") else np.argmax(af))
        out[name] = (eo, samples[r][i])
    return out


def extremes_table(model, ext) -> list[str]:
    lines = [
        "the best / worst of the 1,000 random discs at one range and EO; "
        "ours original / perturbed (% diff) / permuted (% diff) against the thesis':",
        "",
        "| pattern | EO | ours: original | perturbed | permuted "
        "| thesis: original | perturbed | permuted |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, (eo, d) in ext.items():
        nom = objectives.Nominal().evaluate(model, d, [eo]).per_eo[0, 0]
        per = PERTURBED.evaluate(model, d, [eo]).per_eo[0, 0]
        prm = PERMUTED.evaluate(model, d, [eo]).per_eo[0, 0]
        tp, tq = T.PERTURBED_EXTREMES[name], T.PERMUTED_EXTREMES[name]
        lines.append(
            f"| {name} | {eo} | {nom:.3f} | {per:.3f} ({_pct(100 * (per / nom - 1))}) | "
            f"{prm:.3f} ({_pct(100 * (prm / nom - 1))}) | {tp[3]:.3f} | "
            f"{tp[2]:.3f} ({tp[4]:.1f} %) | {tq[2]:.3f} ({tq[4]:.1f} %) |"
        )
    return lines


def permuted_table(names, nominal, permuted) -> list[str]:
    lines = [
        "worst of 100 random rearrangements of the damaged-blade patterns: "
        "ours permuted / original / % diff, then the thesis':",
        "",
        "| pattern | " + " | ".join(f"{e}EO ours | {e}EO thesis" for e in EOS) + " |",
        "|---" * (1 + 2 * len(EOS)) + "|",
    ]
    for name in names:
        cells = []
        for i in range(len(EOS)):
            p, o = permuted[name][i], nominal[name][i]
            th = T.PERMUTED_DAMAGED[name][i]
            cells.append(f"{p:.3f} / {o:.3f} / {_pct(100 * (p / o - 1))}")
            cells.append(f"{th[0]:.3f} / {th[1]:.3f} / {th[2]:.1f} %")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def curve_lines(model) -> list[str]:
    f = np.asarray(model.tuned_family_frequencies())
    lines = [
        "tuned family frequency by nodal diameter, relative to ND 13:",
        "",
        "| ND | " + " | ".join(str(n) for n in range(len(f))) + " |",
        "|---" * (1 + len(f)) + "|",
        "| f / f_13 | " + " | ".join(f"{v:.4f}" for v in f / f[-1]) + " |",
    ]
    if hasattr(model, "interblade_coupling"):
        c = model.interblade_coupling()
        lines += ["", "disc coupling c_s / c_1 by slot distance s: "
                  + ", ".join(f"{v:.3f}" for v in c[1:7] / c[1])]  # fmt: skip
    return lines


def build(model, n_samples: int) -> str:
    mc = patopt.monte_carlo(model, T.RANGES, EOS, n_samples, SEED)
    samples = [patopt.random_deviations(n_samples, model.n_blades, r, SEED) for r in T.RANGES]
    names = [p[0] for p in T.PATTERNS]
    d = np.array([make_pattern(f, **p).deviations(model.n_blades) for _, f, p in T.PATTERNS])
    nominal = dict(zip(names, objectives.Nominal().evaluate(model, d, EOS).per_eo))
    robust = [n for n in names if n in T.PERTURBED_PCT]
    idx = [names.index(n) for n in robust]
    perturbed = dict(zip(robust, PERTURBED.evaluate(model, d[idx], EOS).per_eo))
    damaged = list(T.PERMUTED_DAMAGED)
    idx = [names.index(n) for n in damaged]
    permuted = dict(zip(damaged, PERMUTED.evaluate(model, d[idx], EOS).per_eo))
    out = ["### The tuned family", ""] + curve_lines(model)
    out += ["", "### Table 6-1: random mistuning", ""] + table_6_1(mc)
    out += ["", "### Tables 6-10 to 6-13: nominal AF of the deterministic patterns", ""]
    out += nominal_table(names, nominal)
    out += ["", "### Table 6-14: robustness to ±0.5 % random mistuning", ""]
    out += perturbed_table(robust, nominal, perturbed)
    out += ["", "### Tables 6-14 and 6-15: best and worst random discs", ""]
    out += extremes_table(model, extremes(mc, samples))
    out += ["", "### Table 6-15: rearrangements of the damaged-blade patterns", ""]
    out += permuted_table(damaged, nominal, permuted)
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=ROOT / "configs" / "models" / "fan26.toml")
    ap.add_argument("--samples", type=int, default=1000, help="random discs per range")
    ap.add_argument("--output", type=Path, help="write the Markdown here (default: stdout)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    text = build(load_model(args.model), args.samples)
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(text)
    else:
        sys.stdout.write(text)
    print(f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
