"""Output sets written as a unit, their manifests, and config fingerprints.

Several commands share one ``[output] directory``, and a command writes several files.
:class:`OutputSet` stages a command's files in a private folder, then, under a lock,
records a commit journal, renames every file into place and writes
``<command>.manifest.json`` last (config hash, seed, every file with its SHA-256,
``complete`` true or false). A process killed during the renames leaves the journal;
the next start (:func:`recover`) rolls the commit forward, so the set on disk is always
either the old one or the new one, and the manifest describes it. Staging folders and
temporary files of dead processes are removed on start.

:func:`fingerprint` hashes the parts of a validated config that decide a command's
results (model, objective, pattern space, ...), so a rerun that would resume a study or
checkpoint made with a different config can name what changed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from patopt.io.files import file_lock, remove_stale_temporaries, write_json_atomic
from patopt.io.interrupt import pid_alive

__all__ = [
    "OutputSet",
    "canonical",
    "digest",
    "fingerprint",
    "config_hash",
    "changed_parts",
    "recover",
    "read_manifest",
    "verify_manifest",
]


def canonical(obj):
    """A JSON-able, canonical form: dataclasses (models) as their type and init
    fields, arrays as nested lists, tuples as lists, mappings with string keys."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {"type": type(obj).__name__}
        for f in dataclasses.fields(obj):
            if f.init:
                out[f.name] = canonical(getattr(obj, f.name))
        return out
    if isinstance(obj, dict):
        return {str(k): canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [canonical(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return canonical(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if hasattr(obj, "__dict__"):  # plain objects (objectives): type and public attributes
        out = {"type": type(obj).__name__}
        out.update({k: canonical(v) for k, v in vars(obj).items() if not k.startswith("_")})
        return out
    return repr(obj)


def digest(obj) -> str:
    """SHA-256 (hex) of the canonical JSON of ``obj`` (sorted keys, no spaces)."""
    text = json.dumps(canonical(obj), sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def fingerprint(parts: dict) -> dict:
    """``{"hash": digest of all parts, "parts": {name: digest}}``.

    Parameters
    ----------
    parts : dict
        Name (as the user knows it, e.g. ``"[model]"``) -> the validated value.
    """
    hashed = {name: digest(value) for name, value in parts.items()}
    return {"hash": digest(hashed), "parts": hashed}


def config_hash(cfg) -> str:
    """SHA-256 of the canonical JSON of a validated config: the built model, engine
    orders and band, and every other section except ``[output]``."""
    rest = {k: v for k, v in cfg.raw.items() if k not in ("model", "excitation", "output")}
    return digest(
        {
            "model": cfg.model,
            "engine_orders": [int(e) for e in cfg.engine_orders],
            "band": cfg.band,
            **rest,
        }
    )


def changed_parts(stored: dict | None, current: dict) -> list[str]:
    """Names of the parts whose digest differs (empty when ``stored`` is None)."""
    if not stored:
        return []
    old = stored.get("parts", {})
    new = current.get("parts", {})
    return [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def manifest_name(command: str) -> str:
    return f"{command}.manifest.json"


def read_manifest(out_dir, command: str) -> dict | None:
    """The manifest of ``command`` in ``out_dir`` (after recovery), or None."""
    out = Path(out_dir)
    recover(out, command)
    p = out / manifest_name(command)
    if not p.exists():
        return None
    return json.loads(p.read_text())


def verify_manifest(out_dir, command: str) -> list[str]:
    """Files of the manifest that are missing or whose SHA-256 differs (empty: consistent)."""
    man = read_manifest(out_dir, command)
    if man is None:
        return []
    bad = []
    for name, info in man["files"].items():
        p = Path(out_dir) / name
        if not p.exists() or _sha256(p) != info["sha256"]:
            bad.append(name)
    return bad


def _pid_of(stage: Path) -> int | None:
    try:
        return int(stage.name.rsplit(".", 1)[1])
    except (IndexError, ValueError):
        return None


def _apply(out: Path, journal: dict) -> None:
    """Rename the staged files into place, drop the old set's leftovers, write the
    manifest (idempotent: a rerun after a kill finishes the same commit)."""
    stage = out / journal["stage"]
    manifest = journal["manifest"]
    for name in manifest["files"]:
        src = stage / name
        if src.exists():
            os.replace(src, out / name)
    for name in journal.get("drop", []):
        try:
            (out / name).unlink()
        except FileNotFoundError:
            pass
    write_json_atomic(out / manifest_name(manifest["command"]), manifest)


def recover(out_dir, command: str) -> None:
    """Finish or undo what a killed process left of ``command``'s output set.

    A commit journal is rolled forward; staging folders and temporary files of
    processes that are no longer running are removed.
    """

    out = Path(out_dir)
    if not out.is_dir():
        return
    with file_lock(out / f".{command}.lock"):
        journal_path = out / f".{command}.commit.json"
        if journal_path.exists():
            try:
                journal = json.loads(journal_path.read_text())
            except (OSError, ValueError):
                journal = None
            if journal is not None:
                _apply(out, journal)
            journal_path.unlink()
        for stage in out.glob(f".{command}.staging.*"):
            pid = _pid_of(stage)
            if pid is None or not pid_alive(pid) or pid == os.getpid():
                shutil.rmtree(stage, ignore_errors=True)
        remove_stale_temporaries(out)


class OutputSet:
    """The files one command writes, staged and committed as a unit.

    Parameters
    ----------
    out_dir : path
    command : str
        Names the manifest, ``<command>.manifest.json``.

    Examples
    --------
    >>> s = OutputSet(out, "mc")                     # doctest: +SKIP
    >>> s.text("summary.csv", table.to_csv())        # doctest: +SKIP
    >>> fig.savefig(s.path("plot.png"))              # doctest: +SKIP
    >>> s.commit(complete=True, config_hash=h, seed=0)  # doctest: +SKIP
    """

    def __init__(self, out_dir, command: str):
        self.out = Path(out_dir)
        self.command = command
        self.out.mkdir(parents=True, exist_ok=True)
        self.stage = self.out / f".{command}.staging.{os.getpid()}"
        shutil.rmtree(self.stage, ignore_errors=True)
        self.stage.mkdir()
        self.names: list[str] = []

    def path(self, name: str) -> Path:
        """Where to write file ``name`` (in the staging folder); registers it."""
        if name not in self.names:
            self.names.append(name)
        return self.stage / name

    def text(self, name: str, text: str) -> None:
        self.path(name).write_text(text)

    def json(self, name: str, data) -> None:
        write_json_atomic(self.path(name), data)

    def discard(self) -> None:
        """Drop the staged files (nothing on disk changes)."""
        shutil.rmtree(self.stage, ignore_errors=True)

    def commit(self, *, complete: bool, config_hash: str, seed=None, **extra) -> dict:
        """Rename every staged file into place, then write the manifest last.

        Returns
        -------
        dict
            The manifest: ``command``, ``complete``, ``config_hash``, ``seed``,
            ``files`` (name -> ``sha256`` and ``bytes``), ``written`` (UTC) and ``extra``.
        """
        files = {}
        for name in self.names:
            p = self.stage / name
            if p.exists():
                with open(p, "rb") as fh:
                    os.fsync(fh.fileno())
                files[name] = {"sha256": _sha256(p), "bytes": p.stat().st_size}
        manifest = {
            "command": self.command,
            "complete": bool(complete),
            "config_hash": config_hash,
            "seed": seed,
            "files": files,
            "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            **extra,
        }
        with file_lock(self.out / f".{self.command}.lock"):
            old = self.out / manifest_name(self.command)
            drop = []
            if old.exists():
                try:
                    drop = [n for n in json.loads(old.read_text())["files"] if n not in files]
                except (OSError, ValueError, KeyError):
                    drop = []
            journal = {"stage": self.stage.name, "manifest": manifest, "drop": drop}
            journal_path = self.out / f".{self.command}.commit.json"
            write_json_atomic(journal_path, journal)
            _apply(self.out, journal)
            journal_path.unlink()
        shutil.rmtree(self.stage, ignore_errors=True)
        return manifest
