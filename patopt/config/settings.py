"""Declarative validation of config sections: typed settings whose checks are field metadata.

Each config section a command reads is a frozen dataclass whose fields carry a
:class:`Rule` (``setting(default, kind=..., ge=..., ...)``); :func:`parse_section`
checks the table's keys against the fields, every value against its rule, and raises
:class:`~patopt.config.ConfigError` naming the section, the key, the value and what is
allowed (the text comes from the rule)::

    [mc] n_samples: got 5; allowed: an integer >= 10

Bounds may depend on the model (``le=lambda ctx: ctx["n_blades"]``): pass
``context={"n_blades": N}``. Numbers must be finite and booleans are not numbers.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from numbers import Integral, Real

from patopt.errors import ConfigError

__all__ = [
    "Rule",
    "setting",
    "parse_section",
    "check_value",
    "OutputSettings",
    "ComputeSettings",
    "parse_output",
    "parse_compute",
]

_MISSING = dataclasses.MISSING


def _error(section, key, value, allowed, problem=None):

    return ConfigError(section, key, value, allowed, problem=problem)


@dataclass(frozen=True)
class Rule:
    """What a value may be.

    Attributes
    ----------
    kind : {"int", "float", "str", "bool", "list", "pair", "table", "any"}
        ``float`` accepts integers too; ``pair`` is ``[low, high]`` with low <= high.
    ge, gt, le, lt : number or callable(context) -> number, optional
        Bounds (of a number, of every item of a list or of both ends of a pair).
    choices : tuple, optional
        Allowed values.
    items : Rule, optional
        The rule of each list item.
    nonempty : bool
        Strings and lists must not be empty.
    unique : bool
        List items must be distinct.
    length : int, optional
        Exact list length.
    check : callable(value, context) -> str or None, optional
        A further check returning a problem text (or None when fine).
    allowed : str, optional
        Overrides the generated description.
    optional : bool
        ``None`` (the key absent) is allowed as the default.
    """

    kind: str = "any"
    ge: object = None
    gt: object = None
    le: object = None
    lt: object = None
    choices: tuple | None = None
    items: Rule | None = None
    nonempty: bool = False
    unique: bool = False
    length: int | None = None
    check: object = None
    allowed: str | None = None
    optional: bool = False

    # -- description -----------------------------------------------------------------
    def _bound(self, b, context):
        return b(context) if callable(b) else b

    def _range_text(self, context) -> str:
        lo = self._bound(self.ge, context), self._bound(self.gt, context)
        hi = self._bound(self.le, context), self._bound(self.lt, context)
        lo_v, lo_open = (lo[1], True) if lo[1] is not None else (lo[0], False)
        hi_v, hi_open = (hi[1], True) if hi[1] is not None else (hi[0], False)
        if lo_v is not None and hi_v is not None:
            lo_b, hi_b = "(" if lo_open else "[", ")" if hi_open else "]"
            return f" in {lo_b}{_num(lo_v)}, {_num(hi_v)}{hi_b}"
        if lo_v is not None:
            return f" {'>' if lo_open else '>='} {_num(lo_v)}"
        if hi_v is not None:
            return f" {'<' if hi_open else '<='} {_num(hi_v)}"
        return ""

    def describe(self, context=None) -> str:
        """The allowed values, in words."""
        if self.allowed is not None:
            return self.allowed
        context = context or {}
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        r = self._range_text(context)
        if self.kind == "int":
            return "an integer" + r
        if self.kind == "float":
            return "a finite number" + r
        if self.kind == "str":
            return "a non-empty string" if self.nonempty else "a string"
        if self.kind == "bool":
            return "true or false (a boolean, not a string or number)"
        if self.kind == "table":
            return "a table"
        if self.kind == "pair":
            what = "integers" if self.items is not None and self.items.kind == "int" else "numbers"
            return f"[low, high], two {what}{r} with low <= high"
        if self.kind == "list":
            words = ["a"]
            if self.nonempty:
                words.append("non-empty")
            words.append("list")
            if self.length is not None:
                words.append(f"of {self.length}")
            if self.unique:
                words.append("of distinct")
            text = " ".join(words)
            if self.items is not None:
                inner = self.items.describe(context)
                for art in ("an ", "a "):
                    if inner.startswith(art):
                        inner = inner[len(art) :]
                text += (" " if self.unique else " of ") + _plural(inner)
            return text
        return "any value"

    # -- checking --------------------------------------------------------------------
    def problem(self, value, context=None):
        """None if ``value`` is allowed, else a short reason (may be empty)."""
        context = context or {}
        if value is None and self.optional:
            return None
        if self.choices is not None:
            ok = any(value == c and type(value) is type(c) for c in self.choices)
            return None if ok else ""
        k = self.kind
        if k == "int":
            if isinstance(value, bool) or not isinstance(value, Integral):
                return ""
            return self._range_problem(value, context)
        if k == "float":
            if isinstance(value, bool) or not isinstance(value, Real):
                return ""
            if not math.isfinite(value):
                return "not finite"
            return self._range_problem(value, context)
        if k == "str":
            if not isinstance(value, str):
                return ""
            if self.nonempty and not value.strip():
                return "empty"
            if "\x00" in value:
                return "contains a NUL character"
        elif k == "bool":
            if not isinstance(value, bool):
                return ""
        elif k == "table":
            if not isinstance(value, dict):
                return ""
        elif k == "pair":
            if not isinstance(value, list) or len(value) != 2:
                return ""
            inner = self.items or Rule("float")
            for v in value:
                p = inner.problem(v, context)
                if p is None:
                    p = self._range_problem(v, context)
                if p is not None:
                    return p
            if value[0] > value[1]:
                return "low > high"
        elif k == "list":
            if not isinstance(value, list):
                return ""
            if self.nonempty and not value:
                return "empty"
            if self.length is not None and len(value) != self.length:
                return f"{len(value)} values"
            if self.items is not None:
                for v in value:
                    p = self.items.problem(v, context)
                    if p is not None:
                        return p or f"item {v!r}"
            if self.unique:
                seen = []
                for v in value:
                    if v in seen:
                        return f"{v!r} appears twice"
                    seen.append(v)
        if self.check is not None:
            return self.check(value, context)
        return None

    def _range_problem(self, v, context):
        b = {n: self._bound(getattr(self, n), context) for n in ("ge", "gt", "le", "lt")}
        if (
            (b["ge"] is not None and not v >= b["ge"])
            or (b["gt"] is not None and not v > b["gt"])
            or (b["le"] is not None and not v <= b["le"])
            or (b["lt"] is not None and not v < b["lt"])
        ):
            return ""
        if self.check is not None and self.kind in ("int", "float"):
            return self.check(v, context)
        return None


def _num(v) -> str:
    """A bound for a message: integers exactly (1,000,000), floats briefly (0.005)."""
    if isinstance(v, Integral):
        return f"{v:,}" if abs(v) >= 10_000 else str(v)
    return f"{v:g}"


def _plural(text: str) -> str:
    for word, plural in (
        ("integer", "integers"),
        ("number", "numbers"),
        ("string", "strings"),
        ("table", "tables"),
    ):
        if text.startswith(word) or text.startswith("finite " + word):
            return text.replace(word, plural, 1)
    return text


def setting(default=_MISSING, **rule):
    """A dataclass field with a :class:`Rule` (``default`` omitted: the key is required)."""
    r = Rule(**rule)
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: default, metadata={"rule": r})
    return dataclasses.field(default=default, metadata={"rule": r})


def check_value(section: str, key: str, value, rule: Rule, context=None):
    """Raise ConfigError if ``value`` breaks ``rule``; return the value otherwise."""
    problem = rule.problem(value, context)
    if problem is not None:
        raise _error(section, key, value, rule.describe(context), problem or None)
    return value


def parse_section(cls, table, section: str, context=None, required: str | None = None):
    """Validate a config table against the settings dataclass ``cls``.

    Parameters
    ----------
    cls : dataclass type
        Its fields (with :func:`setting` metadata) are the allowed keys.
    table : dict or None
        The section as parsed (None: absent).
    section : str
        Its name, for messages (``"mc"``, ``"pattern.fixed"``).
    context : dict, optional
        Values bounds may depend on (``n_blades``).
    required : str, optional
        The section must be present; this says what it needs.

    Returns
    -------
    An instance of ``cls``.
    """

    if table is None:
        if required is not None:
            raise ConfigError(f"[{section}]: missing section ({required})")
        table = {}
    if not isinstance(table, dict):
        raise _error(section, None, table, "a table ([" + section + "] with keys)")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_")}
    for key, value in table.items():
        if key not in fields:
            raise _error(section, key, value, "keys " + ", ".join(fields), "unknown key")
    values = {}
    for name, f in fields.items():
        rule = f.metadata.get("rule")
        if name in table:
            if rule is not None:
                check_value(section, name, table[name], rule, context)
            values[name] = table[name]
        elif f.default is _MISSING and f.default_factory is _MISSING:
            allowed = rule.describe(context) if rule is not None else "a value"
            raise ConfigError(f"[{section}] {name}: missing; allowed: {allowed}")
    return cls(**values)


# -- sections every command reads ----------------------------------------------------------


@dataclass(frozen=True)
class OutputSettings:
    """``[output]``: where results go (relative to the working directory)."""

    directory: str = setting("results", kind="str", nonempty=True, allowed="a non-empty path")


@dataclass(frozen=True)
class ComputeSettings:
    """``[compute]``: where evaluations run (``mc`` and ``pareto``)."""

    scheduler: str | None = setting(
        None,
        kind="str",
        nonempty=True,
        optional=True,
        allowed='"local" or a Dask scheduler address such as "tcp://host:8786"',
    )
    workers: int = setting(2, kind="int", ge=1)


def parse_output(raw: dict) -> OutputSettings:
    """Validate ``[output]``."""
    return parse_section(OutputSettings, raw.get("output"), "output")


def parse_compute(raw: dict) -> ComputeSettings:
    """Validate ``[compute]``."""
    return parse_section(ComputeSettings, raw.get("compute"), "compute")
