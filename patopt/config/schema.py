"""TOML configuration: schema, validation and model construction.

Every key is checked before any computation starts; errors name the section, the key,
the value and what is allowed, e.g. ``[model] loss_factor: must be > 0, got -0.1``.
"""

from __future__ import annotations

import io
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse

from patopt import models as _models  # noqa: F401  (registers the model types)
from patopt.config.settings import Rule, parse_compute, parse_output, parse_section, setting
from patopt.engine.response import _check_band
from patopt.errors import ConfigError, label, show
from patopt.io.headers import check_matrix_header
from patopt.io.mesh import MESH_SUFFIXES, read_mesh
from patopt.io.resolver import resolver_for
from patopt.models.registry import MODEL_TYPES, model_schema
from patopt.models.tracking import SpeedSweep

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
    "read_tuned_frequencies",
    "is_number",
    "is_int",
    "section",
    "loads_toml",
    "check_nesting",
]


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
            raise ConfigError(f"[{name}] {label(key)}: unknown key; allowed: {', '.join(allowed)}")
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
        "model": "a model table or a TOML file name",
        "mesh": f"a mesh file name ({', '.join(MESH_SUFFIXES)})",
    }[kind]


#: Matrix file suffixes read by :func:`read_matrix` (``.full`` needs the ``fe`` extra).
MATRIX_SUFFIXES = (".npy", ".npz", ".csv", ".mtx", ".mm", ".rua", ".rsa", ".hb", ".full")


def read_matrix(value, base: Path | None, where: str) -> np.ndarray:
    """A matrix or vector from a file name (relative to the config) or a list.

    File formats, by suffix: ``.npy``; ``.npz`` (one array, a ``scipy.sparse.save_npz``
    file, or ``name.npz#key``); ``.csv`` (numbers, or a tuned-frequency table with the
    header ``nodal_diameter, family, frequency``: see :func:`read_tuned_frequencies`);
    Matrix Market ``.mtx``/``.mm``; Harwell-Boeing ``.rua``/``.rsa``/``.hb`` (what
    ANSYS ``HBMAT`` writes; symmetric files are expanded); ANSYS ``.full`` with
    ``#K`` or ``#M`` (needs ``pip install "patopt[fe]"``). Sparse files (Matrix Market
    coordinate, Harwell-Boeing, sparse ``.npz``, ``.full``) stay sparse: a
    ``scipy.sparse.csr_array`` (a stored triangle of a symmetric matrix mirrored, still
    sparse); nothing here forms a dense copy of them.
    """
    if isinstance(value, str):
        name, _, key = value.partition("#")
        files = resolver_for(base)
        if Path(name).suffix not in MATRIX_SUFFIXES:
            raise ConfigError(
                f"{where}: file {name!r} must end in one of {', '.join(MATRIX_SUFFIXES)}"
            )
        path = files.path(name, where)  # the sandbox, a regular file, the size limit
        check_matrix_header(path, where, files.show(path))
        try:
            return _read_matrix_file(path, key, where)
        except ConfigError:
            raise
        except (ValueError, OSError, KeyError, IndexError, EOFError) as exc:
            shown = files.show(path)
            raise ConfigError(f"{where}: cannot read {shown!r}: {files.detail(exc)}") from None
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: must be numbers, got {value!r}") from None


def _dense(a):
    """A float matrix; a matrix stored as one triangle is mirrored.

    Sparse input stays sparse (``csr_array``, mirrored without densifying); dense
    input stays a dense ndarray.
    """
    if scipy.sparse.issparse(a):
        return _mirrored_sparse(a)
    a = np.asarray(a, dtype=float)
    if a.ndim == 2 and a.shape[0] == a.shape[1] and a.shape[0] > 1:
        lower, upper = np.tril(a, -1), np.triu(a, 1)
        if not np.any(upper) and np.any(lower):
            a = a + lower.T
        elif not np.any(lower) and np.any(upper):
            a = a + upper.T
    return a


def _mirrored_sparse(a):
    """``csr_array`` of a sparse matrix, a stored triangle mirrored (sparse throughout)."""
    a = scipy.sparse.csr_array(a, dtype=float)
    a.sum_duplicates()
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 2:
        return a
    lower = scipy.sparse.tril(a, -1, format="csr")
    upper = scipy.sparse.triu(a, 1, format="csr")
    if upper.count_nonzero() == 0 and lower.count_nonzero():
        a = a + lower.T
    elif lower.count_nonzero() == 0 and upper.count_nonzero():
        a = a + upper.T
    return scipy.sparse.csr_array(a)


def _read_matrix_file(path: Path, key: str, where: str) -> np.ndarray:
    suffix = path.suffix
    if suffix == ".npy":
        return np.load(path, allow_pickle=False)
    if suffix == ".csv":
        head = path.read_text().lstrip().split("\n", 1)[0].lower()
        if "nodal_diameter" in head:
            return read_tuned_frequencies(path, where)
        return np.loadtxt(path, delimiter=",", ndmin=1)
    if suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            names = list(z.files)
            if "format" in names and "indptr" in names:
                return _dense(scipy.sparse.load_npz(path))
            if key:
                if key not in names:
                    raise ConfigError(
                        f"{where}: {str(path)!r} has no array {key!r}; it has {names}"
                    )
                return _dense(z[key])
            if len(names) != 1:
                raise ConfigError(
                    f"{where}: {str(path)!r} holds {len(names)} arrays {names}; name one as "
                    f'"{path.name}#{names[0]}"'
                )
            return _dense(z[names[0]])
    if suffix in (".mtx", ".mm"):
        return _dense(scipy.io.mmread(path))
    if suffix in (".rua", ".rsa", ".hb"):
        return _read_harwell_boeing(path)
    return _read_ansys_full(path, key, where)


def _read_harwell_boeing(path: Path) -> np.ndarray:
    """Harwell-Boeing: scipy reads unsymmetric ``RUA``; a symmetric ``RSA`` file stores
    one triangle in the same layout, so it is read as ``RUA`` and mirrored."""

    lines = path.read_text().splitlines(keepends=True)
    if len(lines) < 4:
        raise ValueError("not a Harwell-Boeing file (fewer than 4 header lines)")
    kind = lines[2][:3].upper()
    if kind not in ("RUA", "RSA"):
        raise ValueError(f"Harwell-Boeing type {kind!r} is not supported (only RUA, RSA)")
    lines[2] = "RUA" + lines[2][3:]
    return _dense(scipy.io.hb_read(io.StringIO("".join(lines))))


def _read_ansys_full(path: Path, key: str, where: str) -> np.ndarray:
    if key.upper() not in ("K", "M"):
        raise ConfigError(f'{where}: name the matrix of {path.name!r}: "{path.name}#K" or "#M"')
    try:
        from ansys.mapdl.reader import read_binary
    except ImportError:
        raise ConfigError(
            f'{where}: reading ANSYS .full files needs ansys-mapdl-reader: pip install "patopt[fe]"'
        ) from None
    _, k, m = read_binary(str(path)).load_km(as_sparse=True, sort=True)
    return _dense(k if key.upper() == "K" else m)


def read_tuned_frequencies(path, where: str = "tuned frequencies") -> np.ndarray:
    """A CSV table ``nodal_diameter, family, frequency`` (one row per pair).

    Returns
    -------
    ndarray, shape (n_nd, n_families)
        Frequency of family f at nodal diameter n in row n, column f; every pair
        0..max must be given exactly once.
    """
    path = Path(path)
    files = resolver_for(path.parent)
    try:
        rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        shown = files.show(path)
        raise ConfigError(f"{where}: cannot read {shown!r}: {files.detail(exc)}") from None
    if rows.shape[1] != 3:
        raise ConfigError(
            f"{where}: {str(path)!r} must have 3 columns nodal_diameter, family, frequency"
        )
    nd, fam = rows[:, 0], rows[:, 1]
    if np.any(nd != np.round(nd)) or np.any(fam != np.round(fam)) or nd.min() < 0 or fam.min() < 0:
        raise ConfigError(f"{where}: nodal_diameter and family must be integers >= 0")
    nd, fam = nd.astype(int), fam.astype(int)
    table = np.full((nd.max() + 1, fam.max() + 1), np.nan)
    for n, f, w in zip(nd, fam, rows[:, 2]):
        if not np.isnan(table[n, f]):
            raise ConfigError(f"{where}: nodal diameter {n}, family {f} given twice")
        table[n, f] = w
    missing = np.argwhere(np.isnan(table))
    if missing.size:
        n, f = missing[0]
        raise ConfigError(f"{where}: nodal diameter {n}, family {f} missing in {str(path)!r}")
    return table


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
        "model": lambda v: isinstance(v, (dict, str)),
        "mesh": lambda v: isinstance(v, str),
    }[kind](value)
    if not ok:
        raise ConfigError(f"{where}: must be {_type_name(kind)}, got {show(value)}")
    if kind in (_MATRIX, _FLOATS):
        return read_matrix(value, base, where)
    if kind == "model":
        return _sub_model(where, value, base)
    if kind == "mesh":
        if Path(value).suffix.lower() not in MESH_SUFFIXES:
            raise ConfigError(
                f"{where}: file {value!r} must end in one of {', '.join(MESH_SUFFIXES)}"
            )
        return read_mesh(resolver_for(base).path(value, where), where)
    return value


def _sub_model(where: str, value, base: Path | None):
    """A model named inside another (a reduced model's ``source``), one level deeper."""
    files = resolver_for(base)
    if isinstance(value, str):
        path = files.locate(value, where)
        value, base = {"file": path.name}, files.child(path, where)
    else:
        base = files.child(files.base / "source", where)
    try:
        return build_model(value, base)
    except ConfigError as exc:
        raise ConfigError(f"{where} -> {exc}") from None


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
                f"[model] {label(key)}: unknown key for type {kind!r}; allowed: type, file, "
                f"{allowed}"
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
    files = resolver_for(base)
    text = files.read_text(name, "[model] file", "a TOML file")
    shown = files.show(files.locate(name, "[model] file"))
    table = loads_toml(text, f"[model] file: {shown!r}")
    table = table.get("model", table)
    if not isinstance(table, dict):
        raise ConfigError(f"[model] file: {shown!r} must hold a [model] table")
    if "file" in table:
        raise ConfigError(f"[model] file: {shown!r} must not name another file")
    merged = {**table, **{k: v for k, v in section.items() if k != "file"}}
    return merged


def _parse_excitation(section) -> tuple[list, tuple | None, tuple | None]:
    ex = parse_section(ExcitationSettings, section, "excitation", required="needs engine_orders")
    band = None if ex.band is None else (float(ex.band[0]), float(ex.band[1]))
    if ex.sweep is None:
        for key in ("speed_range", "speed_unit"):
            if getattr(ex, key) is not None:
                raise ConfigError(f'[excitation] {key}: only with sweep = "speed"')
        return list(ex.engine_orders), band, None
    if ex.speed_range is None:
        raise ConfigError('[excitation] speed_range: missing (needed by sweep = "speed")')
    if band is not None:
        raise ConfigError('[excitation] band: not with sweep = "speed" (speed_range is the band)')
    if 0 in ex.engine_orders:
        raise ConfigError('[excitation] engine_orders: sweep = "speed" needs non-zero orders')
    unit = 1.0 if ex.speed_unit in (None, "rad/s") else 2.0 * np.pi / 60.0
    return list(ex.engine_orders), None, (unit * ex.speed_range[0], unit * ex.speed_range[1])


def _positive_band(value, context):
    return None if value[0] > 0 else "low must be > 0"


@dataclass(frozen=True)
class ExcitationSettings:
    """``[excitation]``: engine orders (any integers; e and e mod N excite alike) and band,
    or ``sweep = "speed"`` with ``speed_range`` (``speed_unit`` "rad/s", the default, or
    "rpm"): order tracking (:mod:`patopt.models.tracking`)."""

    engine_orders: list = setting(
        kind="list",
        nonempty=True,
        unique=True,
        items=Rule("int"),
        allowed="a non-empty list of distinct integers (negative = other direction)",
    )
    band: list | None = setting(
        None,
        kind="pair",
        optional=True,
        check=_positive_band,
        allowed="[low, high], two finite numbers with 0 < low < high (model frequency unit)",
    )
    sweep: str | None = setting(
        None,
        kind="str",
        optional=True,
        choices=("speed",),
        allowed='"speed": order tracking through speed_range (w = |e| Omega)',
    )
    speed_range: list | None = setting(
        None,
        kind="pair",
        optional=True,
        ge=0,
        allowed="[low, high], two finite numbers with 0 <= low <= high (speed_unit)",
    )
    speed_unit: str | None = setting(
        None, kind="str", optional=True, choices=("rad/s", "rpm"), allowed='"rad/s" or "rpm"'
    )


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
            raise ConfigError(f"[{label(key)}]: unknown section; allowed: {', '.join(sections)}")
    if "model" not in raw:
        raise ConfigError("[model]: missing section")
    if "excitation" not in raw:
        raise ConfigError("[excitation]: missing section")
    model = build_model(raw["model"], base)
    eos, band, speed_range = _parse_excitation(raw["excitation"])
    if speed_range is not None:
        try:
            model = SpeedSweep(model, speed_range)
        except ValueError as exc:
            raise ConfigError(f"[excitation] {exc}") from None
    directory = Path(parse_output(raw).directory)
    parse_compute(raw)
    if band is not None:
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
    files = resolver_for(None)
    text = files.read_text(path, "config file", "a TOML config")
    raw = loads_toml(text, f"config file {files.show(path)!r}")
    return parse_config(raw, base=path.parent, sections=sections, path=path)


#: the deepest nesting of tables and arrays a config may have
MAX_NESTING = 32


def loads_toml(text: str, where: str) -> dict:
    """Parse TOML text; invalid or too deeply nested text is a ConfigError naming ``where``."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where}: nested more than {MAX_NESTING} levels deep") from None
    check_nesting(raw, where)
    return raw


def check_nesting(value, where: str, limit: int = MAX_NESTING) -> None:
    """Refuse tables and arrays nested more than ``limit`` levels deep (iteratively)."""
    stack = [(value, 0)]
    while stack:
        v, d = stack.pop()
        if d > limit:
            raise ConfigError(f"{where}: nested more than {limit} levels deep; allowed: {limit}")
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
