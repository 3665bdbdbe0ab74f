"""Pattern search spaces and objective construction from config tables.

Pure translation of validated config tables into pattern families, search ranges and
objectives; no optimiser is imported here.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

import objectives as obj_mod

from ..config import ConfigError, is_int, is_number
from ..patterns import FAMILIES, Parameter, make_pattern

__all__ = ["PatternSpace", "parse_pattern", "parse_objective", "OBJECTIVE_KINDS"]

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


def parse_pattern(section, n_blades: int) -> PatternSpace:
    """Validate ``[pattern]``: ``family``, optional ``fixed`` and ``search`` tables.

    ``search`` maps a parameter to ``[low, high]`` (a float or int range by the family's
    definition) or to ``{choices = [...]}``; without ``search`` the family's default
    ranges are searched for every parameter that is not fixed.
    """
    if not isinstance(section, dict):
        raise ConfigError("[pattern]: missing section (needs family)")
    if section.get("family") == "free":
        from .polish import parse_free

        return parse_free(section, n_blades)
    for key in section:
        if key not in ("family", "fixed", "search", "resolution"):
            raise ConfigError(
                f"[pattern] {key}: unknown key; allowed: family, fixed, search, resolution"
            )
    if "resolution" in section and not (
        is_number(section["resolution"]) and section["resolution"] > 0
    ):
        raise ConfigError(
            f"[pattern] resolution: must be a number > 0 (a fraction), got "
            f"{section['resolution']!r}"
        )
    family = section.get("family")
    if family not in FAMILIES:
        raise ConfigError(f"[pattern] family: got {family!r}; allowed: {', '.join(FAMILIES)}, free")
    cls = FAMILIES[family]
    names = [f.name for f in fields(cls)]
    fixed = section.get("fixed", {})
    if not isinstance(fixed, dict):
        raise ConfigError("[pattern] fixed: must be a table of parameter values")
    for key in fixed:
        if key not in names:
            raise ConfigError(
                f"[pattern.fixed] {key}: not a parameter of {family!r}; allowed: {', '.join(names)}"
            )
    search_raw = section.get("search")
    if search_raw is None:
        search = {k: v for k, v in cls.SPACE.items() if k not in fixed}
        if "harmonic" in search:
            search["harmonic"] = Parameter(1, n_blades // 2, "int")
        if "first_position" in search:
            search["first_position"] = Parameter(0, n_blades - 1, "int")
    else:
        if not isinstance(search_raw, dict):
            raise ConfigError("[pattern] search: must be a table of parameter ranges")
        search = {}
        for key, value in search_raw.items():
            where = f"[pattern.search] {key}"
            if key not in names:
                raise ConfigError(
                    f"{where}: not a parameter of {family!r}; allowed: {', '.join(names)}"
                )
            if key in fixed:
                raise ConfigError(f"{where}: is also fixed; give it in one place")
            default = cls.SPACE.get(key, Parameter())
            if isinstance(value, dict):
                choices = value.get("choices")
                if set(value) != {"choices"} or not isinstance(choices, list) or not choices:
                    raise ConfigError(
                        f"{where}: must be [low, high] or {{choices = [...]}}, got {value!r}"
                    )
                search[key] = Parameter(kind="choice", choices=tuple(choices))
                continue
            if not (
                isinstance(value, list) and len(value) == 2 and all(is_number(v) for v in value)
            ):
                raise ConfigError(
                    f"{where}: must be [low, high] or {{choices = [...]}}, got {value!r}"
                )
            lo, hi = value
            if lo > hi:
                raise ConfigError(f"{where}: low must be <= high, got {value!r}")
            kind = default.kind if default.kind in ("int", "float") else "float"
            if kind == "int" and not all(isinstance(v, int) for v in value):
                raise ConfigError(
                    f"{where}: must be integers for an integer parameter, got {value!r}"
                )
            if key in ("amplitude", "high", "low", "range", "deviation") and lo < 0:
                raise ConfigError(f"{where}: must be >= 0 (a deviation range), got {value!r}")
            if key == "levels" and lo < 1:
                raise ConfigError(f"{where}: k (blade types) must be >= 1, got {value!r}")
            search[key] = Parameter(lo, hi, kind)
    if "levels" in fixed and not (isinstance(fixed["levels"], int) and fixed["levels"] >= 1):
        raise ConfigError(
            f"[pattern.fixed] levels: k (blade types) must be an integer >= 1, "
            f"got {fixed['levels']!r}"
        )
    space = PatternSpace(family, dict(fixed), search)
    # build one point now so a bad fixed value fails before any work
    probe = {k: (p.choices[0] if p.kind == "choice" else p.low) for k, p in search.items()}
    try:
        space.build(probe).deviations(n_blades)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[pattern]: {exc}") from None
    return space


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
    ``mode = "sum" | "max"``.
    """
    if section is None:
        section = {"kind": "perturbed"}
    if not isinstance(section, dict):
        raise ConfigError(f"{where}: must be a table")
    kind = section.get("kind", "perturbed")
    if kind not in OBJECTIVE_KINDS:
        raise ConfigError(f"{where} kind: got {kind!r}; allowed: {', '.join(OBJECTIVE_KINDS)}")
    allowed = _OBJ_KEYS[kind] | {"kind"} | ({"weight"} if where != "[objective]" else set())
    for key in section:
        if key not in allowed:
            raise ConfigError(
                f"{where} {key}: unknown key for kind {kind!r}; allowed: "
                f"{', '.join(sorted(allowed))}"
            )
    s = dict(section)
    checks = {
        "n": (lambda v: is_int(v, 1), "an integer >= 1"),
        "range": (lambda v: is_number(v) and 0 <= v < 1, "a number in [0, 1)"),
        "statistic": (lambda v: v in obj_mod.STATISTICS, f"one of {obj_mod.STATISTICS}"),
        "q": (lambda v: is_number(v) and 0 < v <= 1, "a number in (0, 1]"),
        "seed": (lambda v: is_int(v, 0), "an integer >= 0"),
        "aggregate": (lambda v: v in obj_mod.AGGREGATES, f"one of {obj_mod.AGGREGATES}"),
        "resolution": (lambda v: is_number(v) and v > 0, "a number > 0"),
        "base": (lambda v: v in ("perturbed", "permuted"), "'perturbed' or 'permuted'"),
        "mode": (lambda v: v in ("sum", "max"), "'sum' or 'max'"),
        "weight": (lambda v: is_number(v), "a number"),
        "starts": (lambda v: is_int(v, 1), "an integer >= 1"),
        "budget": (lambda v: is_int(v, 0), "an integer >= 0"),
    }
    for key, (ok, what) in checks.items():
        if key in s and not ok(s[key]):
            raise ConfigError(f"{where} {key}: must be {what}, got {s[key]!r}")
    seed = s.get("seed", default_seed)
    common = {k: s[k] for k in ("statistic", "q", "aggregate") if k in s}
    if kind == "nominal":
        return obj_mod.Nominal(**common)
    if kind == "perturbed":
        return obj_mod.Perturbed(
            n=s.get("n", 100), range=s.get("range", 0.005), seed=seed, **common
        )
    if kind == "permuted":
        return obj_mod.Permuted(n=s.get("n", 100), seed=seed, **common)
    if kind == "robustness":
        inner = {k: s[k] for k in ("statistic", "q") if k in s}
        if s.get("base", "perturbed") == "perturbed":
            base = obj_mod.Perturbed(
                n=s.get("n", 100), range=s.get("range", 0.005), seed=seed, **inner
            )
        else:
            base = obj_mod.Permuted(n=s.get("n", 100), seed=seed, **inner)
        return obj_mod.Robustness(base, aggregate=s.get("aggregate", "max"))
    if kind == "worst_case":
        n, starts = s.get("n", 100), s.get("starts", 4)
        if starts > n:
            raise ConfigError(f"{where} starts: must be <= n ({n}), got {starts!r}")
        return obj_mod.WorstCase(
            range=s.get("range", 0.005),
            starts=starts,
            budget=s.get("budget", 60),
            n=n,
            seed=seed,
            **common,
        )
    if kind == "blade_types":
        return obj_mod.BladeTypes(resolution=s.get("resolution", 1e-4))
    if kind == "tolerance_range":
        return obj_mod.ToleranceRange()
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
