"""Calibrate the default 26-blade fan (``configs/models/fan26.toml``) to the thesis.

The model is a :class:`patopt.FanDisc`: blade mass and spring (``m_b = k_b = 1``) on a
disc DOF per sector, the disc's stiffness given per nodal diameter by the plate-like law
of :func:`patopt.models.fan.disc_stiffness_curve` (soft at low ND, stiff beyond), mass
mistuning, loss factor 0.003. Five parameters are searched (optuna TPE, seeded): the disc
stiffness at ND 0 (``low``), its high-ND limit (as the ratio ``high / low``), the
transition ND, the exponent of the rise and the disc mass.

Targets (issue 12, part A):

* Table 6-1, 3EO: the max blade AF of random mistuning within 0.15 of the thesis at
  every range, the peak at +-0.5-2 % (6EO and 13EO enter with a lower weight);
* alternate patterns fragile at every amplitude: the worst of 100 +-0.5 % perturbations
  at least 40 % above the nominal AF at 3EO (+-40 % included);
* a large linear pattern (+-15 % or +-40 %) the most robust of Table 6-14's deterministic
  patterns at every EO.

The search uses ``--search-samples`` random discs per range (default 300); the winner is
confirmed with 1,000 (the thesis' number) and printed as achieved against target::

    PYTHONPATH=. python studies/calibrate_fan26.py --write     # 10 min on 2 busy cores
    PYTHONPATH=. python studies/calibrate_fan26.py --trials 0    # confirm the shipped model (1 min)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import objectives
import patopt
from patopt.models.fan import disc_stiffness_curve
from patopt.patterns import make_pattern

sys.path.insert(0, str(Path(__file__).resolve().parent))
import thesis_data as T  # noqa: E402

N_BLADES = 26
EOS = list(T.ENGINE_ORDERS)
LOSS_FACTOR = 0.003
MC_SEED = 2026
PERTURBATION = objectives.Perturbed(n=100, range=0.005, seed=614)
ROBUST_PATTERNS = [p for p in T.PATTERNS if p[0] in T.PERTURBED_PCT]
ALTERNATES = [p[0] for p in ROBUST_PATTERNS if p[1] == "alternate"]
LARGE_LINEAR = ("linear ±15 %", "linear ±40 %")
CONFIG = Path(__file__).resolve().parents[1] / "configs" / "models" / "fan26.toml"


def fan_model(low, ratio, transition, exponent, disc_mass) -> patopt.FanDisc:
    """The fan for one parameter set (``high = ratio * low``)."""
    kd = disc_stiffness_curve(N_BLADES, low, ratio * low, transition, exponent)
    kd = [float(f"{v:.6g}") for v in kd]  # as written to the model file
    return patopt.FanDisc(
        n_blades=N_BLADES,
        blade_mass=1.0,
        disc_mass=float(f"{disc_mass:.6g}"),
        blade_stiffness=1.0,
        disc_stiffness=kd,
        loss_factor=LOSS_FACTOR,
        mistuning="mass",
    )


def measure(model, n_samples: int) -> dict:
    """Table 6-1 maxima and Table 6-14 % diffs of one model.

    Returns
    -------
    dict
        ``max`` (R, 3) max blade AF per range and EO; ``pct`` {pattern: (3,)} % diff.
    """
    mc = patopt.monte_carlo(model, T.RANGES, EOS, n_samples, MC_SEED)
    d = np.array([make_pattern(f, **p).deviations(N_BLADES) for _, f, p in ROBUST_PATTERNS])
    score = objectives.Robustness(PERTURBATION).evaluate(model, d, EOS)
    pct = {name: 100 * score.per_eo[i] for i, (name, _, _) in enumerate(ROBUST_PATTERNS)}
    return {"max": mc.disc_max.max(axis=2), "pct": pct}


def loss(m: dict, other_eo_weight: float = 0.3) -> float:
    """Squared misfit to Table 6-1 plus penalties for the robustness targets."""
    thesis = np.array([[T.TABLE_6_1[e][r][0] for e in EOS] for r in range(len(T.RANGES))])
    err = m["max"] - thesis
    value = np.mean(err[:, 0] ** 2) / 0.05**2
    value += other_eo_weight * np.mean(err[:, 1:] ** 2) / 0.05**2
    value += 10.0 * max(0.0, np.abs(err[:, 0]).max() - 0.12) / 0.05
    if T.RANGES[int(np.argmax(m["max"][:, 0]))] > 0.02:
        value += 20.0
    for name in ALTERNATES:
        value += max(0.0, 45.0 - m["pct"][name][0]) ** 2 / 5.0**2
    others = [n for n in m["pct"] if n not in LARGE_LINEAR]
    for e in range(len(EOS)):
        best_linear = min(m["pct"][n][e] for n in LARGE_LINEAR)
        best_other = min(m["pct"][n][e] for n in others)
        value += max(0.0, best_linear - best_other + 1.0) ** 2 / 2.0**2
    return float(value)


def report(params: dict, m: dict) -> str:
    """Achieved against target, as text."""
    lines = ["parameters: " + ", ".join(f"{k} = {v:.6g}" for k, v in params.items())]
    lines.append("Table 6-1 max AF (ours / thesis):")
    lines.append("  range    " + "".join(f"{e:>4d}EO ours/thesis " for e in EOS))
    for r, rng in enumerate(T.RANGES):
        cells = "".join(
            f"    {m['max'][r, i]:.2f} / {T.TABLE_6_1[e][r][0]:.2f}   " for i, e in enumerate(EOS)
        )
        lines.append(f"  ±{rng * 100:4.1f} %" + cells)
    thesis3 = np.array([T.TABLE_6_1[3][r][0] for r in range(len(T.RANGES))])
    worst = np.abs(m["max"][:, 0] - thesis3).max()
    peak = T.RANGES[int(np.argmax(m["max"][:, 0]))]
    lines.append(
        f"  3EO: worst |ours - thesis| {worst:.3f} (target <= 0.15), "
        f"peak at ±{peak * 100:g} % (target ±0.5-2 %)"
    )
    lines.append("Table 6-14 % diff (ours / thesis), worst of 100 ±0.5 % perturbations:")
    for name, pct in m["pct"].items():
        th = T.PERTURBED_PCT[name]
        cells = "  ".join(f"{pct[i]:6.1f} / {th[i]:5.1f}" for i in range(3))
        lines.append(f"  {name:24s} {cells}")
    alt = min(m["pct"][n][0] for n in ALTERNATES)
    lines.append(f"  alternate, 3EO: smallest % diff {alt:.1f} (target >= 40)")
    for e, eo in enumerate(EOS):
        best = min(m["pct"], key=lambda n: m["pct"][n][e])
        lines.append(f"  {eo}EO most robust: {best} ({m['pct'][best][e]:.1f} %)")
    return "\n".join(lines)


START = [  # hand-found starting points (enqueued first)
    {"low": 10.0, "ratio": 10.0, "transition": 3.0, "exponent": 4.0, "disc_mass": 0.1},
    {"low": 15.0, "ratio": 13.3, "transition": 2.0, "exponent": 4.0, "disc_mass": 0.1},
]
#: the best of the default run (40 trials, seed 12), a start for runs with other weights
FIRST_RUN = {"low": 16.3279, "ratio": 4.85101, "transition": 3.62819, "exponent": 3.78959,
             "disc_mass": 0.377184}  # fmt: skip


def search(n_trials, n_samples, seed, other_eo_weight, refine=False) -> dict:
    """Seeded TPE search; returns the best parameters."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)

    def objective(trial):
        params = {
            "low": trial.suggest_float("low", 3.0, 40.0, log=True),
            "ratio": trial.suggest_float("ratio", 3.0, 40.0, log=True),
            "transition": trial.suggest_float("transition", 1.5, 4.0),
            "exponent": trial.suggest_float("exponent", 2.0, 6.0),
            "disc_mass": trial.suggest_float("disc_mass", 0.05, 0.5, log=True),
        }
        value = loss(measure(fan_model(**params), n_samples), other_eo_weight)
        print(f"  trial {trial.number:3d}: {value:9.3f}  {params}", flush=True)
        return value

    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=10)
    study = optuna.create_study(sampler=sampler)
    for p in START + ([FIRST_RUN] if refine else []):
        study.enqueue_trial(p)
    study.optimize(objective, n_trials=n_trials)
    return study.best_params


def shipped_params() -> dict:
    """The parameters recorded in configs/models/fan26.toml's header comment."""
    for line in CONFIG.read_text().splitlines():
        if line.startswith("# parameters:"):
            return {k.strip(): float(v) for k, v in (kv.split("=") for kv in line[13:].split(","))}
    raise SystemExit(f"{CONFIG}: no '# parameters:' line")


def write_config(params: dict) -> None:
    """Write the calibrated model table (header, parameters, the disc curve)."""
    model = fan_model(**params)
    kd = ", ".join(f"{v:.6g}" for v in model.disc_stiffness)
    text = f"""# The default 26-blade fan (thesis Ch. 6), calibrated by studies/calibrate_fan26.py.
# A FanDisc: blade (m_b = k_b = 1) on a disc DOF per sector; the disc's stiffness per
# nodal diameter is soft at low ND and stiff beyond (disc_stiffness_curve), so the 1F
# family rises over ND 0-3 and is flat beyond (README, "The default model").
# parameters: {",".join(f"{k}={v:.6g}" for k, v in params.items())}
type = "fan"
n_blades = 26
blade_mass = 1.0
disc_mass = {params["disc_mass"]:.6g}
blade_stiffness = 1.0
disc_stiffness = [{kd}]
loss_factor = 0.003
mistuning = "mass"
"""
    CONFIG.write_text(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40, help="TPE trials (0: confirm only)")
    ap.add_argument("--search-samples", type=int, default=300, help="random discs per range")
    ap.add_argument("--samples", type=int, default=1000, help="discs per range to confirm")
    ap.add_argument("--seed", type=int, default=12, help="sampler seed")
    ap.add_argument("--refine", action="store_true", help="also start from the first run's best")
    ap.add_argument(
        "--other-eo-weight", type=float, default=0.3, help="weight of 6EO and 13EO in Table 6-1"
    )
    ap.add_argument("--write", action="store_true", help="write configs/models/fan26.toml")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.trials > 0:
        best = search(
            args.trials, args.search_samples, args.seed, args.other_eo_weight, args.refine
        )
        params = {k: float(f"{v:.6g}") for k, v in best.items()}  # as written
    else:
        params = shipped_params()
    m = measure(fan_model(**params), args.samples)
    print(report(params, m))
    print(f"loss {loss(m, args.other_eo_weight):.3f}; {time.perf_counter() - t0:.0f} s")
    if args.write:
        write_config(params)
        print(f"wrote {CONFIG}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
