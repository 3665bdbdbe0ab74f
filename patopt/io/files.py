"""Reading pattern files and writing results atomically."""

from __future__ import annotations

import json
import os
import re
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from patopt.io.interrupt import pid_alive

__all__ = [
    "read_patterns",
    "write_json_atomic",
    "write_text_atomic",
    "output_directory_problem",
    "check_output_directory",
    "check_output_file",
    "write_bytes_atomic",
    "file_lock",
    "remove_stale_temporaries",
]


def read_patterns(path, n_blades: int) -> tuple[list[str], np.ndarray]:
    """Read patterns from a CSV file: one row per pattern, N deviations (fractions).

    Blank lines and lines starting with ``#`` are ignored. A row may start with a
    non-numeric name, so it has N + 1 fields; otherwise patterns are named
    ``pattern_0``, ``pattern_1``, ...

    Returns
    -------
    names : list of str
    deviations : ndarray, shape (B, N)

    Raises
    ------
    ValueError
        Missing file, a row of the wrong length or a value that is not a number, with
        the line number.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"deviations file {str(path)!r} does not exist")
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ValueError(
            f"deviations file {str(path)!r}: cannot read it: {exc.strerror or exc}"
        ) from None
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"deviations file {str(path)!r}: not UTF-8 text (byte {exc.start}); expected CSV"
        ) from None
    names, rows = [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = [f.strip() for f in text.split(",")]
        name = None
        if len(fields) == n_blades + 1:
            name, fields = fields[0], fields[1:]
        if len(fields) != n_blades:
            raise ValueError(
                f"deviations file {path}:{lineno}: expected {n_blades} deviations (one per "
                f"blade), got {len(fields)} fields"
            )
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise ValueError(
                f"deviations file {path}:{lineno}: deviations must be numbers, got {text[:80]!r}"
            ) from None
        names.append(name or f"pattern_{len(rows)}")
        rows.append(values)
    if not rows:
        raise ValueError(f"deviations file {path}: holds no pattern")
    return names, np.array(rows)


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and an atomic rename."""
    write_bytes_atomic(path, text.encode("utf-8"))


def _tmp_prefix(path: Path) -> str:
    # the writer's pid in the name lets a later run remove what a killed one left
    return f".{path.name}.pid{os.getpid()}."


def write_bytes_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder, flushed to
    disk, and an atomic rename: readers see the old file or the new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_tmp_prefix(path), suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path, data) -> None:
    """Write ``data`` as indented JSON, atomically (NumPy scalars and arrays allowed)."""

    def default(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"cannot serialise {type(o).__name__}")

    try:
        text = json.dumps(data, indent=2, default=default, allow_nan=False)
    except ValueError:  # NaN or inf: not JSON, and never a result
        raise ValueError(f"{path}: refusing to write a NaN or infinite number as JSON") from None
    write_text_atomic(path, text + "\n")


def output_directory_problem(path) -> str | None:
    """None if ``path`` is (or can be created as) a writable directory, else why not.

    Nothing is created: the nearest existing ancestor must be a directory in which a
    probe file can be created (and is removed at once).
    """
    path = Path(path)
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        return f"{str(probe)!r} is a file, not a directory"
    try:
        fd, tmp = tempfile.mkstemp(dir=probe, prefix=".patopt-probe-", suffix=".tmp")
    except OSError as exc:
        return f"cannot write in {str(probe)!r}: {exc.strerror or exc}"
    os.close(fd)
    os.unlink(tmp)
    return None


def check_output_directory(path, where: str) -> Path:
    """Raise ``ValueError`` naming ``where`` if results cannot be written to ``path``."""
    problem = output_directory_problem(path)
    if problem is not None:
        raise ValueError(f"{where}: got {str(path)!r}; {problem}; allowed: a writable directory")
    return Path(path)


def check_output_file(path, where: str) -> Path:
    """Raise ``ValueError`` naming ``where`` if the file ``path`` cannot be written."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{where}: got {str(path)!r}, a directory; allowed: a file name")
    problem = output_directory_problem(path.parent)
    if problem is not None:
        raise ValueError(f"{where}: got {str(path)!r}; {problem}; allowed: a writable file")
    return path


@contextmanager
def file_lock(path):
    """An exclusive advisory lock (``fcntl.flock``) on ``path``, held for the block.

    Serialises processes on one machine (study creation, trial claims, output commits).
    """
    import fcntl

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


_TMP = re.compile(r"^\..+\.pid(\d+)\.[^.]+\.tmp$")


def remove_stale_temporaries(folder, max_age_s: float = 600.0) -> list[str]:
    """Delete ``.*.tmp`` files a killed writer left in ``folder``.

    A temporary file whose writer (the pid in its name) is no longer running is
    removed; one without a pid only once it is older than ``max_age_s`` seconds.
    Files of live writers are never touched.

    Returns
    -------
    list of str
        The names removed.
    """

    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    now = time.time()
    for p in folder.glob(".*.tmp"):
        m = _TMP.match(p.name)
        try:
            stale = (not pid_alive(int(m.group(1)))) if m else now - p.stat().st_mtime > max_age_s
            if stale:
                p.unlink()
                removed.append(p.name)
        except OSError:
            continue
    return removed
