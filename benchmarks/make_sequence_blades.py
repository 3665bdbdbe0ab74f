"""Generate a measured blade set for ``configs/sequence_example.toml`` (deterministic).

A fan's blades: moment weights about 1.6e5 g*mm with 0.4 % scatter (about 640 g*mm),
blade-alone first-flap frequencies about 118 Hz with a +-1-2 % spread (normal, sigma
0.7 %, clipped at +-2 %), serials in the shop's arbitrary listing order.

    python benchmarks/make_sequence_blades.py 26 2026 configs/sequence_blades.csv
"""

from __future__ import annotations

import sys

import numpy as np


def make_blades(n_blades: int, seed: int, weight=1.6e5, frequency=118.0):
    """Rows (serial, frequency Hz, moment_weight g*mm) of a synthetic measured blade set."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, n_blades]))
    serials = [f"FB{s:05d}" for s in rng.choice(100000, n_blades, replace=False)]
    dev = np.clip(rng.normal(0.0, 0.007, n_blades), -0.02, 0.02)
    freq = frequency * (1.0 + dev)
    w = weight * (1.0 + rng.normal(0.0, 0.004, n_blades))
    return list(zip(serials, np.round(freq, 3), np.round(w, 1)))


def write_csv(path, rows):
    """Write ``serial,frequency,moment_weight`` rows."""
    with open(path, "w") as f:
        f.write("serial,frequency,moment_weight\n")
        for s, fr, w in rows:
            f.write(f"{s},{fr:.3f},{w:.1f}\n")


if __name__ == "__main__":
    n, seed, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    write_csv(out, make_blades(n, seed))
    print(f"wrote {n} blades to {out}")
