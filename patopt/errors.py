"""Error types shared by every layer."""

from __future__ import annotations

import reprlib

__all__ = ["ConfigError", "label", "show"]


def show(value, limit: int = 60) -> str:
    """A short ``repr`` of a config value for messages (long lists are cut)."""

    r = reprlib.Repr()
    r.maxlist = r.maxtuple = 6
    r.maxstring = r.maxother = limit
    r.maxlevel = 3
    return r.repr(value)


def label(name) -> str:
    """A key or section name for a one-line message (quoted if it is not plain text)."""
    text = str(name)
    return text if text.isprintable() and text.strip() == text and text else repr(text)


class ConfigError(ValueError):
    """A configuration file, value or input file is invalid; the one-line message names the key.

    The CLI prints it as one line and exits with code 2; the service answers 422.

    Either ``ConfigError(message)`` or ``ConfigError(section, key, value, allowed,
    problem=None)``, which formats ``[section] key: got VALUE; allowed: ALLOWED`` (with
    ``problem`` first when given, e.g. ``unknown key``) and keeps the parts as
    attributes ``section``, ``key`` (also ``field``), ``value`` and ``allowed``.
    """

    def __init__(self, *args, problem: str | None = None):
        self.section = self.key = self.value = self.allowed = None
        if len(args) == 4:
            section, key, value, allowed = args
            self.section, self.key, self.value, self.allowed = section, key, value, allowed
            where = f"[{label(section)}]" if section else ""
            if key:
                where = f"{where} {label(key)}" if where else label(key)
            what = f"{problem}, got {show(value)}" if problem else f"got {show(value)}"
            args = (f"{where}: {what}; allowed: {allowed}",)
        super().__init__(*args)

    @property
    def field(self):
        return self.key
