"""The ``sequence`` command: config validation, the job, and its output files.

Reads ``[sequence]`` (keys: ``nominal_frequency``, ``moment_weight_unit``,
``balance_limit``, ``disc_unbalance``, ``frequency_uncertainty``,
``moment_weight_uncertainty``, ``seed``, ``effort``, ``worst``) and ``[objective]``
(``kind = "nominal"`` or ``"perturbed"``; a perturbed objective's range is
``frequency_uncertainty``), and writes into the output directory:

- ``sequence.csv``: the build sheet ``slot, serial, deviation, moment_weight``;
- ``sequence.json``: the :class:`~patopt.sequencing.search.SequenceResult`;
- ``sequence.md``: the build sheet and the figures in Markdown;
- ``sequence.png``: a polar plot of the disc (deviation per slot; the unbalance vector
  and the limit circle).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from patopt.config import ConfigError, is_int, is_number
from patopt.config.space import parse_objective
from patopt.io.files import write_json_atomic, write_text_atomic
from patopt.jobs.contract import resolve
from patopt.reports import sequence as sequence_report
from patopt.sequencing.balance import balance_search, weight_margin
from patopt.sequencing.blades import read_blades
from patopt.sequencing.remove import check_remove, remove_blades
from patopt.sequencing.replace import check_replace, read_spares, replace
from patopt.sequencing.search import sequence

__all__ = [
    "SequenceSettings",
    "parse_sequence",
    "sequence_objective",
    "DEFAULT_OBJECTIVE",
    "UNITS",
    "write_outputs",
]

#: The sequencing objective's defaults (keys ``[objective]`` leaves out, kind perturbed):
#: the mean response over 20 draws of the measurement error generalises to fresh draws
#: (docs/guides/sequencing.md: the recommendation's rank among random balanced orders
#: moves by < 1 percentile on fresh draws; the worst of 20 moves by 16).
DEFAULT_OBJECTIVE = {"n": 20, "statistic": "mean"}

#: Moment-weight units ``[sequence] moment_weight_unit`` accepts (labels only).
UNITS = ("g*mm", "g*cm", "g*in", "oz*in")

_KEYS = (
    "nominal_frequency",
    "moment_weight_unit",
    "balance_limit",
    "disc_unbalance",
    "frequency_uncertainty",
    "moment_weight_uncertainty",
    "seed",
    "effort",
    "worst",
    "max_moves",
)


@dataclass(frozen=True)
class SequenceSettings:
    """A validated ``[sequence]`` table (see the module docstring)."""

    nominal_frequency: float | None = None
    moment_weight_unit: str = "g*mm"
    balance_limit: float | None = None
    disc_unbalance: tuple = (0.0, 0.0)
    frequency_uncertainty: float | None = None
    moment_weight_uncertainty: float = 0.0
    seed: int = 0
    effort: float = 1.0
    worst: bool = False
    max_moves: int = 4


def parse_sequence(section) -> SequenceSettings:
    """Validate ``[sequence]``; raise ConfigError naming the key, the value and what is allowed."""
    if section is None:
        section = {}
    if not isinstance(section, dict):
        raise ConfigError("[sequence]: must be a table")
    for key in section:
        if key not in _KEYS:
            raise ConfigError(f"[sequence] {key}: unknown key; allowed: {', '.join(_KEYS)}")
    s = section

    def need(key, ok, what):
        if key in s and not ok(s[key]):
            raise ConfigError(f"[sequence] {key}: must be {what}, got {s[key]!r}")

    need("nominal_frequency", lambda v: is_number(v) and v > 0, "a number > 0")
    need("moment_weight_unit", lambda v: v in UNITS, "one of " + ", ".join(f'"{u}"' for u in UNITS))
    need("balance_limit", lambda v: is_number(v) and v >= 0, "a number >= 0 (moment-weight unit)")
    need(
        "disc_unbalance",
        lambda v: (
            isinstance(v, list) and len(v) == 2 and all(is_number(x) for x in v) and v[0] >= 0
        ),
        "[magnitude >= 0, angle_deg]",
    )
    need("frequency_uncertainty", lambda v: is_number(v) and 0 <= v < 1, "a number in [0, 1)")
    need("moment_weight_uncertainty", lambda v: is_number(v) and 0 <= v < 1, "a number in [0, 1)")
    need("seed", lambda v: is_int(v, 0), "an integer >= 0")
    need("effort", lambda v: is_number(v) and v > 0, "a number > 0")
    need("worst", lambda v: isinstance(v, bool), "true or false")
    need("max_moves", lambda v: is_int(v, 0), "an integer >= 0 (blades that may move)")
    return SequenceSettings(
        nominal_frequency=s.get("nominal_frequency"),
        moment_weight_unit=s.get("moment_weight_unit", "g*mm"),
        balance_limit=None if "balance_limit" not in s else float(s["balance_limit"]),
        disc_unbalance=tuple(float(x) for x in s.get("disc_unbalance", (0.0, 0.0))),
        frequency_uncertainty=s.get("frequency_uncertainty"),
        moment_weight_uncertainty=float(s.get("moment_weight_uncertainty", 0.0)),
        seed=int(s.get("seed", 0)),
        effort=float(s.get("effort", 1.0)),
        worst=bool(s.get("worst", False)),
        max_moves=int(s.get("max_moves", 4)),
    )


def sequence_objective(section, settings: SequenceSettings):
    """The response objective from ``[objective]``: nominal, or perturbed with the range
    ``[sequence] frequency_uncertainty`` (a different ``[objective] range`` is an error);
    a perturbed objective defaults to :data:`DEFAULT_OBJECTIVE` (the mean of 20 draws)."""

    section = {"kind": "perturbed"} if section is None else section
    if not isinstance(section, dict):
        raise ConfigError("[objective]: must be a table")
    kind = section.get("kind", "perturbed")
    if kind not in ("nominal", "perturbed"):
        raise ConfigError(
            f"[objective] kind: got {kind!r}; allowed for sequencing: 'nominal', 'perturbed'"
        )
    u = settings.frequency_uncertainty
    if kind == "nominal" and u is not None:
        raise ConfigError(
            f"[sequence] frequency_uncertainty: {u!r} needs [objective] kind = 'perturbed' "
            "(a nominal objective has no perturbation range)"
        )
    section = dict(section)
    if kind == "perturbed":
        for key, value in DEFAULT_OBJECTIVE.items():
            section.setdefault(key, value)
    if kind == "perturbed" and u is not None:
        if "range" in section and section["range"] != u:
            raise ConfigError(
                f"[objective] range: {section['range']!r} differs from [sequence] "
                f"frequency_uncertainty = {u!r}; give the range in one place "
                "(frequency_uncertainty sets it)"
            )
        section["range"] = u
    return parse_objective(section, default_seed=settings.seed)


def _check_limit(blades, settings):
    """The balance limit is reachable (fast balance-only search), else ConfigError."""

    lim = settings.balance_limit
    if lim is None:
        return
    if blades.moment_weights is None:
        raise ConfigError(f"[sequence] balance_limit: {blades.source} has no moment_weight column")
    margin = weight_margin(blades.weights, settings.moment_weight_uncertainty)
    unit = settings.moment_weight_unit
    if lim - margin <= 0:
        raise ConfigError(
            f"[sequence] balance_limit: {lim:g} {unit} is unreachable: the moment-weight "
            f"uncertainty alone needs a margin of {margin:.4g} {unit}"
        )
    n = blades.n_blades
    fixed = blades.fixed_slots
    movable = np.ones(n, bool)
    movable[fixed[fixed >= 0]] = False
    base = np.full(n, -1)
    base[fixed[fixed >= 0]] = np.flatnonzero(fixed >= 0)
    base[movable] = np.flatnonzero(fixed < 0)
    mag, ang = settings.disc_unbalance
    disc = mag * np.exp(1j * np.deg2rad(ang))
    _, best = balance_search(blades.weights, base, disc, movable, restarts=8, seed=0)
    if best > lim - margin:
        raise ConfigError(
            f"[sequence] balance_limit: {lim:g} {unit} is unreachable for {blades.source}: the "
            f"best balanced order found has |U| = {best:.4g} {unit}"
            + (f" (and the weight-uncertainty margin is {margin:.4g})" if margin else "")
        )


def prepare(cfg, options, base_dir):

    settings = parse_sequence(cfg.raw.get("sequence"))
    objective = sequence_objective(cfg.raw.get("objective"), settings)
    if not options.get("blades"):
        raise ConfigError("--blades: missing (the measured blade CSV)")
    blades = read_blades(
        resolve(base_dir, options["blades"]),
        cfg.model.n_blades,
        nominal_frequency=settings.nominal_frequency,
    )
    worst = bool(options.get("worst")) or settings.worst
    spares = None
    if options.get("spares"):
        spares = read_spares(resolve(base_dir, options["spares"]), blades, settings)
        check_replace(blades, spares, settings)
    else:
        _check_limit(blades, settings)
    remove = _removed(options, spares, blades)

    def run(job, out_dir, progress, cancel):

        out = Path(out_dir) if out_dir is not None else job.config.output_directory
        common = dict(
            objective=objective,
            band=cfg.band,
            balance_limit=settings.balance_limit,
            disc_unbalance=settings.disc_unbalance,
            moment_weight_uncertainty=settings.moment_weight_uncertainty,
            seed=settings.seed,
            effort=settings.effort,
            moment_weight_unit=settings.moment_weight_unit,
            progress=progress,
            cancel=cancel,
        )
        if remove:
            result = remove_blades(
                cfg.model, blades, spares, remove, cfg.engine_orders,
                max_moves=settings.max_moves, **common,
            )  # fmt: skip
        elif spares is not None:
            result = replace(cfg.model, blades, spares, cfg.engine_orders, **common)
        else:
            result = sequence(cfg.model, blades, cfg.engine_orders, worst=worst, **common)
        data = result.to_dict()
        data["config"] = str(cfg.path) if cfg.path is not None else None
        data["blades"] = str(options["blades"])
        out.mkdir(parents=True, exist_ok=True)
        write_outputs(out, data, blades)
        write_json_atomic(out / "sequence.json", data)
        progress(1.0, f"sequence: wrote {out}")
        return data

    return run


def _removed(options, spares, blades) -> list:
    """The serials of ``--remove`` (comma-separated), checked; [] when not given."""
    text = options.get("remove")
    if not text:
        return []
    if spares is None:
        raise ConfigError("--remove: needs --replace SPARES.csv (the spares that go in)")
    remove = [s.strip() for s in str(text).split(",") if s.strip()]
    check_remove(blades, spares, remove)
    return remove


def write_outputs(out: Path, data: dict, blades) -> None:
    """sequence.csv, sequence.md and sequence.png (sequence.json is written by the job)."""

    rows = sequence_report.build_sheet(data)
    csv = ["slot,serial,deviation,moment_weight"]
    csv += [f"{j},{s},{d:.8g},{w:.8g}" for j, s, d, w, _ in rows]
    write_text_atomic(out / "sequence.csv", "\n".join(csv) + "\n")
    write_text_atomic(out / "sequence.md", sequence_report.markdown(data))
    sequence_report.plot(out / "sequence.png", data)
