"""What the sensitivity and tolerance jobs share: the patterns they read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from patopt.io.files import check_output_directory, read_patterns
from patopt.io.outputs import OutputSet, config_hash, read_manifest, recover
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


def output_folder(job, out_dir, sub) -> Path:
    """The command's output folder, checked writable before any computing."""
    out = _out(job, out_dir, sub)
    where = "--output" if out_dir is not None else "[output] directory"
    return check_output_directory(out, where)


def commit_set(cfg, out, command, write, *, complete, seed=None, stopped="") -> str:
    """Stage the command's files, commit them with ``<command>.manifest.json`` last.

    Parameters
    ----------
    cfg : Config
    out : pathlib.Path
    command : str
    write : callable(OutputSet) -> list of str
        Writes the files into the set; returns their names.
    complete : bool
    seed : int, optional
    stopped : str
        Where the job stopped when interrupted (for the line).

    Returns
    -------
    str
        The one line saying exactly what was saved. An interrupted run never replaces a
        complete set from before: it keeps it and says so.
    """
    recover(out, command)
    if not complete:
        old = read_manifest(out, command)
        if old is not None and old.get("complete"):
            return (
                f"nothing ({stopped}); the complete set of an earlier run in {out} is kept "
                f"({command}.manifest.json: complete true)"
            )
    outset = OutputSet(out, command)
    try:
        names = write(outset)
        outset.commit(complete=complete, config_hash=config_hash(cfg), seed=seed)
    except BaseException:
        outset.discard()
        raise
    saved = f"{', '.join(names)} and {command}.manifest.json in {out}"
    if not complete:
        saved += f" (complete false: {stopped}); rerun the same command for the whole set"
    return saved
