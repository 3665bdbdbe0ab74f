"""Pattern search spaces and objective construction from config tables.

Pure translation of validated config tables into pattern families, search ranges and
objectives; no optimiser is imported here.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

import objectives as obj_mod
from patopt.config.schema import ConfigError, is_int, is_number, label
from patopt.config.settings import Rule, check_value
from patopt.engine.checks import MAX_DEVIATION
from patopt.patterns import FAMILIES, Parameter, make_pattern

__all__ = [
    "PatternSpace",
    "parse_pattern",
    "parse_objective",
    "check_pattern_params",
    "check_deviations",
    "PATTERN_RULES",
    "OBJECTIVE_KINDS",
]

OBJECTIVE_KINDS = (
    "nominal",
    "perturbed",
    "permuted",
    "robustness",
    "blade_types",
    "tolerance_range",
    "composite",
    "worst_case",
)


@dataclass(frozen=True)
class PatternSpace:
    """A family, its fixed parameters and the ranges searched.

    Attributes
    ----------
    family : str
    fixed : dict
    search : dict of str to Parameter
    """

    family: str
    fixed: dict
    search: dict

    def build(self, params: dict):
        """The pattern for one point of the space."""
        return make_pattern(self.family, **{**self.fixed, **params})

    def corners(self) -> list:
        """The searched parameters at both ends of the space (first and last choice, low
        and high bound): where a pattern's extremes are."""
        return [
            {
                k: (
                    p.choices[end * (len(p.choices) - 1)]
                    if p.kind == "choice"
                    else (p.low, p.high)[end]
                )
                for k, p in self.search.items()
            }
            for end in (0, 1)
        ]

    def grid(self, points: int = 5) -> dict:
        """Discrete values of every searched parameter, for a grid search."""
        out = {}
        for name, p in self.search.items():
            if p.kind == "choice":
                out[name] = list(p.choices)
            elif p.kind == "int":
                out[name] = list(range(int(p.low), int(p.high) + 1))
            else:
                out[name] = [float(v) for v in np.linspace(p.low, p.high, points)]
        return out


def _n(ctx):
    return ctx["n_blades"]


def _last(ctx):
    return ctx["n_blades"] - 1


def _dev_rule():
    return Rule("float", gt=-1.0, le=MAX_DEVIATION)


def _permutation(value, ctx):
    return None if sorted(value) == list(range(ctx["n_blades"])) else "not a permutation"


#: What each pattern parameter may be (by name, shared by the families); bounds that
#: depend on the disc take ``context = {"n_blades": N}``.
PATTERN_RULES = {
    "amplitude": Rule("float", ge=0.0, lt=1.0),
    "high": Rule("float", ge=0.0, lt=1.0),
    "low": Rule("float", ge=0.0, lt=1.0, optional=True),
    "harmonic": Rule("int", ge=0, le=_n),
    "phase": Rule("float"),
    "period": Rule("int", ge=1, le=_n),
    "block": Rule("list", nonempty=True, items=_dev_rule(), optional=True),
    "deviation": _dev_rule(),
    "n_damaged": Rule("int", ge=1, le=_n),
    "base": Rule("float", ge=0.0, lt=1.0),
    "seed": Rule("int", ge=0),
    "positions": Rule(
        "list", nonempty=True, unique=True, items=Rule("int", ge=0, le=_last), optional=True
    ),
    "first_position": Rule("int", ge=0, le=_last),
    "values": Rule("list", items=_dev_rule(), check=lambda v, c: _length(v, c)),
    "blades": Rule("list", items=_dev_rule(), check=lambda v, c: _length(v, c)),
    "order": Rule(
        "list",
        items=Rule("int", ge=0, le=_last),
        check=_permutation,
        optional=True,
        allowed="a permutation of the slots 0..N-1",
    ),
    "levels": Rule("int", ge=1, le=_n),
    "error": Rule(choices=("l2", "max")),
}


def _length(value, ctx):
    n = ctx["n_blades"]
    return None if len(value) == n else f"{len(value)} values, not one per blade ({n})"


def check_pattern_params(family: str, params: dict, n_blades: int, section: str, prefix=""):
    """Check every parameter value of a pattern of ``family`` against its rule.

    Raises
    ------
    ConfigError
        ``[section] prefix+key: got VALUE; allowed: ...`` for an unknown parameter or a
        value out of its range.
    """
    cls = FAMILIES[family]
    names = [f.name for f in fields(cls)]
    ctx = {"n_blades": n_blades}
    for key, value in params.items():
        if key not in names:
            raise ConfigError(
                section,
                prefix + key,
                value,
                f"parameters of {family!r}: {', '.join(names)}",
                problem="unknown parameter",
            )
        rule = PATTERN_RULES.get(key)
        if rule is not None:
            check_value(section, prefix + key, value, rule, ctx)


def check_deviations(d, section: str, what: str) -> None:
    """The deviations of a built pattern are finite and in (-1, MAX_DEVIATION]."""
    d = np.asarray(d, dtype=float)
    if d.size == 0 or not np.all(np.isfinite(d)) or d.min() <= -1 or d.max() > MAX_DEVIATION:
        lo, hi = (float(np.nanmin(d)), float(np.nanmax(d))) if d.size else (None, None)
        raise ConfigError(
            f"[{section}]: {what} gives deviations from {lo} to {hi}; allowed: finite "
            f"fractions in (-1, {MAX_DEVIATION:g}]"
        )


def parse_pattern(section, n_blades: int) -> PatternSpace:
    """Validate ``[pattern]``: ``family``, optional ``fixed`` and ``search`` tables.

    ``search`` maps a parameter to ``[low, high]`` (a float or int range by the family's
    definition) or to ``{choices = [...]}``; without ``search`` the family's default
    ranges are searched for every parameter that is not fixed. Every fixed value, both
    ends of every range and every choice must be allowed for the parameter
    (:data:`PATTERN_RULES`), and the patterns at both ends of the space must be valid
    deviations, so a bad value fails here and never inside a trial.
    """
    if section is None:
        raise ConfigError("[pattern]: missing section (needs family)")
    if not isinstance(section, dict):
        raise ConfigError("pattern", None, section, "a table with family, fixed, search")
    if section.get("family") == "free":
        return parse_free(section, n_blades)
    for key in section:
        if key not in ("family", "fixed", "search", "resolution"):
            raise ConfigError(
                "pattern",
                key,
                section[key],
                "keys family, fixed, search, resolution",
                problem="unknown key",
            )
    if "resolution" in section:
        check_value("pattern", "resolution", section["resolution"], Rule("float", gt=0.0, lt=1.0))
    family = section.get("family")
    if not isinstance(family, str) or family not in FAMILIES:
        raise ConfigError("pattern", "family", family, ", ".join(FAMILIES) + ", free")
    cls = FAMILIES[family]
    names = [f.name for f in fields(cls)]
    ctx = {"n_blades": n_blades}
    fixed = section.get("fixed", {})
    if not isinstance(fixed, dict):
        raise ConfigError("pattern", "fixed", fixed, "a table of parameter values")
    check_pattern_params(family, fixed, n_blades, "pattern.fixed")
    search_raw = section.get("search")
    if search_raw is None:
        search = _default_search(cls, fixed, n_blades)
    else:
        if not isinstance(search_raw, dict):
            raise ConfigError("pattern", "search", search_raw, "a table of parameter ranges")
        search = {
            key: _searched(family, cls, names, fixed, key, value, ctx)
            for key, value in search_raw.items()
        }
    space = PatternSpace(family, dict(fixed), search)
    _check_corners(space, family, n_blades)
    return space


def _default_search(cls, fixed, n_blades) -> dict:
    """The family's default ranges for every parameter not fixed, bounded by N."""
    search = {k: v for k, v in cls.SPACE.items() if k not in fixed}
    bounds = {
        "harmonic": (1, n_blades // 2),
        "first_position": (0, n_blades - 1),
        "period": (2, min(13, n_blades)),
        "n_damaged": (1, min(3, n_blades)),
        "levels": (1, min(8, n_blades)),
    }
    for key, (lo, hi) in bounds.items():
        if key in search:
            search[key] = Parameter(lo, hi, "int")
    return search


def _searched(family, cls, names, fixed, key, value, ctx) -> Parameter:
    """One ``[pattern.search]`` entry: ``[low, high]`` or ``{choices = [...]}``, checked."""
    where = "pattern.search"
    if key not in names:
        raise ConfigError(
            where,
            key,
            value,
            f"parameters of {family!r}: {', '.join(names)}",
            problem="unknown parameter",
        )
    if key in fixed:
        raise ConfigError(
            where, key, value, "a parameter either fixed or searched", problem="also fixed"
        )
    default = cls.SPACE.get(key, Parameter())
    rule = PATTERN_RULES.get(key, Rule("any"))
    if isinstance(value, dict):
        choices = value.get("choices")
        if set(value) != {"choices"} or not isinstance(choices, list) or not choices:
            raise ConfigError(where, key, value, "[low, high] or {choices = [v1, v2, ...]}")
        for c in choices:
            if rule.problem(c, ctx) is not None:
                raise ConfigError(
                    where,
                    key,
                    value,
                    "choices each " + rule.describe(ctx),
                    problem=f"choice {c!r} not allowed",
                )
        return Parameter(kind="choice", choices=tuple(choices))
    kind = default.kind if default.kind in ("int", "float") else "float"
    if rule.kind == "int":
        kind = "int"
    pair = Rule("pair", items=Rule(kind), allowed=None)
    if pair.problem(value, ctx) is not None:
        raise ConfigError(
            where,
            key,
            value,
            f"[low, high] with low <= high, both {rule.describe(ctx)}, or {{choices = [...]}}",
        )
    for v in value:
        if rule.problem(v, ctx) is not None:
            raise ConfigError(where, key, value, f"[low, high], both {rule.describe(ctx)}")
    lo, hi = value
    return Parameter(lo, hi, kind)


def _check_corners(space, family, n_blades) -> None:
    """Build the patterns at both corners of the space now, so a bad value fails before
    any work."""
    for probe in space.corners():
        try:
            d = space.build(probe).deviations(n_blades)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"[pattern]: {family} {probe}: {exc}") from None
        check_deviations(d, "pattern", f"{family} with {probe}")


#: Most random draws an objective may take per candidate.
MAX_DRAWS = 10**6

_OBJ_KEYS = {
    "nominal": {"aggregate"},
    "perturbed": {"n", "range", "statistic", "q", "seed", "aggregate"},
    "permuted": {"n", "statistic", "q", "seed", "aggregate"},
    "robustness": {"base", "n", "range", "statistic", "q", "seed", "aggregate"},
    "blade_types": {"resolution"},
    "tolerance_range": set(),
    "composite": {"components", "mode"},
    "worst_case": {"n", "range", "starts", "budget", "seed", "aggregate"},
}


def parse_objective(section, default_seed: int = 0, where: str = "[objective]"):
    """Build an objective from ``[objective]`` (``kind`` plus that kind's keys).

    Composite: ``components = [{kind = "perturbed", weight = 1.0, ...}, ...]`` and
    ``mode = "sum" | "max"``. ``coriolis = "both"`` (top level only) also scores the
    model without Coriolis forces (:class:`objectives.CoriolisBoth`).
    """
    if section is None:
        section = {"kind": "perturbed"}
    if not isinstance(section, dict):
        raise ConfigError(f"{where}: must be a table")
    if where == "[objective]" and "coriolis" in section:
        section = dict(section)
        both = section.pop("coriolis")
        if both not in ("both", "with"):
            raise ConfigError(f"{where} coriolis: must be 'both' or 'with', got {both!r}")
        inner = parse_objective(section, default_seed, where)
        return obj_mod.CoriolisBoth(inner) if both == "both" else inner
    kind = section.get("kind", "perturbed")
    if kind not in OBJECTIVE_KINDS:
        raise ConfigError(f"{where} kind: got {kind!r}; allowed: {', '.join(OBJECTIVE_KINDS)}")
    allowed = _OBJ_KEYS[kind] | {"kind"} | ({"weight"} if where != "[objective]" else set())
    for key in section:
        if key not in allowed:
            raise ConfigError(
                f"{where} {label(key)}: unknown key for kind {kind!r}; allowed: "
                f"{', '.join(sorted(allowed))}"
            )
    s = dict(section)
    section_name = where.strip("[]").split("]")[0]
    prefix = where[len(section_name) + 2 :].strip()
    for key, rule in _OBJECTIVE_RULES.items():
        if key in s:
            check_value(section_name, (prefix + " " + key).strip(), s[key], rule)
    if kind == "composite":
        return _composite(s, default_seed, where)
    return _single_objective(kind, s, s.get("seed", default_seed), where)


#: The rules of the ``[objective]`` keys (which kind takes which: ``_OBJ_KEYS``).
_OBJECTIVE_RULES = {
    "n": Rule("int", ge=1, le=MAX_DRAWS),
    "range": Rule("float", ge=0.0, lt=1.0),
    "statistic": Rule(choices=tuple(obj_mod.STATISTICS)),
    "q": Rule("float", gt=0.0, le=1.0),
    "seed": Rule("int", ge=0),
    "aggregate": Rule(choices=tuple(obj_mod.AGGREGATES)),
    "resolution": Rule("float", gt=0.0, lt=1.0),
    "base": Rule(choices=("perturbed", "permuted")),
    "mode": Rule(choices=("sum", "max")),
    "weight": Rule("float"),
    "starts": Rule("int", ge=1),
    "budget": Rule("int", ge=0),
}


def _single_objective(kind, s, seed, where):
    """A non-composite objective of checked keys ``s``."""
    common = {k: s[k] for k in ("statistic", "q", "aggregate") if k in s}
    n, rng = s.get("n", 100), s.get("range", 0.005)
    if kind == "nominal":
        return obj_mod.Nominal(**common)
    if kind == "perturbed":
        return obj_mod.Perturbed(n=n, range=rng, seed=seed, **common)
    if kind == "permuted":
        return obj_mod.Permuted(n=n, seed=seed, **common)
    if kind == "robustness":
        inner = {k: s[k] for k in ("statistic", "q") if k in s}
        if s.get("base", "perturbed") == "perturbed":
            base = obj_mod.Perturbed(n=n, range=rng, seed=seed, **inner)
        else:
            base = obj_mod.Permuted(n=n, seed=seed, **inner)
        return obj_mod.Robustness(base, aggregate=s.get("aggregate", "max"))
    if kind == "worst_case":
        starts = s.get("starts", 4)
        if starts > n:
            raise ConfigError(f"{where} starts: must be <= n ({n}), got {starts!r}")
        return obj_mod.WorstCase(
            range=rng, starts=starts, budget=s.get("budget", 60), n=n, seed=seed, **common
        )
    if kind == "blade_types":
        return obj_mod.BladeTypes(resolution=s.get("resolution", 1e-4))
    if kind == "tolerance_range":
        return obj_mod.ToleranceRange()
    raise AssertionError(kind)  # pragma: no cover - OBJECTIVE_KINDS is checked above


def _composite(s, default_seed, where):
    """``kind = "composite"``: weighted components of distinct kinds."""
    comps = s.get("components")
    if not isinstance(comps, list) or not comps or not all(isinstance(c, dict) for c in comps):
        raise ConfigError(
            f"{where} components: must be a list of tables [{{kind = ..., weight = ...}}, ...]"
        )
    built = []
    for i, c in enumerate(comps):
        sub = parse_objective(c, default_seed, where=f"{where} components[{i}]")
        built.append((sub, c.get("weight", 1.0)))
    names = [o.name for o, _ in built]
    if len(set(names)) != len(names):
        raise ConfigError(f"{where} components: two components of the same kind ({names})")
    return obj_mod.Composite(built, mode=s.get("mode", "sum"))


@dataclass(frozen=True)
class FreeSpace:
    """``[pattern] family = "free"``: all N deviations, polished from a start pattern.

    Attributes
    ----------
    start : Pattern
        The start (a family with every parameter given).
    bound : float
        ``|d_j| <= bound``.
    draws : int
        Perturbations of a perturbed or worst-case objective used in the smooth max.
    maxiter : int
        L-BFGS-B iterations per sharpness.
    keep_types : bool
        Keep the start's blade types (only their k values move).
    """

    start: object
    bound: float
    draws: int = 20
    maxiter: int = 40
    keep_types: bool = False
    family: str = "free"
    search: tuple = ()
    fixed: tuple = ()


def parse_free(section, n_blades: int) -> FreeSpace:
    """Validate ``[pattern] family = "free"`` (start, bound, draws, maxiter, keep_types)."""

    allowed = ("family", "start", "bound", "draws", "maxiter", "keep_types", "resolution")
    for key in section:
        if key not in allowed:
            raise ConfigError(
                f"[pattern] {key}: unknown key for family 'free'; allowed: {', '.join(allowed)}"
            )
    start = section.get("start")
    if not isinstance(start, dict) or "family" not in start:
        raise ConfigError(
            "[pattern] start: family 'free' needs the start pattern as a table, e.g. "
            'start = { family = "pseudo_linear", amplitude = 0.27, levels = 8 }'
        )
    params = {k: v for k, v in start.items() if k != "family"}
    try:
        pattern = make_pattern(start["family"], **params)
        d = pattern.deviations(n_blades)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[pattern] start: {exc}") from None
    bound = section.get("bound", float(np.abs(d).max()))
    if not (is_number(bound) and 0 < bound < 1):
        raise ConfigError(f"[pattern] bound: must be a fraction in (0, 1), got {bound!r}")
    draws = section.get("draws", 20)
    if not is_int(draws, 0):
        raise ConfigError(f"[pattern] draws: must be an integer >= 0, got {draws!r}")
    maxiter = section.get("maxiter", 40)
    if not is_int(maxiter, 1):
        raise ConfigError(f"[pattern] maxiter: must be an integer >= 1, got {maxiter!r}")
    keep = section.get("keep_types", False)
    if not isinstance(keep, bool):
        raise ConfigError(f"[pattern] keep_types: must be true or false, got {keep!r}")
    return FreeSpace(pattern, float(bound), draws, maxiter, keep)
