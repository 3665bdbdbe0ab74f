"""Accuracy of the rotating reduced model against the exact rotating model.

Largest relative amplification error over random +-5 % patterns, at the source's fixed
speed and under a speed sweep (order tracking), per case and kept families. The first
case is the shipped configs/coriolis24_reduced.toml (the families [0, 1, 2] were chosen
on it); the others were not looked at before this table was made: another coupling
gamma, other engine orders, another blade count and stiffness mistuning.

    python studies/rotating_reduced_accuracy.py [--patterns 64]
"""

from __future__ import annotations

import argparse

import numpy as np

import patopt
from patopt.models.gyroscopic import campbell_crossings
from patopt.models.rotating_reduced import RotatingReducedModel
from patopt.models.tracking import RPM, SpeedSweep


def _around_crossing(model, e, width=0.15):
    """A speed range of +-width around engine order e's first excited crossing."""
    rows = [c for c in campbell_crossings(model, np.linspace(20.0, 350.0, 34), [e]) if c["excited"]]
    c = min(rows, key=lambda c: (c["family"], c["speed"]))["speed"]
    return ((1 - width) * c, (1 + width) * c)


def cases():
    """(name, tuned?, exact model, engine orders, speed range in rad/s)."""
    spin = {"spin_softening": True, "blade_geometric_stiffness": 6.0}
    shipped = patopt.CoriolisDisc(gamma=0.062, **spin)
    g031 = patopt.CoriolisDisc(gamma=0.031, **spin)
    n16 = patopt.CoriolisDisc(n_blades=16, gamma=0.062, mistuning="stiffness", **spin)
    return [
        ("N=24, gamma=0.062, EO 2, 5 (shipped)", True, shipped, [2, 5],
         (1900.0 * RPM, 2600.0 * RPM)),
        ("N=24, gamma=0.031, EO 3, -7", False, g031, [3, -7], _around_crossing(g031, 3)),
        ("N=16, gamma=0.062, stiffness, EO 3, 6", False, n16, [3, 6], _around_crossing(n16, 3)),
    ]  # fmt: skip


#: Kept families and the static force residual (``[0, 1]`` with it: what
#: ``ReducedModel.from_cyclic`` returns for a rotating model by default).
BASES = (([0], False), ([0], True), ([0, 1], False), ([0, 1], True), ([0, 1, 2], False))


def errors(exact, eos, speed_range, d):
    """Per basis: (fixed-speed, sweep) largest |AF_reduced / AF_exact - 1| and the size."""
    fixed = patopt.forced_response(exact, d, eos).amplification
    sweep = patopt.forced_response(SpeedSweep(exact, speed_range), d, eos).amplification
    out = []
    for families, residual in BASES:
        red = RotatingReducedModel(source=exact, families=families, residual=residual)
        fixed_r = patopt.forced_response(red, d, eos).amplification
        sweep_r = patopt.forced_response(SpeedSweep(red, speed_range), d, eos).amplification
        err = (np.abs(fixed_r / fixed - 1).max(), np.abs(sweep_r / sweep - 1).max())
        out.append((families, residual, red.n_modes, *err))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--patterns", type=int, default=64)
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args(argv)
    print("| case | chosen on it | families | residual | size | fixed speed | speed sweep |")
    print("|---|---|---|---|---|---|---|")
    for i, (name, tuned, exact, eos, rng) in enumerate(cases()):
        ss = np.random.SeedSequence([args.seed, i])
        d = np.random.default_rng(ss).uniform(-0.05, 0.05, (args.patterns, exact.n_blades))
        case = f"{name}, sweep {rng[0]:.0f}-{rng[1]:.0f} rad/s"
        for fams, residual, size, fixed, sweep in errors(exact, eos, rng, d):
            res, on = ("yes" if residual else "no"), ("yes" if tuned else "no")
            print(f"| {case} | {on} | {fams} | {res} | {size} of {exact.n_blades * 4} "
                  f"| {100 * fixed:.3f} % | {100 * sweep:.3f} % |")  # fmt: skip


if __name__ == "__main__":
    main()
