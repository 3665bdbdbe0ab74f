"""``patopt sensitivity``: exact dAF/dd per slot of given patterns (``sensitivity.csv``,
``sensitivity.png``)."""

from __future__ import annotations

import pandas as pd

from patopt.io.files import write_text_atomic
from patopt.jobs.patterns_option import _out, _patterns
from patopt.reports import sensitivity as sensitivity_report
from patopt.robustness.gradients import sensitivity


def prepare(cfg, options, base_dir):
    names, d = _patterns(cfg, options, base_dir)

    def run(job, out_dir, progress, cancel):

        eos = [int(e) for e in cfg.engine_orders]
        progress(0.0, f"patopt sensitivity: {len(names)} patterns x {len(eos)} EOs")
        sens = sensitivity(cfg.model, d, eos, band=cfg.band)
        out = _out(job, out_dir, "sensitivity")
        out.mkdir(parents=True, exist_ok=True)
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
        write_text_atomic(out / "sensitivity.csv", pd.DataFrame(rows).to_csv(index=False))
        sensitivity_report.plot(out / "sensitivity.png", names, d, sens.gradient, eos)
        progress(1.0, f"wrote {out / 'sensitivity.csv'} and sensitivity.png")
        return {
            "engine_orders": eos,
            "directory": str(out),
            "patterns": [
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
            ],
        }

    return run
