"""``patopt sensitivity``: exact dAF/dd per slot of given patterns (``sensitivity.csv``,
``sensitivity.png``, ``sensitivity.manifest.json`` last), on the output-set contract:
Ctrl-C stops between patterns and commits the finished ones as an incomplete set, never
over a complete one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from patopt.errors import ConfigError
from patopt.jobs.patterns_option import _patterns, commit_set, output_folder
from patopt.reports import sensitivity as sensitivity_report
from patopt.robustness.gradients import rotation_problem, sensitivity


def prepare(cfg, options, base_dir):
    problem = rotation_problem(cfg.model)
    if problem is not None:  # refused before computing, never a wrong number
        raise ConfigError(f"[model] {problem}")
    names, d = _patterns(cfg, options, base_dir)

    def run(job, out_dir, progress, cancel):

        out = output_folder(job, out_dir, "sensitivity")
        eos = [int(e) for e in cfg.engine_orders]
        progress(0.0, f"patopt sensitivity: {len(names)} patterns x {len(eos)} EOs")
        parts = []
        for b in range(len(names)):  # one pattern at a time: Ctrl-C stops between them
            if cancel is not None and cancel.is_set():
                break
            parts.append(sensitivity(cfg.model, d[b : b + 1], eos, band=cfg.band))
            progress((b + 1) / len(names), f"pattern {b + 1}/{len(names)}")
        done = len(parts)
        complete = done == len(names)
        if done == 0:
            saved = f"nothing (no pattern finished); {out} is unchanged"
            return {"engine_orders": eos, "directory": str(out), "complete": False, "saved": saved}
        sens = _stack(parts)
        rows = _rows(names[:done], d[:done], sens, eos)

        def write(outset):
            outset.text("sensitivity.csv", pd.DataFrame(rows).to_csv(index=False))
            sensitivity_report.plot(
                outset.path("sensitivity.png"), names[:done], d[:done], sens.gradient, eos
            )
            return ["sensitivity.csv", "sensitivity.png"]

        stopped = f"{done}/{len(names)} patterns finished"
        saved = commit_set(cfg, out, "sensitivity", write, complete=complete, stopped=stopped)
        progress(1.0, f"wrote {saved}")
        return {
            "engine_orders": eos,
            "directory": str(out),
            "complete": complete,
            "saved": saved,
            "patterns": _patterns_result(names[:done], d[:done], sens, eos),
        }

    return run


def _stack(parts):
    """One Sensitivity of the batch from those of its patterns (each of batch 1)."""
    fields = ("gradient", "amplification", "peak_blade", "peak_frequency", "tied", "at_band_edge")
    joined = {f: np.concatenate([getattr(p, f) for p in parts]) for f in fields}
    return dataclasses.replace(parts[0], **joined)


def _rows(names, d, sens, eos) -> list:
    rows = []
    for b, name in enumerate(names):
        for k, e in enumerate(eos):
            for j in range(d.shape[1]):
                rows.append(
                    {
                        "pattern": name,
                        "engine_order": e,
                        "slot": j,
                        "deviation": d[b, j],
                        "dAF_dd": sens.gradient[b, j, k],
                        "amplification": sens.amplification[b, k],
                        "peak_blade": int(sens.peak_blade[b, k]),
                        "tied": bool(sens.tied[b, k]),
                    }
                )
    return rows


def _patterns_result(names, d, sens, eos) -> list:
    return [
        {
            "name": name,
            "deviations": d[b].tolist(),
            "per_eo": {
                str(e): {
                    "amplification": float(sens.amplification[b, k]),
                    "peak_blade": int(sens.peak_blade[b, k]),
                    "peak_frequency": float(sens.peak_frequency[b, k]),
                    "tied": bool(sens.tied[b, k]),
                    "at_band_edge": bool(sens.at_band_edge[b, k]),
                    "gradient": sens.gradient[b, :, k].tolist(),
                }
                for k, e in enumerate(eos)
            },
        }
        for b, name in enumerate(names)
    ]
