"""Commands as jobs: one module per command and one table of them.

This is the one entry point that the CLI, a notebook and the HTTP service share::

    job = patopt.jobs.prepare("evaluate", "configs/fan26.toml",
                              options={"deviations": "patterns.csv"})
    result = job.execute("results/x", progress=print_progress, cancel=event)

:data:`COMMANDS` maps each command name to its module; every such module has a
``prepare(cfg, options, base_dir)`` that validates what the command will read and
returns the run function. The contract (:class:`Job`, options, progress, cancellation,
checkpoints) is described in :mod:`patopt.jobs.contract`.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from pathlib import Path

from patopt.errors import ConfigError
from patopt.jobs.contract import (
    Job,
    check_config_counts,
    check_options,
    read_config,
    resolve,
    stderr_progress,
)
from patopt.jobs.gradients import check_gradients

__all__ = ["COMMANDS", "Job", "prepare", "read_config", "resolve", "stderr_progress"]


class _CommandTable(Mapping):
    """Command name -> its job module ``patopt.jobs.<name>``, imported on first look-up.

    A command loads only its own module and what that imports: ``patopt sequence`` does
    not import pandas, optuna and pymoo, which ``run``, ``mc``, ``study`` and ``pareto``
    need (a third of a second of the sequence command's start-up, measured with
    ``python -X importtime``). Iterating gives the names without importing anything.
    """

    def __init__(self, names):
        self._names = tuple(names)

    def __getitem__(self, name):
        if name not in self._names:
            raise KeyError(name)
        return importlib.import_module(f"{__name__}.{name}")

    def __iter__(self):
        return iter(self._names)

    def __len__(self):
        return len(self._names)


#: Command name -> the job module whose ``prepare(cfg, options, base_dir)`` validates the
#: command and returns its ``run(job, out_dir, progress, cancel)`` (imported on first
#: look-up, :class:`_CommandTable`). The CLI, the service and :func:`prepare` read this
#: table; nothing registers itself.
COMMANDS = _CommandTable(
    (
        "evaluate",
        "run",
        "study",
        "pareto",
        "mc",
        "sequence",
        "sensitivity",
        "tolerance",
        "campbell",
    )
)


def prepare(command: str, config, *, base_dir=None, options=None) -> Job:
    """Validate a command's config, input files and options; raise ConfigError if bad.

    Parameters
    ----------
    command : str
        A key of :data:`COMMANDS`.
    config : path, str or dict
        A TOML file name, TOML text or the parsed table (see :func:`read_config`).
    base_dir : path, optional
        Where relative file names resolve (default: the config file's folder).
    options : dict, optional
        The CLI's flags by name (``workers``, ``n_trials``, ``deviations``, ...).

    Returns
    -------
    Job
    """
    if command not in COMMANDS:
        raise ConfigError(f"command: got {command!r}; allowed: {', '.join(sorted(COMMANDS))}")
    options = dict(options or {})
    check_options(options, command)
    cfg = read_config(config, base_dir)
    check_config_counts(cfg.raw)
    if base_dir is None:
        base_dir = cfg.path.parent if cfg.path is not None else Path.cwd()
    check_gradients(command, cfg, options)  # a sweep has none: refused before computing
    try:
        run_fn = COMMANDS[command].prepare(cfg, options, Path(base_dir))
    except ConfigError:
        raise
    except ValueError as exc:  # a model, file or resource check: still a config error
        raise ConfigError(str(exc)) from None
    return Job(command, cfg, options, Path(base_dir), run_fn)
