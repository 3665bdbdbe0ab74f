"""Configuration: the TOML schema, the declarative settings, their validation and storage URLs.

- :mod:`patopt.config.schema`: ``[model]``, ``[excitation]``, ``[output]``, model files
  and matrices; :func:`load_config` and :class:`Config`.
- :mod:`patopt.config.settings`: the declarative ``setting(...)`` fields every section is
  parsed from (the config reference is generated from them).
- :mod:`patopt.config.space`: ``[pattern]``, ``[objective]`` and the free-form space.
- :mod:`patopt.config.storage`: optuna storage URLs.
"""

from patopt.config.schema import (
    SECTIONS,
    Config,
    ConfigError,
    _with_model_file,
    build_model,
    is_int,
    is_number,
    label,
    load_config,
    parse_config,
    read_matrix,
    read_tuned_frequencies,
    section,
    tomllib,
)

__all__ = [
    "SECTIONS",
    "Config",
    "ConfigError",
    "build_model",
    "is_int",
    "is_number",
    "label",
    "load_config",
    "parse_config",
    "read_matrix",
    "read_tuned_frequencies",
    "section",
    "tomllib",
    "_with_model_file",
]
