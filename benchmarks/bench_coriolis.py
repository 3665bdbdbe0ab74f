"""Rotating (Coriolis) engine against the non-rotating one on the same 96-DOF model.

The thesis' 24-sector, 4-DOF-per-sector disc (CoriolisDisc, gamma = 0.062): the
non-rotating engine does one real symmetric 96 x 96 eigen-decomposition per pattern;
the rotating one a complex 192 x 192 non-symmetric one (state space, damping included)
and the inverse of its right-vector matrix. Prints evaluations per second back to back
(the same random patterns, two engine orders) and where the rotating time goes; then
the order-tracking speed sweep (``[excitation] sweep = "speed"``, one complex 96 x 96
eigenproblem per pattern and engine order, peaks over the speed range by the same
search) against the fixed-speed rotating engine, same patterns, same process; last the
rotating reduced model (``[model] type = "rotating_reduced"``, families [0], [0, 1],
[0, 1, 2]) against the exact rotating model at the fixed speed and under the sweep, and
against the fixed-speed (non-rotating) engine.

    PYTHONPATH=. python benchmarks/bench_coriolis.py [n_patterns] [--reduced]

(``--reduced``: only the rotating reduced model's lines, with the non-rotating engine
measured just before them.)
"""

from __future__ import annotations

import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

import patopt
from patopt.models.base import BladedDiscModel
from patopt.models.gyroscopic import assembled_gyroscopic


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def breakdown(model, d):
    """Seconds per pattern of the rotating ModalSystem's steps (one BLAS thread)."""
    out = {}
    t = time.perf_counter()
    k, m = model.matrices(d)
    g = assembled_gyroscopic(model, d)
    out["assemble K, M, G"] = time.perf_counter() - t
    n = k.shape[1]
    t = time.perf_counter()
    s = 1.0 / np.sqrt(np.diagonal(m, axis1=1, axis2=2))
    a = np.zeros((len(d), 2 * n, 2 * n), dtype=complex)
    a[:, :n, n:] = np.eye(n)
    a[:, n:, :n] = k * (s[:, :, None] * s[:, None, :]) * (1 + 1j * model.loss_factor)
    a[:, n:, n:] = 1j * model.omega_rotation * g * (s[:, :, None] * s[:, None, :])
    out["state matrix"] = time.perf_counter() - t
    t = time.perf_counter()
    _, v = np.linalg.eig(a)
    out["complex eig 192"] = time.perf_counter() - t
    t = time.perf_counter()
    np.linalg.inv(v)
    out["inverse of V"] = time.perf_counter() - t
    t = time.perf_counter()
    np.linalg.eigh(k * (s[:, :, None] * s[:, None, :]))
    out["(real eigh 96, for scale)"] = time.perf_counter() - t
    return {key: val / len(d) for key, val in out.items()}


def split_time(model, d, eos):
    """Engine time in the modal system and in the peak search (the rest), separately."""
    from patopt.engine import response

    eos_mod = np.asarray(eos) % model.n_blades
    with response._single_threaded_blas():  # as in the engine: two threads, 1 BLAS each
        t_modal = best_of(lambda: response._modal_system(model, d, eos_mod), 5)
        ms = response._modal_system(model, d, eos_mod)
    original = response._modal_system
    response._modal_system = lambda *args: ms  # the engine on a precomputed system
    try:
        t_search = best_of(lambda: patopt.forced_response(model, d, eos), 5)
    finally:
        response._modal_system = original
    return t_modal, t_search


def main(n_patterns=256):
    rotating = patopt.CoriolisDisc(gamma=0.062)
    still = patopt.CoriolisDisc(gamma=0.062, omega_rotation=0.0)
    d = np.random.default_rng(2026).uniform(-0.05, 0.05, (n_patterns, 24))
    eos = [2, 5]
    engine_on_modal = hasattr(BladedDiscModel, "modal_system")
    patopt.forced_response(rotating, d[:8], eos)  # compile / warm up
    patopt.forced_response(still, d[:8], eos)
    t_still = best_of(lambda: patopt.forced_response(still, d, eos), 5)
    t_rot = best_of(lambda: patopt.forced_response(rotating, d, eos), 5)
    print(f"CoriolisDisc, 96 DOFs, {n_patterns} patterns, EO {eos}, this machine:")
    if not engine_on_modal:
        print("  (the engine does not use model.modal_system yet: both runs are non-rotating)")
    print(f"  non-rotating engine: {n_patterns / t_still:8.1f} evaluations/s")
    print(f"  rotating engine:     {n_patterns / t_rot:8.1f} evaluations/s")
    print(f"  ratio (non-rotating / rotating time): {t_rot / t_still:.1f}x")
    for name, model, t_all in (("rotating", rotating, t_rot), ("non-rotating", still, t_still)):
        t_modal, t_search = split_time(model, d, eos)
        print(
            f"  {name:13s} modal system {1e3 * t_modal / n_patterns:6.2f} ms/pattern, peak search "
            f"{1e3 * t_search / n_patterns:6.2f} ms/pattern (engine total "
            f"{1e3 * t_all / n_patterns:6.2f})"
        )
    with threadpool_limits(limits=1, user_api="blas"):
        t_ms = best_of(lambda: rotating.modal_system(d, eos))
        parts = breakdown(rotating, d[:64])
    print(f"  rotating modal_system alone: {1e3 * t_ms / n_patterns:.2f} ms/pattern (1 thread)")
    for key, val in parts.items():
        print(f"    {key:28s} {1e3 * val:7.3f} ms/pattern")
    sweep_cost(rotating, d, eos, t_rot)
    reduced_cost(d, eos, t_still)


def sweep_cost(rotating, d, eos, t_rot):
    """The speed sweep's cost per pattern against the fixed-speed rotating engine."""
    from patopt.models.tracking import SpeedSweep

    n = len(d)
    spinning = patopt.CoriolisDisc(gamma=0.062, blade_geometric_stiffness=6.0, spin_softening=True)
    for name, model in (("Coriolis only", rotating), ("+ K_g, K_s", spinning)):
        sweep = SpeedSweep(model, (200.0, 260.0))
        patopt.forced_response(sweep, d[:8], eos)  # warm up, tuned reference
        t_sweep = best_of(lambda sweep=sweep: patopt.forced_response(sweep, d, eos), 3)
        print(
            f"  speed sweep 200-260 rad/s ({name}): {n / t_sweep:8.1f} evaluations/s, "
            f"{1e3 * t_sweep / n:6.2f} ms/pattern; sweep / fixed-speed time "
            f"{t_sweep / t_rot:.2f}x"
        )


def reduced_cost(d, eos, t_still):
    """Per-pattern cost of the rotating reduced model: fixed speed and sweep, same patterns."""
    from patopt.models.rotating_reduced import RotatingReducedModel
    from patopt.models.tracking import RPM, SpeedSweep

    n = len(d)
    exact = patopt.CoriolisDisc(gamma=0.062, blade_geometric_stiffness=6.0, spin_softening=True)
    rng = (1900.0 * RPM, 2600.0 * RPM)  # configs/coriolis24_reduced.toml
    t_exact = best_of(lambda: patopt.forced_response(exact, d, eos), 3)
    sweep = SpeedSweep(exact, rng)
    patopt.forced_response(sweep, d[:8], eos)
    t_exact_sweep = best_of(lambda: patopt.forced_response(sweep, d, eos), 3)
    print(
        f"  rotating reduced model (+ K_g, K_s; exact: fixed {1e3 * t_exact / n:.2f}, sweep "
        f"{1e3 * t_exact_sweep / n:.2f} ms/pattern; non-rotating engine "
        f"{1e3 * t_still / n:.2f} ms/pattern):"
    )
    for fams in ([0], [0, 1], [0, 1, 2]):
        red = RotatingReducedModel.from_cyclic(exact, fams)
        red_sweep = SpeedSweep(red, rng)
        patopt.forced_response(red, d[:8], eos)
        patopt.forced_response(red_sweep, d[:8], eos)
        t_fixed = best_of(lambda red=red: patopt.forced_response(red, d, eos), 3)
        t_sweep = best_of(lambda s=red_sweep: patopt.forced_response(s, d, eos), 3)
        print(
            f"    families {str(fams):9s} fixed speed {1e3 * t_fixed / n:6.2f} ms/pattern "
            f"({t_exact / t_fixed:4.1f}x faster than exact, {t_fixed / t_still:4.2f}x the "
            f"non-rotating engine); sweep {1e3 * t_sweep / n:6.2f} ms/pattern "
            f"({t_exact_sweep / t_sweep:4.1f}x faster than the exact sweep)"
        )


def reduced_only(n_patterns):
    still = patopt.CoriolisDisc(gamma=0.062, omega_rotation=0.0)
    d = np.random.default_rng(2026).uniform(-0.05, 0.05, (n_patterns, 24))
    patopt.forced_response(still, d[:8], [2, 5])
    t_still = best_of(lambda: patopt.forced_response(still, d, [2, 5]), 5)
    print(f"CoriolisDisc, 96 DOFs, {n_patterns} patterns, EO [2, 5], this machine:")
    reduced_cost(d, [2, 5], t_still)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    n = int(args[0]) if args else 256
    reduced_only(n) if "--reduced" in sys.argv else main(n)
