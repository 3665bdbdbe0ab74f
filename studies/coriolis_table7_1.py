"""Thesis Table 7-1: max response over 500 random +-5 % patterns, with / without Coriolis.

The CoriolisDisc (Table 5-1 values, rotation speed 250 rad/s calibrated on Table 5-2),
mass mistuning ``U(-5 %, +5 %)`` drawn from ``SeedSequence(seed)`` (the same 500
patterns for every case), loss factors 0.1, 0.3, 1, 2 and 5 %, engine orders +2 and +5
(the backward waves in the rotating frame, as the thesis' "backward forced response"),
coupling gamma 0.005 and 0.062, force and response at the blade tangential DOF.

"Maximum forced response" = the largest blade peak over the family-0 band of any of the
500 patterns divided by the tuned peak (same band rule, same EO); by default the tuned
peak of the *same* system (with Coriolis for "with C", without for "without C"). The
other reading (both divided by the tuned peak without Coriolis) is printed too.

Two peak searches: ``--method engine`` (``patopt.forced_response``, needs the engine on
``model.modal_system``) and ``--method grid`` (independent: the exact pole sum on a grid
of relative spacing eta/8 over the band, then a parabolic step and one exact evaluation).

    PYTHONPATH=. python studies/coriolis_table7_1.py [--patterns 500] [--method engine]

Issue 20's findings (docs/guides/rotating.md): ``--ranges 0.025 0.05 0.1 0.15 0.2``
repeats every case at each mistuning strength (the sign of the Coriolis effect
changes with it; at +-20 % the levels come closest to the thesis table: the rms of
the relative differences is printed per strength); ``--only 2 0.062 0.003`` runs one
case (EO, gamma, loss factor); ``--sweep LOW HIGH`` adds the order-tracking response
(``[excitation] sweep = "speed"``, rad/s) with and without Coriolis forces.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import patopt
from patopt.engine.modal import ModalSystem
from patopt.models.base import BladedDiscModel
from patopt.models.gyroscopic import EIG_CHUNK

DAMPING = (0.001, 0.003, 0.01, 0.02, 0.05)
CASES = ((2, 0.062), (2, 0.005), (5, 0.062), (5, 0.005))  # (EO, gamma), the thesis' rows
THESIS = {  # (EO, gamma): [(with C, without C) per damping]
    (2, 0.062): [(2.230, 1.610), (2.460, 1.760), (2.514, 1.847), (2.528, 1.889), (2.420, 1.840)],
    (2, 0.005): [(1.960, 1.780), (1.810, 1.690), (1.780, 1.673), (1.758, 1.647), (1.700, 1.617)],
    (5, 0.062): [(1.755, 1.570), (1.580, 1.460), (1.455, 1.430), (1.380, 1.480), (1.380, 1.365)],
    (5, 0.005): [(1.500, 1.525), (1.450, 1.440), (1.514, 1.526), (1.604, 1.614), (1.502, 1.507)],
}
PADDING = 5.0  # band padding in half-power widths, as the engine's default band


def still_modal_system(model, d, eos) -> ModalSystem:
    """Non-rotating pole-residue form from the model's real modes (z = w^2)."""
    lam, modes = model._eig(d)
    force = model._force(np.asarray(eos))
    resp = (np.arange(model.n_blades)[:, None] * model.n_sector_dofs + model.response_dofs).ravel()
    fam = model._family_modes()
    return ModalSystem(
        poles=lam * (1 + 1j * model.loss_factor),
        response=modes[:, resp, :],
        modal_force=np.swapaxes(modes, 1, 2) @ force,
        variable="w2",
        band_modes=fam,
        loss_factor=model.loss_factor,
    )


def _band(ms, b):
    w = ms.to_frequency(ms.poles[b].real.astype(complex)).real
    fam = ms.band_modes
    pad = 1.0 + PADDING * ms.loss_factor
    lo, hi = w[fam].min() / pad, w[fam].max() * pad
    if fam.start > 0 and ms.poles[b, fam.start - 1].real > 0:
        lo = max(lo, np.sqrt(w[fam.start - 1] * w[fam].min()))
    if fam.stop < w.size:
        hi = min(hi, np.sqrt(w[fam.stop] * w[fam].max()))
    return lo, hi


def grid_peaks(ms) -> np.ndarray:
    """Blade peak amplitudes (B, R, E) by a fine grid and one parabolic refinement."""
    b_count, r_count, _ = ms.response.shape
    e_count = ms.modal_force.shape[2]
    out = np.empty((b_count, r_count, e_count))
    for b in range(b_count):
        lo, hi = _band(ms, b)
        step = ms.loss_factor / 8.0
        w = np.exp(np.arange(np.log(lo), np.log(hi) + step, step))
        coef = (ms.response[b][:, None, :] * ms.modal_force[b].T[None, :, :]).reshape(
            -1, ms.poles.shape[1]
        )
        h = 1.0 / (ms.poles[b][None, :] - ms.to_variable(w)[:, None])
        a2 = np.abs(h @ coef.T) ** 2  # (F, R*E)
        i = np.clip(a2.argmax(axis=0), 1, len(w) - 2)
        cols = np.arange(a2.shape[1])
        y0, y1, y2 = a2[i - 1, cols], a2[i, cols], a2[i + 1, cols]
        den = y0 - 2 * y1 + y2
        t = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
        wv = w[i] * np.exp(np.clip(t, -1, 1) * step)
        hv = 1.0 / (ms.poles[b][None, :] - ms.to_variable(wv)[:, None])  # (R*E, m)
        refined = np.abs(np.sum(hv * coef, axis=1)) ** 2
        best = np.maximum(a2.max(axis=0), refined)
        out[b] = np.sqrt(best).reshape(r_count, e_count)
    return out


def case_grid(model, d, eo):
    """Max over patterns of the largest blade peak, and the tuned peak (grid search)."""
    make = (
        (lambda x: model.modal_system(x, [eo]))
        if model.rotating
        else (lambda x: still_modal_system(model, x, [eo]))
    )
    tuned = grid_peaks(make(np.zeros((1, model.n_blades)))).max()
    worst = 0.0
    for i in range(0, len(d), EIG_CHUNK):
        worst = max(worst, grid_peaks(make(d[i : i + EIG_CHUNK])).max())
    return worst, tuned


def case_engine(model, d, eo):
    res = patopt.forced_response(model, d, eo)
    return float(res.amplification.max()) * float(res.tuned_peak), float(res.tuned_peak)


def case_sweep(model, d, eo, speed_range):
    """The engine's max AF over the speed sweep (order tracking), and the tuned peak."""
    from patopt.models.tracking import SpeedSweep

    res = patopt.forced_response(SpeedSweep(model, speed_range), d, eo)
    return float(res.amplification.max()) * float(res.tuned_peak), float(res.tuned_peak)


def one_case(run, args, d, eo, gamma, eta, k):
    spin = patopt.CoriolisDisc(gamma=gamma, loss_factor=eta)
    still = patopt.CoriolisDisc(gamma=gamma, loss_factor=eta, omega_rotation=0.0)
    wc, tc = run(spin, d, args.sign * eo)
    wn, tn = run(still, d, args.sign * eo)
    th_c, th_n = THESIS[(eo, gamma)][k]
    row = {
        "engine_order": args.sign * eo,
        "gamma": gamma,
        "loss_factor": eta,
        "with_C": wc / tc,
        "without_C": wn / tn,
        "with_C_over_tuned_without_C": wc / tn,
        "coriolis_effect_percent": 100.0 * (wc / tc / (wn / tn) - 1.0),
        "thesis_with_C": th_c,
        "thesis_without_C": th_n,
        "thesis_effect_percent": 100.0 * (th_c / th_n - 1.0),
    }
    if args.sweep is not None:
        from patopt.models.tracking import SpeedSweep

        sc, stc = case_sweep(spin, d, args.sign * eo, tuple(args.sweep))

        off = dataclasses.replace(SpeedSweep(spin, tuple(args.sweep)), omega_rotation=0.0)
        res = patopt.forced_response(off, d, args.sign * eo)
        row["sweep_with_C"] = sc / stc
        row["sweep_without_C"] = float(res.amplification.max())
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--patterns", type=int, default=500)
    p.add_argument("--ranges", type=float, nargs="+", default=[0.05])
    p.add_argument("--only", type=float, nargs=3, metavar=("EO", "GAMMA", "ETA"))
    p.add_argument("--sweep", type=float, nargs=2, metavar=("LOW", "HIGH"))
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--method", choices=("engine", "grid"), default="engine")
    p.add_argument(
        "--sign",
        type=int,
        choices=(1, -1),
        default=1,
        help="+1: EO +2, +5 (backward waves, the default reading); -1: the forward waves",
    )
    p.add_argument("--output", default="results/coriolis_table7_1")
    args = p.parse_args(argv)
    if args.method == "engine" and not hasattr(BladedDiscModel, "modal_system"):
        sys.exit("the engine does not use model.modal_system yet: use --method grid")
    run = case_engine if args.method == "engine" else case_grid
    rows = []
    t0 = time.perf_counter()
    with threadpool_limits(limits=1, user_api="blas"):
        for strength in args.ranges:
            # the same uniform draws for every case, scaled to each strength
            rng = np.random.default_rng(np.random.SeedSequence(args.seed))
            d = strength * rng.uniform(-1.0, 1.0, (args.patterns, 24))
            for eo, gamma in CASES:
                for k, eta in enumerate(DAMPING):
                    if args.only and (eo, gamma, eta) != tuple(
                        [int(args.only[0])] + list(args.only[1:])
                    ):
                        continue
                    r = one_case(run, args, d, eo, gamma, eta, k)
                    r["range"] = strength
                    rows.append(r)
                    print(
                        f"+-{100 * strength:g}% {r['engine_order']}EO gamma={gamma:<5} "
                        f"eta={eta:<5}: with C {r['with_C']:.3f} (thesis "
                        f"{r['thesis_with_C']:.3f}), without C {r['without_C']:.3f} (thesis "
                        f"{r['thesis_without_C']:.3f}), effect {r['coriolis_effect_percent']:+.1f} "
                        f"% (thesis {r['thesis_effect_percent']:+.1f} %)"
                        + (
                            f", sweep with C {r['sweep_with_C']:.3f} without "
                            f"{r['sweep_without_C']:.3f}"
                            if "sweep_with_C" in r
                            else ""
                        )
                        + f"  [{time.perf_counter() - t0:.0f} s]",
                        flush=True,
                    )
            sel = [r for r in rows if r["range"] == strength]
            rel = [r[a] / r["thesis_" + a] - 1.0 for r in sel for a in ("with_C", "without_C")]
            print(
                f"+-{100 * strength:g}%: rms difference to the thesis levels "
                f"{100 * np.sqrt(np.mean(np.square(rel))):.1f} % over {len(rel)} levels"
            )
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    name = f"table7_1_{args.method}{'' if args.sign > 0 else '_forward'}.csv"
    with open(out / name, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out / name}")


if __name__ == "__main__":
    main()
