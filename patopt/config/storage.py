"""Optuna storage URLs: built from paths with SQLAlchemy's URL API, checked up front.

A path is never pasted into a URL string: ``?`` would start a query string (two output
directories would share one database), ``%41`` would be decoded and ``{x}`` would be
taken for a template field by optuna. :func:`sqlite_url` escapes all of them.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["sqlite_url", "storage_problem"]


def sqlite_url(path) -> str:
    """The SQLite storage URL of a database file, escaped (``?``, ``%``, ``{``, ``}``).

    Parameters
    ----------
    path : str or pathlib.Path
        The database file; made absolute.

    Returns
    -------
    str
        E.g. ``sqlite:////abs/dir%3Fx/study.db``; optuna's ``str.format`` of the URL
        leaves it unchanged (no braces remain).
    """
    from sqlalchemy.engine import URL

    url = URL.create("sqlite", database=str(Path(path).resolve()))
    return url.render_as_string(hide_password=False)


def storage_problem(url: str) -> str | None:
    """None if ``url`` is a usable optuna RDB storage URL, else what is wrong with it.

    Checks, without connecting: that SQLAlchemy parses it, that its dialect and driver
    are installed, that an SQLite database names a file (not memory) whose directory
    exists, and that optuna's ``{...}`` template fields are balanced.
    """
    if not isinstance(url, str) or "://" not in url:
        return "not a URL"
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError

    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError) as exc:
        return f"not a valid URL ({exc})"
    try:
        parsed.get_dialect()
    except NoSuchModuleError:
        return f"unknown database dialect or missing driver {parsed.drivername!r}"
    except Exception as exc:  # noqa: BLE001 - a driver import failed
        return f"cannot load the driver for {parsed.drivername!r} ({type(exc).__name__})"
    try:
        url.format(SCHEMA_VERSION=0)
    except (KeyError, IndexError, ValueError):
        return "holds '{' or '}': optuna would take them for a template field (escape them)"
    if parsed.get_backend_name() == "sqlite":
        db = parsed.database
        if not db or db == ":memory:":
            return "an in-memory SQLite database is lost when the run ends; name a file"
        parent = Path(db).expanduser().resolve().parent
        if not parent.is_dir():
            return f"the directory {str(parent)!r} of the SQLite file does not exist"
    return None
