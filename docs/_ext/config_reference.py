"""The config reference, generated from the code that validates a config.

Every table of ``docs/reference/config.md`` comes from here, so the page cannot drift
from what ``patopt.jobs.prepare`` accepts:

- the declarative sections (``[excitation]``, ``[search]``, ``[study]``, ``[mc]``,
  ``[pareto]``, ``[compute]``, ``[output]``): the settings dataclasses, one row per field
  with its default and the text of its :class:`~patopt.config.settings.Rule` (the same
  text an error message prints);
- ``[model]``: the registered model classes (:data:`patopt.models.registry.MODEL_TYPES`),
  their keys, value kinds, defaults and required keys;
- ``[pattern]``: the families of :data:`patopt.patterns.FAMILIES`, their parameters and
  search ranges, and the rules of :data:`patopt.config.space.PATTERN_RULES`;
- ``[objective]``: the kinds and the keys each reads;
- ``[sequence]``: the fields and defaults of its settings.

The command-line reference comes from the CLI's own parser the same way
(:func:`cli_markdown`). Use as a Sphinx extension (it writes the generated text to
``docs/reference/_generated_*.md`` when a build starts) or call
:func:`markdown` directly (``python docs/_ext/config_reference.py`` prints the page).
"""

from __future__ import annotations

import dataclasses
import inspect
import math

from patopt.config import schema as _schema
from patopt.config import settings as _settings
from patopt.config import space as _space
from patopt.jobs import COMMANDS
from patopt.jobs import mc as _mc
from patopt.jobs import pareto as _pareto
from patopt.jobs import run as _run
from patopt.jobs import sequence as _sequence
from patopt.jobs import study as _study
from patopt.models.registry import MODEL_TYPES, model_schema
from patopt.patterns import FAMILIES
from patopt.search.pareto import pareto_search


class _Symbol:
    """A bound that depends on the disc (``N``, ``N - 1``), shown by name."""

    def __init__(self, name: str):
        self.name = name

    def __sub__(self, other):
        return _Symbol(f"{self.name} - {other}")

    def __format__(self, spec):
        return self.name

    def __str__(self):
        return self.name


#: What N-dependent bounds are evaluated with: ``ctx["n_blades"]`` is the symbol N.
CONTEXT = {"n_blades": _Symbol("N")}

#: Declarative sections: (section, settings dataclass, who reads it and a note).
DECLARATIVE = (
    ("excitation", _schema.ExcitationSettings, "every command."),
    ("search", _run.SearchSettings, "`run` (the optuna study)."),
    ("study", _study.StudySettings, "`study`."),
    ("mc", _mc.McSection, "`mc`."),
    (
        "pareto",
        _pareto.ParetoSection,
        "`pareto`. The defaults are those a 26-blade disc gets (`harmonic` is [1, N/2]).",
    ),
    (
        "compute",
        _settings.ComputeSettings,
        "`mc` and `pareto` (where evaluations run); `workers` is the one process count of "
        "every command unless `[search] workers` or `[pareto] workers` is given.",
    ),
    ("output", _settings.OutputSettings, "every command (`--output` overrides it)."),
)

_KIND_TEXT = {
    "int": "integer",
    "float": "number",
    "str": "string",
    "bool": "boolean",
    "ints": "list of integers",
    "floats": "list of numbers, or a .npy/.csv file",
    "matrix": "matrix: a file (.npy, .npz, .csv, .mtx, .rua/.rsa/.hb, .full) or a list of lists",
    "table": "table",
    "model": "a model table or a TOML file name",
    "mesh": "a mesh file: gmsh .msh or another meshio format, or an ANSYS .cdb archive",
}


def _cell(text) -> str:
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _show(value) -> str:
    """A default as TOML would spell it."""
    if value is None:
        return "not set"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, float) and math.isfinite(value):
        return f"`{value:g}`"
    if isinstance(value, (list, tuple)):
        inner = ", ".join(_show(v).strip("`") for v in value)
        return f"`[{inner}]`"
    return f"`{value}`"


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return _show(f.default)
    if f.default_factory is not dataclasses.MISSING:
        return _show(f.default_factory())
    return "**required**"


def _table(header, rows) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return out


def pareto_defaults(n_blades: int = 26) -> dict:
    """What an empty ``[pareto]`` table gives: its parse, the space and the search's
    keyword defaults (these live in code, not in the settings dataclass)."""
    parsed = _pareto.parse_pareto({"pareto": {}}, n_blades)
    space = parsed.pop("space")
    values = {f.name: getattr(space, f.name) for f in dataclasses.fields(space)}
    values.update(parsed)
    for name, p in inspect.signature(pareto_search).parameters.items():
        if p.default is not inspect.Parameter.empty and p.default is not None:
            values.setdefault(name, p.default)
    return values


def declarative_rows(cls, defaults=None) -> list[tuple[str, str, str]]:
    """(key, default, allowed) for every field of a settings dataclass; ``defaults``
    fills in fields whose dataclass default is None."""
    rows = []
    for f in dataclasses.fields(cls):
        if not f.init or f.name.startswith("_"):
            continue
        rule = f.metadata.get("rule")
        allowed = rule.describe(CONTEXT) if rule is not None else "any value"
        default = _default(f)
        if f.default is None and defaults and f.name in defaults:
            default = _show(defaults[f.name])
        rows.append((f"`{f.name}`", default, allowed))
    return rows


def model_rows(name: str) -> list[tuple[str, str, str]]:
    """(key, default, kind) for every ``[model]`` key of a registered model type."""
    schema = model_schema(name)
    defaults = {f.name: f for f in dataclasses.fields(schema.cls)}
    rows = []
    for key, kind in schema.kinds.items():
        f = defaults[key]
        default = "**required**" if key in schema.required else _default(f)
        if default.startswith("`") and kind in ("matrix", "floats", "ints"):
            default = default if len(default) < 40 else "given"
        rows.append((f"`{key}`", default, _KIND_TEXT[kind]))
    return rows


def pattern_rows() -> list[tuple[str, str, str]]:
    """(family, parameters with defaults and search ranges, description) per family."""
    rows = []
    for name, cls in FAMILIES.items():
        space = getattr(cls, "SPACE", {})
        params = []
        for f in dataclasses.fields(cls):
            if not f.init or f.name.startswith("_"):
                continue
            text = f"`{f.name}` = {_default(f)}"
            if f.name in space:
                text += " " + _space_text(space[f.name])
            params.append(text)
        rows.append((f"`{name}`", "; ".join(params), getattr(cls, "DESCRIPTION", "")))
    return rows


def _space_text(p) -> str:
    """A default search range: ``[low, high]`` or ``{a, b}``."""
    if p.kind == "choice" or p.choices:
        return "{" + ", ".join(repr(c) for c in p.choices) + "}"
    return f"[{_show(p.low).strip('`')}, {_show(p.high).strip('`')}]"


def pattern_rule_rows() -> list[tuple[str, str]]:
    return [(f"`{k}`", r.describe(CONTEXT)) for k, r in _space.PATTERN_RULES.items()]


def objective_rows() -> list[tuple[str, str]]:
    return [
        (f"`{kind}`", ", ".join(f"`{k}`" for k in sorted(keys)) or "(none)")
        for kind, keys in _space._OBJ_KEYS.items()
    ]


def sequence_rows() -> list[tuple[str, str]]:
    return [(f"`{f.name}`", _default(f)) for f in dataclasses.fields(_sequence.SequenceSettings)]


def markdown() -> str:
    """The whole generated reference as MyST Markdown (headings at level 2)."""
    out: list[str] = []
    out += ["## `[model]`", ""]
    out += [
        "`type` picks the model; `file` names a TOML file holding the model table (relative "
        "to the config; the other keys override it). Types: "
        + ", ".join(f"`{t}`" for t in MODEL_TYPES)
        + ".",
        "",
    ]
    for name, cls in MODEL_TYPES.items():
        out += [f'### `type = "{name}"` ({cls.__name__})', ""]
        out += _table(("key", "default", "value"), model_rows(name))
        out += [""]
    for section, cls, users in DECLARATIVE:
        out += [f"## `[{section}]`", "", f"Read by {users}", ""]
        defaults = pareto_defaults() if cls is _pareto.ParetoSection else None
        out += _table(("key", "default", "allowed"), declarative_rows(cls, defaults))
        out += [""]
    out += ["## `[pattern]`", ""]
    out += [
        "`family` (one of the rows below), `resolution` (blade-type resolution), "
        "`[pattern.fixed]` (parameters held fixed) and `[pattern.search]` (ranges "
        "`[low, high]` or `{choices = [...]}`; default: every parameter that is not "
        'fixed, over the range shown). `family = "free"` polishes a given pattern '
        "(`start`, `bound`, `draws`, `maxiter`, `keep_types`).",
        "",
    ]
    out += _table(("family", "parameters: default [search range]", "what"), pattern_rows())
    out += ["", "What each parameter may be, whatever the family:", ""]
    out += _table(("parameter", "allowed"), pattern_rule_rows())
    out += ["", "## `[objective]`", ""]
    out += [
        '`kind` and the keys that kind reads; `coriolis = "both"` (any kind) also scores '
        "the model without Coriolis forces.",
        "",
    ]
    out += _table(("kind", "keys"), objective_rows())
    out += ["", "## `[sequence]`", "", "Read by `sequence` (all optional).", ""]
    out += _table(("key", "default"), sequence_rows())
    out += ["", "## Commands", ""]
    out += [
        "Each command reads `[model]`, `[excitation]` and `[output]` and its own sections; "
        "it ignores the others', so one config can serve several commands. Commands: "
        + ", ".join(f"`{c}`" for c in COMMANDS)
        + ".",
        "",
    ]
    return "\n".join(out)


def cli_markdown() -> str:
    """Every ``patopt`` command with its usage line and its options, from the CLI's own
    parser (:func:`patopt.cli.build_parser`), as MyST Markdown (headings at level 3)."""
    import argparse

    from patopt.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = []
    for name, command in sub.choices.items():
        usage = " ".join(command.format_usage().split())
        out += [f"### `patopt {name}`", "", "```text", usage, "```", ""]
        if command.description:
            out += [" ".join(command.description.split()).replace("%%", "%"), ""]
        rows = []
        for action in command._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            flag = ", ".join(action.option_strings) or action.dest.upper()
            if action.option_strings and action.nargs != 0:
                flag += f" {action.metavar or action.dest.upper()}"
            text = " ".join((action.help or "").split()).replace("%%", "%")
            if "%(default)" in text:
                text = text.replace("%(default)s", str(action.default))
            rows.append((f"`{flag}`", text))
        out += _table(("argument", "what"), rows) + [""]
    return "\n".join(out)


#: Where the build writes the generated pages' text (``{include}``d by reference/).
GENERATED = {
    "reference/_generated_config.md": markdown,
    "reference/_generated_cli.md": cli_markdown,
}


def _write(app):
    from pathlib import Path

    for name, make in GENERATED.items():
        path = Path(app.srcdir) / name
        text = make() + "\n"
        if not path.exists() or path.read_text() != text:  # unchanged: no rebuild
            path.write_text(text)


def setup(app):
    app.connect("builder-inited", _write)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    print(markdown())
    print(cli_markdown())
