"""The one file resolver: every file a config or an option names is opened through it.

A :class:`FileResolver` turns a name from a config (``[model] file``, a matrix or table
file, a reduced model's ``source``, ``best.json``, a blade or spares file) into a checked
path, and reads it:

- only regular files are read (a FIFO, a device such as ``/dev/zero``, a directory or a
  symlink loop is refused before a byte is read), at most :data:`MAX_FILE_BYTES` bytes;
- in a **sandbox** (the service: one per job folder) every name must be relative and its
  resolved path (symlinks resolved) must lie inside the folder. Absolute names, ``~``,
  ``..`` escapes and links out of the folder are all refused with one message that does
  not say whether the path exists, and messages show job-relative names only;
- outside a sandbox (the CLI, a notebook) any path the user can read is accepted.

The service sets the sandbox for a job with :func:`sandbox`; code that reads files asks
:func:`resolver_for` for the resolver of a base folder, so the rule holds at every depth
without threading an argument through every layer.
"""

from __future__ import annotations

import contextvars
import errno
import os
import stat
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from patopt.errors import ConfigError

__all__ = [
    "FileResolver",
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "OUTSIDE",
    "sandbox",
    "current_sandbox",
    "resolver_for",
]

#: the largest file any config or option may name, in bytes (256 MiB)
MAX_FILE_BYTES = 256 * 1024 * 1024
#: how deep model files may name further model files (a reduced model's ``source`` chain)
MAX_DEPTH = 8
#: the one answer for a name that is absolute or leaves the job folder
OUTSIDE = (
    "not allowed: a job reads only files uploaded with it, named by a relative path inside "
    "its folder"
)

_SANDBOX: contextvars.ContextVar = contextvars.ContextVar("patopt_sandbox", default=None)


@contextmanager
def sandbox(root, max_bytes: int | None = None):
    """Within the block, every :func:`resolver_for` resolver is confined to ``root``.

    Parameters
    ----------
    root : path
        The job folder; resolved (symlinks too) once here.
    max_bytes : int, optional
        The size limit of one file in bytes (default :data:`MAX_FILE_BYTES`).
    """
    token = _SANDBOX.set((Path(os.path.realpath(root)), max_bytes or MAX_FILE_BYTES))
    try:
        yield
    finally:
        _SANDBOX.reset(token)


def current_sandbox() -> Path | None:
    """The folder the current block is confined to, or None (no sandbox)."""
    active = _SANDBOX.get()
    return None if active is None else active[0]


def resolver_for(base) -> FileResolver:
    """The resolver for names relative to ``base`` (a folder, a resolver or None = cwd).

    Inside a :func:`sandbox` block the resolver is confined to its folder.
    """
    if isinstance(base, FileResolver):
        return base
    base = Path(base) if base is not None else Path.cwd()
    active = _SANDBOX.get()
    if active is None:
        return FileResolver(base)
    root, max_bytes = active
    return FileResolver(base, root=root, max_bytes=max_bytes)


@dataclass(frozen=True)
class FileResolver:
    """Resolves and reads the files a config names.

    Attributes
    ----------
    base : pathlib.Path
        The folder relative names resolve against.
    root : pathlib.Path or None
        The sandbox folder (already resolved), or None: any readable path.
    max_bytes : int
        The size limit of one file, in bytes.
    depth : int
        How many model files deep this resolver is (see :meth:`child`).
    """

    base: Path
    root: Path | None = None
    max_bytes: int = MAX_FILE_BYTES
    depth: int = 0

    # -- names -------------------------------------------------------------------------

    def show(self, path) -> str:
        """``path`` as a message may show it: job-relative in a sandbox."""
        if self.root is None:
            return str(path)
        try:
            return Path(os.path.realpath(path)).relative_to(self.root).as_posix()
        except ValueError:
            return Path(path).name

    def _outside(self, name, where: str) -> ConfigError:
        return ConfigError(f"{where}: {_quote(name)} is {OUTSIDE}")

    def locate(self, name, where: str) -> Path:
        """The path ``name`` stands for, checked against the sandbox (not yet opened).

        Raises
        ------
        ConfigError
            Not a name, or (in a sandbox) absolute or outside the folder.
        """
        if isinstance(name, Path):
            name = str(name)
        if not isinstance(name, str) or not name or "\x00" in name:
            raise ConfigError(f"{where}: must be a file name, got {_quote(name)}")
        if self.root is None:
            p = Path(name)
            return p if p.is_absolute() else self.base / p
        if (
            os.path.isabs(name)
            or name.startswith("~")
            or "\\" in name
            or (len(name) > 1 and name[1] == ":")
        ):
            raise self._outside(name, where)
        try:
            real = Path(os.path.realpath(self.base / name, strict=False))
        except (OSError, RuntimeError):  # a symlink loop: refused like any escape
            raise self._outside(name, where) from None
        if real != self.root and self.root not in real.parents:
            raise self._outside(name, where)
        return real

    def path(self, name, where: str) -> Path:
        """The checked path of an existing regular file of at most ``max_bytes`` bytes.

        Parameters
        ----------
        name : str or pathlib.Path
            As the config or option gives it (relative to :attr:`base`).
        where : str
            The key, for messages (``[model] mass``, ``--blades``).

        Raises
        ------
        ConfigError
            Outside the sandbox, missing, not a regular file (FIFO, device, directory,
            symlink loop) or too large; the message names ``where`` and the file only.
        """
        path = self.locate(name, where)
        shown = _quote(self.show(path) if self.root is not None else str(path))
        try:
            st = os.stat(path)
        except FileNotFoundError:
            raise ConfigError(f"{where}: file {shown} does not exist") from None
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                if self.root is not None:
                    raise self._outside(name, where) from None
                raise ConfigError(f"{where}: file {shown} is a symlink loop") from None
            reason = exc.strerror or type(exc).__name__
            raise ConfigError(f"{where}: file {shown}: cannot read it: {reason}") from None
        _check_stat(st, where, shown, self.max_bytes)
        return path

    # -- reading ------------------------------------------------------------------------

    def read_bytes(self, name, where: str) -> bytes:
        """The bytes of a checked file (opened without blocking, re-checked once open)."""
        path = self.path(name, where)
        shown = _quote(self.show(path) if self.root is not None else str(path))
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            raise ConfigError(f"{where}: file {shown}: cannot read it: {reason}") from None
        try:
            _check_stat(os.fstat(fd), where, shown, self.max_bytes)  # swapped since?
            chunks, size = [], 0
            while True:
                chunk = os.read(fd, 1 << 20)
                if not chunk:
                    break
                size += len(chunk)
                if size > self.max_bytes:
                    raise ConfigError(
                        f"{where}: file {shown} is larger than the limit of {self.max_bytes} bytes"
                    )
                chunks.append(chunk)
        finally:
            os.close(fd)
        return b"".join(chunks)

    def read_text(self, name, where: str, what: str = "text") -> str:
        """The text of a checked UTF-8 file (with or without a byte-order mark).

        Parameters
        ----------
        what : str
            What the file should hold, for the message (``a TOML file``, ``CSV``).
        """
        data = self.read_bytes(name, where)
        try:
            return data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            shown = _quote(self.show(self.locate(name, where)))
            raise ConfigError(
                f"{where}: file {shown} is not UTF-8 text (byte {exc.start}); expected "
                f"{what} in UTF-8, with or without a byte-order mark"
            ) from None

    def child(self, path, where: str) -> FileResolver:
        """The resolver for names inside the file ``path`` (one level deeper).

        Raises
        ------
        ConfigError
            Deeper than :data:`MAX_DEPTH` (a model file chain that does not end).
        """
        if self.depth + 1 > MAX_DEPTH:
            raise ConfigError(
                f"{where}: model files name further model files more than {MAX_DEPTH} "
                "levels deep (a source chain that refers to itself?)"
            )
        return replace(self, base=Path(path).parent, depth=self.depth + 1)

    def detail(self, exc: BaseException) -> str:
        """Why a parser failed, fit for a message: never the file's content in a sandbox."""
        if self.root is None:
            return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"not a valid file of this kind ({type(exc).__name__})"


def _check_stat(st, where: str, shown: str, max_bytes: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        kind = (
            "a directory"
            if stat.S_ISDIR(st.st_mode)
            else "a FIFO"
            if stat.S_ISFIFO(st.st_mode)
            else "a device"
            if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
            else "not a regular file"
        )
        raise ConfigError(f"{where}: file {shown} is {kind}; allowed: a regular file")
    if st.st_size > max_bytes:
        raise ConfigError(f"{where}: file {shown} is larger than the limit of {max_bytes} bytes")


def _quote(name) -> str:
    text = str(name)
    if len(text) > 120:
        text = text[:117] + "..."
    return repr(text)
