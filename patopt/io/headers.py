"""Matrix file headers checked before a reader allocates anything.

A Matrix Market header may declare 10^6 x 10^6 in a few bytes; a ``.npy`` header may
declare a complex dtype. :func:`check_matrix_header` reads only the header and refuses
sizes beyond the memory limit, complex values (a model's matrices are real) and
pattern-only files (no values at all) with a message naming the key.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from patopt.errors import ConfigError

__all__ = ["check_matrix_header", "dense_limit_bytes"]


def dense_limit_bytes() -> int:
    """Half the machine's memory in bytes (4 GiB where it cannot be found out)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return 4 << 30


def _refuse(where: str, shown: str, why: str) -> ConfigError:
    return ConfigError(f"{where}: cannot read {shown!r}: {why}")


def _too_big(where, shown, rows, cols) -> ConfigError | None:
    need = rows * cols * 8
    limit = dense_limit_bytes()
    if rows < 0 or cols < 0 or need > limit:
        why = (
            f"it declares a {rows} x {cols} matrix ({need / 2**30:.3g} GiB dense); allowed: "
            f"at most {limit / 2**30:.3g} GiB on this machine"
        )
        return _refuse(where, shown, why)
    return None


def _matrix_market(path: Path, where: str, shown: str) -> None:
    with open(path, "rb") as fh:
        head = fh.read(65536).decode("latin-1")
    lines = head.splitlines()
    if not lines or not lines[0].lower().startswith("%%matrixmarket"):
        raise _refuse(where, shown, "not a Matrix Market file (no %%MatrixMarket header line)")
    fields = lines[0].lower().split()
    if len(fields) < 5 or fields[1] != "matrix":
        raise _refuse(where, shown, "a malformed %%MatrixMarket header line")
    layout, field = fields[2], fields[3]
    if field == "complex":
        raise _refuse(where, shown, "it holds complex values; allowed: real (or integer) values")
    if field == "pattern":
        raise _refuse(where, shown, "pattern-only (positions, no values); allowed: a real matrix")
    for line in lines[1:]:
        text = line.strip()
        if not text or text.startswith("%"):
            continue
        want = 3 if layout == "coordinate" else 2
        try:
            sizes = [int(p) for p in text.split()[:want]]
        except ValueError:
            sizes = []
        if len(sizes) != want:
            raise _refuse(where, shown, "a malformed size line after the header")
        problem = _too_big(where, shown, sizes[0], sizes[1])
        if problem is not None:
            raise problem
        return


def _npy(path: Path, where: str, shown: str) -> None:
    with open(path, "rb") as fh:
        try:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
            else:  # a newer header: np.load checks it
                return
        except (ValueError, OSError, SyntaxError) as exc:
            raise _refuse(where, shown, f"not a valid .npy file ({type(exc).__name__})") from None
    if dtype.kind == "c":
        raise _refuse(where, shown, f"it holds complex values ({dtype}); allowed: real numbers")
    if dtype.kind not in "biuf":
        raise _refuse(where, shown, f"it holds dtype {dtype}; allowed: real numbers")
    if len(shape) == 2:
        problem = _too_big(where, shown, shape[0], shape[1])
        if problem is not None:
            raise problem


def check_matrix_header(path, where: str, shown: str | None = None) -> None:
    """Check a matrix file's header before it is read (Matrix Market and ``.npy``).

    Parameters
    ----------
    path : path
        A file already checked by the resolver (a regular file within the size limit).
    where : str
        The key, for messages.
    shown : str, optional
        The file as messages show it (default: ``path``).

    Raises
    ------
    ConfigError
        A declared size beyond :func:`dense_limit_bytes`, complex values, a pattern-only
        Matrix Market file or a malformed header.
    """
    path = Path(path)
    shown = str(path) if shown is None else shown
    if path.suffix in (".mtx", ".mm"):
        _matrix_market(path, where, shown)
    elif path.suffix == ".npy":
        _npy(path, where, shown)
