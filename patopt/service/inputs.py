"""What the API accepts: file names, uploaded files, configs and options.

Every rule here answers a bad request with a :class:`~patopt.config.ConfigError` whose
one-line message names the key; the API turns it into HTTP 422.
"""

from __future__ import annotations

import base64
import binascii
import unicodedata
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


#: the longest Idempotency-Key header (characters)
KEY_CHARS = 200


def _control(text: str) -> bool:
    """Whether ``text`` holds a control, format or line/paragraph separator character."""
    return any(unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp") for c in text)


def check_label(label, where="label", limit=100) -> str | None:
    """A job's label (a disc or engine serial): at most ``limit`` printable characters,
    trimmed; empty means none."""
    if label is None:
        return None
    if not isinstance(label, str):
        raise ConfigError(f"{where}: must be text, got {type(label).__name__}")
    if _control(label):  # before trimming: strip() takes some of them for spaces
        raise ConfigError(f"{where}: control characters (tab, newline, NUL, ...) are not allowed")
    label = label.strip()
    if len(label) > limit:
        raise ConfigError(f"{where}: {len(label)} characters; at most {limit} allowed")
    return label or None


def check_idempotency_key(key) -> str | None:
    """An ``Idempotency-Key`` header: 1 to :data:`KEY_CHARS` visible ASCII characters."""
    if key is None:
        return None
    if not 0 < len(key) <= KEY_CHARS or not all("!" <= c <= "~" for c in key):
        raise ConfigError(
            f"Idempotency-Key: must be 1 to {KEY_CHARS} visible ASCII characters (a UUID, "
            f"say), got {len(key)} characters"
            + ("" if all("!" <= c <= "~" for c in key) else " with spaces or other characters")
        )
    return key


def check_file_names(names, files: dict) -> dict:
    """``file_names``: the client's own names of uploaded files, ``{key: shown name}``."""
    if names is None:
        return {}
    if not isinstance(names, dict):
        raise ConfigError("file_names: must be a table of upload key -> the file's own name")
    for key, shown in names.items():
        if key not in files:
            raise ConfigError(
                f"file_names[{key!r}]: no such upload; uploaded: {', '.join(sorted(files))}"
            )
        check_label(shown, f"file_names[{key!r}]", limit=200)
    return {k: v.strip() for k, v in names.items() if v.strip()}
