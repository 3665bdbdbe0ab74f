"""``patopt evaluate``: the forced response of given patterns (``evaluate.json``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from patopt.engine.checks import as_deviations, check_finite_result
from patopt.engine.response import forced_response
from patopt.io.files import read_patterns, write_json_atomic
from patopt.jobs.common import check_out, guard_memory
from patopt.jobs.contract import resolve


def evaluate_result(cfg, names, d, res) -> dict:
    """The ``evaluate`` result: what ``patopt evaluate --json`` writes."""
    model = cfg.model
    eos = [int(e) for e in cfg.engine_orders]
    return {
        "config": str(cfg.path) if cfg.path is not None else None,
        "model": type(model).__name__,
        "n_blades": model.n_blades,
        "engine_orders": eos,
        "tuned_peak": {str(e): float(v) for e, v in zip(eos, res.tuned_peak)},
        "tuned_peak_frequency": {str(e): float(v) for e, v in zip(eos, res.tuned_peak_frequency)},
        "patterns": [
            {
                "name": names[b],
                "deviations": d[b].tolist(),
                "amplification": {
                    str(e): float(res.amplification[b, i]) for i, e in enumerate(eos)
                },
                "peak_frequency": {
                    str(e): float(res.peak_frequency[b, i]) for i, e in enumerate(eos)
                },
                "blade_peaks": {
                    str(e): res.blade_peaks[b, :, i].tolist() for i, e in enumerate(eos)
                },
                "band": res.band[b].tolist(),
            }
            for b in range(len(names))
        ],
    }


def _read_deviations(path, n_blades: int, modes: int):
    """Patterns of N values; for a model with ``deviation_modes = m > 1`` also rows of
    N m values, blade by blade (blade 0's m mode deviations, then blade 1's, ...),
    shape (B, N, m)."""
    try:
        return read_patterns(path, n_blades)
    except ValueError as exc:
        if modes == 1:
            raise
        try:
            names, d = read_patterns(path, n_blades * modes)
        except ValueError:
            raise ValueError(
                f"{exc} (or {n_blades * modes} values per row: {modes} mode deviations per "
                f"blade, blade by blade, for deviation_modes = {modes})"
            ) from None
        return names, d.reshape(len(d), n_blades, modes)


def prepare(cfg, options, base_dir):

    model = cfg.model

    modes = getattr(model, "deviation_modes", 1)
    if options.get("deviations"):
        names, d = _read_deviations(
            resolve(base_dir, options["deviations"], "--deviations"), model.n_blades, modes
        )
    else:
        names, d = ["tuned"], np.zeros((1, model.n_blades))
    as_deviations(d, model.n_blades, modes)  # finite, in (-1, MAX_DEVIATION]: before any work
    guard_memory(model, len(d), len(cfg.engine_orders), "--deviations")

    def run(job, out_dir, progress, cancel):

        if out_dir is not None:
            check_out(job, out_dir)
        res = forced_response(model, d, cfg.engine_orders, band=cfg.band)
        check_finite_result("response", res.blade_peaks, names)
        result = evaluate_result(cfg, names, d, res)
        if out_dir is not None:
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            write_json_atomic(out / "evaluate.json", result)
        return result

    return run
