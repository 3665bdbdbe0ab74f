"""Checkpoint stores owned by the caller of a job: JSON and NPZ, never pickle."""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["CheckpointStore", "MemoryCheckpoints"]


class CheckpointStore:
    """A folder of named checkpoints, each replaced atomically.

    A job saves what it has finished (``save_json`` / ``save_arrays``) and, when it
    starts again with the same store, loads it and continues. The caller owns the store
    (the CLI puts it in the output directory, the service in the job's folder), so a job
    never decides where its state lives. Arrays are read with ``allow_pickle=False``.

    Parameters
    ----------
    directory : path
    """

    def __init__(self, directory):
        self.directory = Path(directory)

    def _path(self, name: str, suffix: str) -> Path:
        if not name or "/" in name or "\\" in name or name.startswith("."):
            raise ValueError(f"checkpoint name must be a plain file name, got {name!r}")
        return self.directory / f"{name}{suffix}"

    def _replace(self, path: Path, data: bytes) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    def save_json(self, name: str, data) -> None:
        """Save JSON-serialisable ``data`` under ``name``."""
        self._replace(self._path(name, ".json"), json.dumps(data, indent=1).encode())

    def load_json(self, name: str, default=None):
        """The data saved under ``name``, or ``default``."""
        path = self._path(name, ".json")
        if not path.exists():
            return default
        return json.loads(path.read_text())

    def save_arrays(self, name: str, **arrays) -> None:
        """Save NumPy arrays under ``name`` (an ``.npz``)."""
        buf = io.BytesIO()
        np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
        self._replace(self._path(name, ".npz"), buf.getvalue())

    def load_arrays(self, name: str):
        """The arrays saved under ``name`` as a dict, or None."""
        path = self._path(name, ".npz")
        if not path.exists():
            return None
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    def clear(self, name: str) -> None:
        """Forget ``name``."""
        for suffix in (".json", ".npz"):
            self._path(name, suffix).unlink(missing_ok=True)

    def names(self, prefix: str = "") -> list:
        """Saved names starting with ``prefix``, sorted."""
        if not self.directory.is_dir():
            return []
        found = {
            p.name[: -len(p.suffix)]
            for p in self.directory.iterdir()
            if p.suffix in (".json", ".npz") and not p.name.startswith(".")
        }
        return sorted(n for n in found if n.startswith(prefix))

    def clear_prefix(self, prefix: str) -> None:
        """Forget every name starting with ``prefix``."""
        for name in self.names(prefix):
            self.clear(name)

    @property
    def location(self) -> str:
        """Where the checkpoints live (for messages)."""
        return str(self.directory)


class MemoryCheckpoints(CheckpointStore):
    """A store in memory (notebooks, tests): the same interface, nothing on disk."""

    def __init__(self):
        self._data = {}

    def save_json(self, name, data):
        self._data[name + ".json"] = json.loads(json.dumps(data))

    def load_json(self, name, default=None):
        return self._data.get(name + ".json", default)

    def save_arrays(self, name, **arrays):
        self._data[name + ".npz"] = {k: np.array(v) for k, v in arrays.items()}

    def load_arrays(self, name):
        return self._data.get(name + ".npz")

    def clear(self, name):
        self._data.pop(name + ".json", None)
        self._data.pop(name + ".npz", None)

    def names(self, prefix=""):
        return sorted({k.rsplit(".", 1)[0] for k in self._data if k.startswith(prefix)})

    @property
    def location(self):
        return "memory"
