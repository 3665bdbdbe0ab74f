"""TOML configuration: schema, validation and model construction.

Every key is checked before any computation starts; errors name the section, the key,
the value and what is allowed, e.g. ``[model] loss_factor: must be > 0, got -0.1``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import models as _models  # noqa: F401  (registers the model types)
from .models.registry import MODEL_TYPES, model_schema

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Config",
    "ConfigError",
    "load_config",
    "parse_config",
    "build_model",
    "read_matrix",
    "is_number",
    "is_int",
    "section",
]


class ConfigError(ValueError):
    """A configuration file or value is invalid; the message names the key."""


def is_number(value) -> bool:
    """A TOML number (int or float), not a boolean."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def is_int(value, minimum=None) -> bool:
    """A TOML integer (not a boolean), optionally ``>= minimum``."""
    ok = isinstance(value, int) and not isinstance(value, bool)
    return ok and (minimum is None or value >= minimum)


def section(raw: dict, name: str, allowed, missing: str | None = None) -> dict:
    """The table ``[name]`` of a config, its keys checked against ``allowed``.

    Parameters
    ----------
    raw : dict
        The parsed TOML document.
    name : str
    allowed : iterable of str
    missing : str, optional
        If given, the section is required and this says what it needs; otherwise a
        missing section is an empty table.
    """
    value = raw.get(name)
    if value is None:
        if missing is not None:
            raise ConfigError(f"[{name}]: missing section ({missing})")
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"[{name}]: must be a table")
    allowed = list(allowed)
    for key in value:
        if key not in allowed:
            raise ConfigError(f"[{name}] {key}: unknown key; allowed: {', '.join(allowed)}")
    return value


#: Sections a config may hold; each subcommand validates the ones it reads.
SECTIONS = (
    "model",
    "excitation",
    "output",
    "mc",
    "compute",
    "pattern",
    "objective",
    "search",
    "study",
    "pareto",
    "sequence",
)

_INT, _FLOAT, _STR, _INTS, _FLOATS, _MATRIX = "int", "float", "str", "ints", "floats", "matrix"


@dataclass(frozen=True)
class Config:
    """A validated configuration.

    Attributes
    ----------
    model : LumpedDisc, FamilyModel or CyclicModel
    engine_orders : list of int
    band : tuple of float or None
    output_directory : pathlib.Path
    raw : dict
        The parsed TOML, for subcommands that read further sections.
    path : pathlib.Path or None
    """

    model: object
    engine_orders: list
    band: tuple | None
    output_directory: Path
    raw: dict = field(repr=False)
    path: Path | None = None


def _type_name(kind: str) -> str:
    return {
        _INT: "an integer",
        _FLOAT: "a number",
        _STR: "a string",
        _INTS: "a list of integers",
        _FLOATS: "a list of numbers (or a .npy/.csv file name)",
        _MATRIX: "a matrix: a .npy or .csv file name, or a list of lists of numbers",
        "bool": "true or false",
        "table": "a table",
    }[kind]


def read_matrix(value, base: Path | None, where: str) -> np.ndarray:
    """A matrix or vector from a ``.npy``/``.csv`` file name (relative to the config) or a list."""
    if isinstance(value, str):
        path = Path(value)
        if not path.is_absolute() and base is not None:
            path = base / path
        if not path.exists():
            raise ConfigError(f"{where}: file {str(path)!r} does not exist")
        try:
            if path.suffix == ".npy":
                return np.load(path, allow_pickle=False)
            if path.suffix == ".csv":
                return np.loadtxt(path, delimiter=",", ndmin=1)
        except (ValueError, OSError) as exc:
            raise ConfigError(f"{where}: cannot read {str(path)!r}: {exc}") from None
        raise ConfigError(f"{where}: file {str(path)!r} must end in .npy or .csv")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: must be numbers, got {value!r}") from None


def _check_value(where: str, value, kind: str, base: Path | None):
    is_num = is_number
    ok = {
        _INT: lambda v: is_int(v),
        _FLOAT: lambda v: is_num(v),
        _STR: lambda v: isinstance(v, str),
        _INTS: lambda v: isinstance(v, list) and all(is_int(x) for x in v),
        _FLOATS: lambda v: (
            isinstance(v, str) or (isinstance(v, list) and all(is_num(x) for x in v))
        ),
        _MATRIX: lambda v: isinstance(v, (str, list)),
        "bool": lambda v: isinstance(v, bool),
        "table": lambda v: isinstance(v, dict),
    }[kind](value)
    if not ok:
        raise ConfigError(f"{where}: must be {_type_name(kind)}, got {value!r}")
    if kind in (_MATRIX, _FLOATS):
        return read_matrix(value, base, where)
    return value


def build_model(section: dict, base: Path | None = None):
    """Construct the model described by a ``[model]`` table.

    The allowed keys, the required ones and the kind of each value come from the model
    class registered for ``type`` (:mod:`patopt.models.registry`). A ``file`` key names
    a TOML file (relative to ``base``) whose top-level table is the model: the other
    keys of ``[model]`` then override it, so shipped configs share one model.
    """
    if not isinstance(section, dict):
        raise ConfigError("[model]: must be a table")
    section = _with_model_file(section, base)
    kind = section.get("type")
    allowed_types = ", ".join(f'"{t}"' for t in MODEL_TYPES)
    if kind is None:
        raise ConfigError(f"[model] type: missing; allowed: {allowed_types}")
    if not isinstance(kind, str) or kind not in MODEL_TYPES:
        raise ConfigError(f"[model] type: got {kind!r}; allowed: {allowed_types}")
    schema = model_schema(kind)
    keys = schema.kinds
    kwargs = {}
    for key, value in section.items():
        if key == "type":
            continue
        if key not in keys:
            allowed = ", ".join(keys)
            raise ConfigError(
                f"[model] {key}: unknown key for type {kind!r}; allowed: type, file, {allowed}"
            )
        kwargs[key] = _check_value(f"[model] {key}", value, keys[key], base)
    for key in schema.required:
        if key not in kwargs:
            raise ConfigError(f"[model] {key}: missing (required for type {kind!r})")
    try:
        return schema.cls(**kwargs)
    except ValueError as exc:
        key = getattr(exc, "field", None)
        msg = str(exc)
        if key is None:
            first = msg.split(" ", 1)[0]
            key = first if first in keys else None
        if key is not None and msg.startswith(key + " "):
            msg = msg[len(key) + 1 :]
        prefix = f"[model] {key}:" if key is not None else "[model]:"
        raise ConfigError(f"{prefix} {msg}") from None


def _with_model_file(section: dict, base: Path | None) -> dict:
    """``[model] file = "models/x.toml"``: that file's table, overridden by the others."""
    if "file" not in section:
        return section
    name = section["file"]
    if not isinstance(name, str) or not name:
        raise ConfigError(f"[model] file: must be a TOML file name, got {name!r}")
    path = Path(name)
    if not path.is_absolute() and base is not None:
        path = base / path
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"[model] file: cannot read {str(path)!r}: {exc.strerror}") from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"[model] file: {str(path)!r} is not valid TOML: {exc}") from None
    table = table.get("model", table)
    if "file" in table:
        raise ConfigError(f"[model] file: {str(path)!r} must not name another file")
    merged = {**table, **{k: v for k, v in section.items() if k != "file"}}
    return merged


def _parse_excitation(section) -> tuple[list, tuple | None]:
    if not isinstance(section, dict):
        raise ConfigError("[excitation]: must be a table")
    for key in section:
        if key not in ("engine_orders", "band"):
            raise ConfigError(f"[excitation] {key}: unknown key; allowed: engine_orders, band")
    if "engine_orders" not in section:
        raise ConfigError("[excitation] engine_orders: missing (a non-empty list of integers)")
    eos = section["engine_orders"]
    if not isinstance(eos, list) or not all(
        isinstance(e, int) and not isinstance(e, bool) for e in eos
    ):
        raise ConfigError(f"[excitation] engine_orders: must be a list of integers, got {eos!r}")
    if not eos:
        raise ConfigError("[excitation] engine_orders: must hold at least one engine order, got []")
    band = section.get("band")
    if band is not None:
        if (
            not isinstance(band, list)
            or len(band) != 2
            or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in band)
        ):
            raise ConfigError(f"[excitation] band: must be two numbers [low, high], got {band!r}")
        if not (0 < band[0] < band[1]):
            raise ConfigError(f"[excitation] band: must satisfy 0 < low < high, got {band!r}")
        band = (float(band[0]), float(band[1]))
    return eos, band


def parse_config(raw: dict, base: Path | None = None, sections=SECTIONS, path=None) -> Config:
    """Validate a parsed TOML document and build its model.

    Parameters
    ----------
    raw : dict
        The TOML document.
    base : pathlib.Path, optional
        Directory that relative file names are resolved against.
    sections : sequence of str
        Top-level tables allowed (each subcommand allows its own).
    """
    for key in raw:
        if key not in sections:
            raise ConfigError(f"[{key}]: unknown section; allowed: {', '.join(sections)}")
    if "model" not in raw:
        raise ConfigError("[model]: missing section")
    if "excitation" not in raw:
        raise ConfigError("[excitation]: missing section")
    model = build_model(raw["model"], base)
    eos, band = _parse_excitation(raw["excitation"])
    out = raw.get("output", {})
    if not isinstance(out, dict):
        raise ConfigError("[output]: must be a table")
    out_dir = out.get("directory", "results")
    if not isinstance(out_dir, str) or not out_dir:
        raise ConfigError(f"[output] directory: must be a non-empty string, got {out_dir!r}")
    directory = Path(out_dir)
    if band is not None:
        from .response import _check_band

        try:
            _check_band(model, band)
        except ValueError as exc:
            raise ConfigError(f"[excitation] {exc}") from None
    return Config(
        model=model, engine_orders=eos, band=band, output_directory=directory, raw=raw, path=path
    )


def load_config(path, sections=SECTIONS) -> Config:
    """Read and validate a TOML config file.

    Relative file names of matrices and vectors are resolved against the directory of
    the config file; ``[output] directory`` is relative to the current working directory.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.toml`` file.
    sections : sequence of str
        Top-level tables allowed.

    Returns
    -------
    Config
        With the constructed ``model``, ``engine_orders``, ``band``,
        ``output_directory`` and the parsed document as ``raw``.

    Raises
    ------
    ConfigError
        A missing file, invalid TOML, or a bad key or value (the message names it).
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return parse_config(raw, base=path.parent, sections=sections, path=path)
