"""The ``sequence`` command: config validation, the job, and its output files.

Reads ``[sequence]`` (keys: ``nominal_frequency``, ``moment_weight_unit``,
``balance_limit``, ``disc_unbalance``, ``frequency_uncertainty``,
``moment_weight_uncertainty``, ``seed``, ``effort``, ``worst``, ``max_moves``,
``accept_outliers``) and ``[objective]``
(``kind = "nominal"`` or ``"perturbed"``; a perturbed objective's range is
``frequency_uncertainty``), and writes into the output directory:

- ``sequence.csv``: a line stating the slot convention, then the build sheet
  ``slot, serial, deviation, moment_weight, angle_deg`` (CSV-quoted; text cells a
  spreadsheet would run as formulas get a leading ``'``);
- ``sequence.json``: the :class:`~patopt.sequencing.search.SequenceResult`, plus
  ``slot_convention`` and ``slots`` (one entry per slot, numbered from 1);
- ``sequence.md``: the build sheet and the figures in Markdown (cells escaped);
- ``sequence.png``: polar plots of the disc drawn in the slot convention (deviation and
  serial per slot; the unbalance vector with its unit and angle, and the limit circle);
- ``sequence.manifest.json``, last: the files are one output set
  (:class:`patopt.io.outputs.OutputSet`). Ctrl-C stops the search at its next safe point
  and commits the best order so far as an incomplete set, never over a complete one.

Slots are numbered 1..N: slot 1 at the reference mark at the top (12 o'clock), counted
clockwise viewed from the front of the engine (looking aft); angles (a slot's, the
unbalance's, ``disc_unbalance``'s) are in degrees clockwise from slot 1.

Unless ``[sequence] accept_outliers = true``, blade data that is most likely a unit
mix-up is refused (see :func:`patopt.sequencing.blades.check_plausible`). In the service
a blade set with moment weights needs ``[sequence] balance_limit``
(:func:`service_limit`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from patopt.config import ConfigError, is_int, is_number
from patopt.config.space import parse_objective
from patopt.io.files import check_output_directory
from patopt.io.resolver import current_sandbox, resolver_for
from patopt.jobs.patterns_option import commit_set
from patopt.reports import sequence as sequence_report
from patopt.sequencing.balance import balance_search, weight_margin
from patopt.sequencing.blades import (
    ORDERS_OF_MAGNITUDE,
    check_plausible,
    check_weights,
    read_blades,
)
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
    "service_limit",
]

#: The sequencing objective's defaults (keys ``[objective]`` leaves out, kind perturbed):
#: the mean response over 20 draws of the measurement error generalises to fresh draws
#: (docs/guides/assembly-shop.md, "The objective": on the shipped and an untuned blade
#: set the recommendation's mean rank among random balanced orders moved by at most 0.5
#: percentile on 10 fresh draw sets, the worst of 20 by 8.4 and 12.9; the mean of 50 did
#: no better on the untuned set at 2.5 times the cost). ``benchmarks/bench_sequence.py
#: --generalise`` measures it.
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
    "accept_outliers",
)


#: Largest ``[sequence] effort``: effort k spends about k times the evaluations (and the
#: time) of effort 1, which is a minute or two for 26 blades on a laptop core.
MAX_EFFORT = 100.0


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
    accept_outliers: bool = False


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
    need(
        "effort",
        lambda v: is_number(v) and 0 < v <= MAX_EFFORT,
        f"a number in (0, {MAX_EFFORT:g}]: effort k spends about k times the evaluations "
        "of effort 1",
    )
    need("worst", lambda v: isinstance(v, bool), "true or false")
    need("max_moves", lambda v: is_int(v, 0), "an integer >= 0 (blades that may move)")
    need("accept_outliers", lambda v: isinstance(v, bool), "true or false")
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
        accept_outliers=bool(s.get("accept_outliers", False)),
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


def plausible(blades, spares, settings) -> None:
    """The plausibility checks of the blade data (and of the spares against the disc),
    unless ``[sequence] accept_outliers``; ConfigError naming file, line, column and the
    likely cause (see :func:`patopt.sequencing.blades.check_plausible`)."""
    if settings.accept_outliers:
        return
    check_plausible(blades)
    mag = settings.disc_unbalance[0]
    check_weights(blades, settings.balance_limit, mag, settings.moment_weight_unit)
    if spares is not None:
        check_plausible(spares, reference=blades)


def service_limit(blades, settings) -> None:
    """In the service (a job in its file sandbox), a blade set with moment weights needs
    ``[sequence] balance_limit``: ConfigError (422) naming the key otherwise.

    The page offers only configs with a limit (``GET /api/v1/configs?command=sequence``);
    the API refuses the same jobs, so a fitter is never handed a sheet whose residual
    unbalance nobody bounded (issue 19: ``|U|`` = 2,397 g*mm where 0.15 was reachable). A
    blade set without moment weights has nothing to balance and is accepted (the result
    says "balance limit: none"). The CLI keeps accepting a run without a limit.
    """
    if settings.balance_limit is not None or blades.moment_weights is None:
        return
    raise ConfigError(
        f"[sequence] balance_limit: missing; {blades.source} has a moment_weight column, and "
        "a sequence job on the server needs a limit on the residual unbalance (a number > 0 "
        f"in {settings.moment_weight_unit}); the page offers only configs that set one"
    )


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
        far = lim > 0 and best > ORDERS_OF_MAGNITUDE * lim
        raise ConfigError(
            f"[sequence] balance_limit: {lim:g} {unit} is unreachable for {blades.source}: the "
            f"best balanced order found has |U| = {best:.4g} {unit}"
            + (f" (and the weight-uncertainty margin is {margin:.4g})" if margin else "")
            + (
                f", more than {ORDERS_OF_MAGNITUDE:g} times the limit: the moment weights "
                "and the limit are likely in different units (g*mm weights against a kg*m "
                "limit?)"
                if far
                else ""
            )
        )


def prepare(cfg, options, base_dir):

    settings = parse_sequence(cfg.raw.get("sequence"))
    objective = sequence_objective(cfg.raw.get("objective"), settings)
    if not options.get("blades"):
        raise ConfigError("--blades: missing (the measured blade CSV)")
    blades = read_blades(
        options["blades"],
        cfg.model.n_blades,
        nominal_frequency=settings.nominal_frequency,
        base=base_dir,
        where="--blades",
    )
    worst = bool(options.get("worst")) or settings.worst
    spares = None
    if options.get("spares"):
        spares = read_spares(options["spares"], blades, settings, base=base_dir, where="--replace")
    plausible(blades, spares, settings)
    if current_sandbox() is not None:
        service_limit(blades, settings)
    if spares is not None:
        check_replace(blades, spares, settings)
    else:
        _check_limit(blades, settings)
    remove = _removed(options, spares, blades)

    def run(job, out_dir, progress, cancel):

        out = _out_folder(job, out_dir)  # checked before the search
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
        data = sheet_data(result, cfg, options)
        complete = bool(data.get("complete", True))
        saved = commit_set(
            cfg,
            out,
            "sequence",
            lambda outset: write_outputs(outset, data),
            complete=complete,
            seed=settings.seed,
            stopped="the search was interrupted; the order is the best balanced one so far",
        )
        data["saved"] = saved
        progress(1.0, f"sequence: saved {saved}")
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


def _out_folder(job, out_dir) -> Path:
    """The output folder, checked writable before any computing."""
    if out_dir is not None:
        return check_output_directory(Path(out_dir), "--output")
    return check_output_directory(job.config.output_directory, "[output] directory")


def _shown(path) -> str | None:
    """A file name as results may show it (job-relative in the service)."""
    if path is None:
        return None
    return resolver_for(None).show(path) if current_sandbox() is not None else str(path)


def sheet_data(result, cfg, options) -> dict:
    """``sequence.json``: the result, the slot convention and ``slots`` (from 1)."""
    data = result.to_dict()
    data["config"] = _shown(cfg.path)
    data["blades"] = _shown(options["blades"])
    data["slot_convention"] = dict(sequence_report.SLOT_CONVENTION)
    data["slots"] = sequence_report.slots(data)
    return data


def write_outputs(outset, data: dict) -> list:
    """sequence.csv, sequence.json, sequence.md and sequence.png into the output set.

    Parameters
    ----------
    outset : patopt.io.outputs.OutputSet
    data : dict
        :func:`sheet_data`.

    Returns
    -------
    list of str
        The names written.
    """
    outset.text("sequence.csv", sequence_report.csv_text(data))
    outset.json("sequence.json", data)
    outset.text("sequence.md", sequence_report.markdown(data))
    sequence_report.plot(outset.path("sequence.png"), data)
    return ["sequence.csv", "sequence.json", "sequence.md", "sequence.png"]
