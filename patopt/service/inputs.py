"""What the API accepts: file names, uploaded files, configs and options.

Every rule here answers a bad request with a :class:`~patopt.config.ConfigError` whose
one-line message names the key; the API turns it into HTTP 422.
"""

from __future__ import annotations

import base64
import binascii
from pathlib import Path

from patopt.config import ConfigError, _with_model_file
from patopt.config.schema import check_nesting, loads_toml

#: the CLI's file flags and the fixed upload keys they map to
FILE_OPTIONS = {
    "evaluate": {"deviations": "deviations.csv"},
    "sequence": {"blades": "blades.csv", "spares": "spares.csv"},
}
#: keys the server decides; a config from the API may not set them
SERVER_KEYS = (("search", "storage"), ("compute", "scheduler"))
#: options the server decides
SERVER_OPTIONS = ("scheduler", "storage", "output")


def check_file_name(name, where="files") -> str:
    """A plain file name: no path separator, no ``..``, not empty, at most 200 characters."""
    if (
        not isinstance(name, str)
        or not name
        or "/" in name
        or "\\" in name
        or ".." in name
        or "\x00" in name
        or name.startswith("~")
        or len(name) > 200
        or name in (".",)
    ):
        raise ConfigError(
            f"{where}: file name {name!r} is not allowed; use a plain name without a path "
            "separator or '..'"
        )
    return name


def decode_files(files) -> dict:
    """``{name: text}`` or ``{name: {"base64": ...}}`` -> ``{name: bytes}``."""
    if files is None:
        return {}
    if not isinstance(files, dict):
        raise ConfigError("files: must be a table of file name -> text or {base64: ...}")
    out = {}
    for name, value in files.items():
        check_file_name(name)
        if isinstance(value, str):
            out[name] = value.encode()
        elif (
            isinstance(value, dict)
            and set(value) == {"base64"}
            and isinstance(value["base64"], str)
        ):
            try:
                out[name] = base64.b64decode(value["base64"], validate=True)
            except (binascii.Error, ValueError):
                raise ConfigError(f"files[{name!r}]: not valid base64") from None
        else:
            raise ConfigError(f'files[{name!r}]: must be text or {{"base64": "..."}}')
    return out


def parse_config_input(config) -> dict:
    """TOML text or a table -> the parsed table (never a file name read from disk)."""
    if isinstance(config, str):
        config = loads_toml(config, "config")
    if not isinstance(config, dict):
        raise ConfigError("config: must be TOML text or a table")
    check_nesting(config, "config")
    return config


def _where(path) -> str:
    if not path:
        return "config"
    head, rest = path[0], path[1:]
    tail = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in rest).lstrip(".")
    return f"[{head}] {tail}".rstrip() if tail else f"[{head}]"


def _check_strings(value, path):
    if isinstance(value, dict):
        for k, v in value.items():
            _check_strings(v, (*path, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_strings(v, (*path, i))
    elif isinstance(value, str) and _outside(value):
        raise ConfigError(f"{_where(path)}: {value!r} {_OUTSIDE}")


_OUTSIDE = "names a file outside the job directory; upload the file in files and name it by its key"


def _outside(value: str) -> bool:
    """Whether a string could name a file outside the job directory."""
    return (
        "/" in value
        or "\\" in value
        or ".." in value
        or value.startswith("~")
        or (len(value) > 1 and value[1] == ":")
    )


def sanitize_config(raw: dict) -> dict:
    """The config a job from the API may run: no server keys, no file outside the job.

    ``[output] directory`` is dropped (the server writes into the job's directory).
    """
    raw = dict(raw)
    for section, key in SERVER_KEYS:
        if isinstance(raw.get(section), dict) and key in raw[section]:
            raise ConfigError(
                f"[{section}] {key}: chosen by the server for jobs submitted to it; remove this key"
            )
    if isinstance(raw.get("output"), dict):
        out = {k: v for k, v in raw["output"].items() if k != "directory"}
        if out:
            raw["output"] = out
        else:
            raw.pop("output")
    _check_strings(raw, ())
    return raw


def job_options(command: str, options, files: dict) -> dict:
    """The job's options: the request's, plus the file flags of the uploaded fixed keys."""
    if options is None:
        options = {}
    if not isinstance(options, dict):
        raise ConfigError("options: must be a table of option name -> value")
    out = {}
    for key, value in options.items():
        if key in SERVER_OPTIONS:
            raise ConfigError(f"options.{key}: chosen by the server; remove this option")
        if not (value is None or isinstance(value, (bool, int, float, str))):
            raise ConfigError(f"options.{key}: must be a number, a string or a boolean")
        if isinstance(value, str) and _outside(value):
            raise ConfigError(f"options.{key}: {value!r} {_OUTSIDE}")
        out[key] = value
    for option, name in FILE_OPTIONS.get(command, {}).items():
        if name in files and option not in out:
            out[option] = name
    for option in FILE_OPTIONS.get(command, {}):
        if isinstance(out.get(option), str) and out[option] not in files:
            raise ConfigError(
                f"options.{option}: {out[option]!r} is not one of the uploaded files "
                f"({', '.join(sorted(files)) or 'none'})"
            )
    return out


def server_config(name, configs_dir) -> tuple[dict, dict]:
    """One of the server's own configs (``--configs``), made self-contained for a job.

    Its ``[model] file`` is read into the model table, and every other value naming a file
    next to it (a matrix, a vector) is copied into the job under its plain name.

    Returns
    -------
    (dict, dict)
        The parsed config and ``{name: bytes}`` files to store with the job.
    """

    check_file_name(name, "server_config")
    root = Path(configs_dir).resolve() if configs_dir else None
    path = root / name if root else None
    if path is None or not path.is_file() or path.suffix != ".toml":
        raise ConfigError(f"server_config: no config {name!r} on this server")
    raw = loads_toml(path.read_text(), f"server_config: {name!r}")
    if isinstance(raw.get("model"), dict):
        raw["model"] = _with_model_file(raw["model"], root)
    files = {}

    def inline(value):
        if isinstance(value, dict):
            return {k: inline(v) for k, v in value.items()}
        if isinstance(value, list):
            return [inline(v) for v in value]
        if isinstance(value, str) and value.endswith((".npy", ".csv", ".toml", ".txt")):
            p = (root / value).resolve()
            if p.is_file() and root in p.parents:
                files[p.name] = p.read_bytes()
                return p.name
        return value

    return inline(raw), files
