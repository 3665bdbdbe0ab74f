"""Error types shared by every layer."""

from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """A configuration file, value or input file is invalid; the message names the key.

    The CLI prints it as one line and exits with code 2; the service answers 422.
    """
