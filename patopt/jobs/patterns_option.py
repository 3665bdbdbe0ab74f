"""What the sensitivity and tolerance jobs share: the patterns they read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from patopt.io.files import read_patterns
from patopt.jobs.contract import resolve


def _out(job, out_dir, sub):
    return Path(out_dir) if out_dir is not None else job.config.output_directory / sub


def _patterns(cfg, options, base_dir, required=True):

    n = cfg.model.n_blades
    if options.get("deviations"):
        return read_patterns(resolve(base_dir, options["deviations"], "--deviations"), n)
    if not required:
        return None, None
    return ["tuned"], np.zeros((1, n))
