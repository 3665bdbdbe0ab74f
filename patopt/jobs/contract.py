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

import sys
from dataclasses import dataclass, field
from pathlib import Path

from patopt.config import SECTIONS, Config, ConfigError, load_config, parse_config, tomllib
from patopt.config.settings import Rule, check_value
from patopt.io.checkpoints import CheckpointStore

__all__ = ["Job", "read_config", "check_options", "resolve", "stderr_progress"]


def read_config(config, base_dir=None) -> Config:
    """A validated :class:`~patopt.config.Config` from a path, TOML text or a dict."""
    if isinstance(config, Config):
        return config
    if isinstance(config, dict):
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
        try:
            raw = tomllib.loads(config)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config: not valid TOML: {exc}") from None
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


def _option_rules():

    return {
        "workers": Rule("int", ge=1),
        "n_trials": Rule("int", ge=1),
        "scheduler": Rule(
            "str",
            nonempty=True,
            allowed="'local' or a Dask scheduler address such as tcp://host:8786",
        ),
    }


def check_options(options: dict) -> None:
    """Validate the shared options (named like the CLI flags in messages: ``--n-trials``).

    Options that a command adds for itself are left to its preparer.
    """

    for key, rule in _option_rules().items():
        if options.get(key) is not None:
            check_value(None, "--" + key.replace("_", "-"), options[key], rule)


def resolve(base_dir: Path, name) -> Path:
    """A file option relative to the job's base directory."""
    p = Path(name)
    return p if p.is_absolute() else Path(base_dir) / p
