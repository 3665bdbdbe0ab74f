"""The job contract: validate up front, then run, with progress and cancellation.

This is the one entry point that the CLI, a notebook and the HTTP service share::

    job = patopt.jobs.prepare("evaluate", "configs/fan26.toml",
                              options={"deviations": "patterns.csv"})
    result = job.execute("results/x", progress=print_progress, cancel=event)

:func:`prepare` validates everything a command will read (config sections, input
files, options) and raises :class:`patopt.config.ConfigError` with the CLI's one-line
message before any computing. :meth:`Job.execute` computes, writes the command's output
files into ``out_dir`` and returns the typed result as a JSON-serialisable dict (for
``evaluate``: the object that ``patopt evaluate --json`` writes).

Contract (used by the CLI and the service)
------------------------------------------
- ``config``: a path to a TOML file, TOML text, or the parsed structure (a dict).
  Relative file names in it resolve against ``base_dir`` (default: the config file's
  folder, or the current directory for text and dicts).
- ``options``: the CLI's flags by name: ``workers``, ``n_trials``, ``scheduler``,
  ``deviations``, ``blades``, ``spares``, ``worst``, ``target``, ... (file options are
  file names, relative to ``base_dir``).
- ``progress(fraction, message)``: ``fraction`` in [0, 1] or None when unknown.
- ``cancel``: anything with ``is_set()`` (a ``threading.Event``); a cancelled job stops
  at the next safe point and returns its partial result with ``"complete": False``.
- ``checkpoints``: a :class:`~patopt.io.checkpoints.CheckpointStore` owned by the caller
  (JSON/NPZ, never pickle) where a job keeps what it has finished, so that a rerun with
  the same store continues; default: ``<out_dir>/.checkpoints``.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from patopt.config import SECTIONS, Config, ConfigError, load_config, parse_config
from patopt.config.schema import check_nesting, loads_toml
from patopt.config.settings import Rule, check_value
from patopt.errors import label
from patopt.io.checkpoints import CheckpointStore
from patopt.io.resolver import current_sandbox, resolver_for

__all__ = [
    "Job",
    "read_config",
    "check_options",
    "check_config_counts",
    "resolve",
    "stderr_progress",
    "COMMAND_OPTIONS",
    "max_workers",
]


def read_config(config, base_dir=None) -> Config:
    """A validated :class:`~patopt.config.Config` from a path, TOML text or a dict."""
    if isinstance(config, Config):
        return config
    if isinstance(config, dict):
        check_nesting(config, "config")
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        return parse_config(config, base=base, sections=SECTIONS)
    if isinstance(config, Path) or (
        isinstance(config, str)
        and "\n" not in config
        and (config.endswith(".toml") or "=" not in config)  # a path, not TOML text
    ):
        cfg = load_config(config)
        if base_dir is not None:
            cfg = parse_config(cfg.raw, base=Path(base_dir), sections=SECTIONS, path=cfg.path)
        return cfg
    if isinstance(config, str):
        raw = loads_toml(config, "config")
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        return parse_config(raw, base=base, sections=SECTIONS)
    raise ConfigError(f"config: must be a TOML file name, TOML text or a table, got {config!r}")


def stderr_progress(fraction, message):
    """The default progress reporter: one line on standard error."""
    print(message, file=sys.stderr, flush=True)


@dataclass
class Job:
    """A validated command, ready to run.

    Attributes
    ----------
    command : str
    config : Config
    options : dict
    base_dir : pathlib.Path
    """

    command: str
    config: Config
    options: dict = field(default_factory=dict)
    base_dir: Path = field(default_factory=Path.cwd)
    _run: object = field(default=None, repr=False)
    checkpoints: object = field(default=None, repr=False)

    def execute(self, out_dir=None, *, progress=None, cancel=None, checkpoints=None) -> dict:
        """Compute, write the output files into ``out_dir`` and return the result.

        Parameters
        ----------
        out_dir : path, optional
            Default: the config's ``[output] directory`` (for ``mc``, its ``mc`` folder).
        progress : callable(fraction, message), optional
            Default: lines on standard error.
        cancel : threading.Event-like, optional
        checkpoints : CheckpointStore, optional
            Where the job keeps finished work; default ``<out_dir>/.checkpoints``.

        Returns
        -------
        dict
            The typed result, JSON-serialisable.
        """
        progress = progress or stderr_progress
        self.checkpoints = checkpoints
        if checkpoints is None and out_dir is not None:
            self.checkpoints = CheckpointStore(Path(out_dir) / ".checkpoints")
        return self._run(self, out_dir, progress, cancel)


#: The options each command accepts (the CLI's flags by name); anything else is refused.
COMMAND_OPTIONS = {
    "evaluate": ("deviations",),
    "run": ("workers", "n_trials", "scheduler", "new"),
    "study": ("new",),
    "pareto": ("workers", "scheduler", "new"),
    "mc": ("workers", "scheduler", "new"),
    "sequence": ("blades", "spares", "remove", "worst", "new"),
    "sensitivity": ("deviations",),
    "tolerance": ("target", "deviations", "max_range", "exceedance"),
    "campbell": ("min_speed", "max_speed", "n_speeds"),
}
#: the most trials one run may ask for
MAX_TRIALS = 1_000_000
#: the most speeds of one Campbell diagram
MAX_SPEEDS = 10_000


def max_workers() -> int:
    """The most worker processes a job may ask for.

    In the service (a :func:`~patopt.io.resolver.sandbox` is active) the server's cores;
    on the command line four per core (the user's own machine).
    """
    cores = os.cpu_count() or 1
    return cores if current_sandbox() is not None else 4 * cores


def _option_rules():

    return {
        "workers": Rule("int", ge=1, le=lambda _: max_workers()),
        "n_trials": Rule("int", ge=1, le=MAX_TRIALS),
        "n_speeds": Rule("int", le=MAX_SPEEDS),  # the lower bound: campbell names it
        "new": Rule("bool"),
        "worst": Rule("bool"),
        "scheduler": Rule(
            "str",
            nonempty=True,
            allowed="'local' or a Dask scheduler address such as tcp://host:8786",
        ),
    }


def _flag(key) -> str:
    return "--" + str(key).replace("_", "-")


def check_options(options: dict, command: str | None = None) -> None:
    """Validate the options (named like the CLI flags in messages: ``--n-trials``).

    Parameters
    ----------
    options : dict
        Option name -> value.
    command : str, optional
        With it, an option the command does not take is refused (a typo such as
        ``n_trails`` is never ignored).

    Options that a command adds for itself are checked by its preparer.
    """
    if command is not None and command in COMMAND_OPTIONS:
        allowed = COMMAND_OPTIONS[command]
        for key in options:
            if key not in allowed:
                raise ConfigError(
                    f"option {label(key)} ({_flag(key)}): unknown for {command!r}; allowed: "
                    f"{', '.join(allowed) or 'none'}"
                )
    for key, rule in _option_rules().items():
        if options.get(key) is not None:
            check_value(None, _flag(key), options[key], rule)


#: config sections whose ``workers`` key starts local processes
WORKER_SECTIONS = ("compute", "search", "pareto", "mc")


#: upper bounds of the counts a config may ask for, checked before any section parser
COUNT_LIMITS = {
    ("search", "n_trials"): MAX_TRIALS,
    ("pareto", "pop_size"): 100_000,
    ("pareto", "n_generations"): 100_000,
    ("mc", "n_samples"): 10_000_000,
    ("objective", "n"): 1_000_000,
    ("study", "n"): 1_000_000,
}


def check_config_counts(raw: dict) -> None:
    """Refuse ``workers`` beyond :func:`max_workers` in any section, and counts beyond
    :data:`COUNT_LIMITS` (a value of the wrong kind is left to the section's parser)."""
    limit = max_workers()
    for name in WORKER_SECTIONS:
        table = raw.get(name)
        if isinstance(table, dict) and "workers" in table:
            check_value(name, "workers", table["workers"], Rule("int", ge=1, le=limit))
    for (name, key), most in COUNT_LIMITS.items():
        table = raw.get(name)
        value = table.get(key) if isinstance(table, dict) else None
        if isinstance(value, int) and not isinstance(value, bool) and value > most:
            check_value(name, key, value, Rule("int", le=most))


def resolve(base_dir: Path, name, where: str = "input file") -> Path:
    """A file option relative to the job's base directory, checked by the file resolver.

    Raises
    ------
    ConfigError
        In the service, a name outside the job folder; anywhere, a file that is missing,
        not a regular file or too large (see :mod:`patopt.io.resolver`).
    """
    return resolver_for(base_dir).path(name, where)
