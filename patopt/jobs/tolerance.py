"""``patopt tolerance``: the widest manufacturing tolerance keeping a pattern's worst case
under a target AF, or the ranges of random mistuning that meet it (``tolerance.json``,
``tolerance.csv``, ``tolerance.png``)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from patopt.config import ConfigError, is_number
from patopt.config.settings import Rule, check_value
from patopt.config.space import parse_objective, parse_pattern
from patopt.engine.response import forced_response
from patopt.errors import label, show
from patopt.io.resolver import resolver_for
from patopt.jobs.mc import McSection
from patopt.jobs.patterns_option import _patterns, commit_set, output_folder
from patopt.jobs.run import parse_search
from patopt.reports import tolerance as tolerance_report
from patopt.search.tolerance import pattern_tolerance, random_tolerance


def _number_option(options, key, default, ok, what):
    value = options.get(key, default)
    if value is None:
        value = default
    if not (is_number(value) and math.isfinite(value) and ok(value)):
        raise ConfigError(f"--{key.replace('_', '-')}: must be {what}, got {value!r}")
    return float(value)


def _tolerance_pattern(cfg, options, base_dir):
    """(name, deviations) of the pattern to tolerance, or None for random mistuning."""

    names, d = _patterns(cfg, options, base_dir, required=False)
    if d is not None:
        return names[0], d[0]
    section = cfg.raw.get("pattern")
    if section is None:
        return None
    space = parse_pattern(section, cfg.model.n_blades)
    if not space.search:
        pattern = space.build({})
        return pattern.describe().split(":")[0], pattern.deviations(cfg.model.n_blades)
    return _best_pattern(cfg, space, base_dir)


def _best_pattern(cfg, space, base_dir):
    """The pattern ``patopt run`` left in ``best.json``, read through the file resolver.

    On the command line: ``[output] directory``/best.json; in the service (a sandbox):
    a ``best.json`` uploaded with the job.
    """
    files = resolver_for(base_dir)
    name = "best.json" if files.root is not None else str(cfg.output_directory / "best.json")
    if files.root is None and not Path(name).exists():
        raise ConfigError(
            f"[pattern]: family {space.family!r} has searched parameters; fix them all in "
            f"[pattern.fixed], give --deviations, or run `patopt run` first to write {name}"
        )
    text = files.read_text(name, "best.json", "JSON written by patopt run")
    best = files.show(files.locate(name, "best.json"))
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        raise ConfigError(f"best.json: {best!r} is not valid JSON") from None
    if not isinstance(data, dict):
        raise ConfigError(f"best.json: {best!r} must hold a table with family and deviations")
    if data.get("family") != space.family:
        raise ConfigError(
            f"[pattern] family: {space.family!r}, but {best!r} holds a "
            f"{show(data.get('family'))} pattern"
        )
    try:
        d = np.asarray(data.get("deviations"), dtype=float)
    except (TypeError, ValueError):
        d = np.zeros(0)
    if d.shape != (cfg.model.n_blades,) or not np.all(np.isfinite(d)):
        raise ConfigError(
            f"best.json: deviations of {best!r} must be {cfg.model.n_blades} finite numbers"
        )
    return f"best {space.family} pattern of {best}", d


#: the most discs per range of random-mode tolerance
MAX_SAMPLES = 200_000


def _mc_settings(raw, seed):
    """``n_samples`` and ``seed`` of random mode from ``[mc]``: every key checked by the
    rules of ``patopt mc`` (a typo or a bad value is refused, never defaulted)."""
    table = raw.get("mc")
    if table is None:
        return 500, seed
    if not isinstance(table, dict):
        raise ConfigError("[mc]: must be a table")
    rules = {f.name: f.metadata["rule"] for f in dataclasses.fields(McSection)}
    for key, value in table.items():
        if key not in rules:
            raise ConfigError(f"[mc] {label(key)}: unknown key; allowed: {', '.join(rules)}")
        check_value("mc", key, value, rules[key])
    n_samples = table.get("n_samples", 500)
    check_value("mc", "n_samples", n_samples, Rule("int", ge=10, le=MAX_SAMPLES))
    return n_samples, table.get("seed", seed)


def _worst_settings(cfg):
    """Draws, starts, budget and seed from a worst_case [objective] (or defaults)."""

    seed = parse_search(cfg.raw.get("search")).seed  # [search] checked, never defaulted
    section = cfg.raw.get("objective")
    if isinstance(section, dict) and section.get("kind") == "worst_case":
        obj = parse_objective(section, default_seed=seed)
        return obj.n, obj.starts, obj.budget, obj.seed
    return 100, 4, 60, seed


class _Stopped(Exception):
    """Ctrl-C during random mode (raised from its progress callback at a range's end)."""


def _options(options) -> tuple[float, float, float]:
    """``(target, max_range, exceedance)`` from the options, checked."""
    if options.get("target") is None:
        raise ConfigError("--target: required (the target AF, e.g. 1.45)")
    target = _number_option(options, "target", None, lambda v: v > 0, "a number > 0 (an AF)")
    max_range = _number_option(
        options, "max_range", 0.4, lambda v: 0 < v < 1, "a fraction in (0, 1), e.g. 0.4"
    )
    allowed = _number_option(
        options, "exceedance", 0.01, lambda v: 0 < v < 1, "a probability in (0, 1)"
    )
    return target, max_range, allowed


def prepare(cfg, options, base_dir):
    target, max_range, allowed = _options(options)
    picked = _tolerance_pattern(cfg, options, base_dir)
    model, eos = cfg.model, [int(e) for e in cfg.engine_orders]
    n, starts, budget, seed = _worst_settings(cfg)
    if picked is None:
        if target < 1:
            raise ConfigError(
                f"--target: {target:g} is below 1; random mistuning's AF tends to 1 as the "
                "range goes to 0, and no range can meet it"
            )
        n_samples, mc_seed = _mc_settings(cfg.raw, seed)
    else:
        nominal = float(forced_response(model, picked[1], eos, band=cfg.band).amplification.max())
        if nominal > target:
            raise ConfigError(
                f"--target: {target:g} is below the pattern's own AF {nominal:.4f}; no "
                "tolerance can meet it"
            )

    def run(job, out_dir, progress, cancel):

        out = output_folder(job, out_dir, "tolerance")  # checked before computing
        if picked is None:
            spec = {"target": target, "allowed": allowed, "n_samples": n_samples, "seed": mc_seed}
            try:
                res, table, result = _random(cfg, spec, progress, cancel)
            except _Stopped as stop:
                saved = f"nothing (stopped at {stop}); {out} is unchanged"
                return {"mode": "random", "directory": str(out), "complete": False, "saved": saved}
            label, complete, stopped, used_seed = None, True, "", mc_seed
        else:
            spec = {"target": target, "max_range": max_range, "n": n, "starts": starts}
            spec.update(budget=budget, seed=seed)
            res, table, result = _pattern(cfg, picked, spec, progress, cancel)
            label, used_seed = picked[0], seed
            complete = not (cancel is not None and cancel.is_set())
            stopped = "interrupted during the tolerance search"

        def write(outset):
            outset.text("tolerance.csv", table.to_csv(index=False))
            tolerance_report.plot(outset.path("tolerance.png"), res, label)
            outset.json("tolerance.json", {**result, "directory": str(out), "complete": complete})
            return ["tolerance.json", "tolerance.csv", "tolerance.png"]

        saved = commit_set(
            cfg, out, "tolerance", write, complete=complete, seed=used_seed, stopped=stopped
        )
        progress(1.0, f"wrote {saved}")
        return {**result, "directory": str(out), "complete": complete, "saved": saved}

    return run


def _random(cfg, spec, progress, cancel):
    """Random mode: the ranges whose exceedance meets the target."""

    def tick(i, k):
        progress(i / k, f"range {i}/{k}")
        if cancel is not None and cancel.is_set() and i < k:
            raise _Stopped(f"range {i}/{k} of random mode")

    target, allowed, n_samples = spec["target"], spec["allowed"], spec["n_samples"]
    res = random_tolerance(
        cfg.model,
        [int(e) for e in cfg.engine_orders],
        target,
        allowed=allowed,
        n_samples=n_samples,
        seed=spec["seed"],
        band=cfg.band,
        progress=tick,
    )
    table = pd.DataFrame(
        {
            "range": res.ranges,
            "exceedance": res.exceedance,
            "max_af": res.max_af,
            "quantile_af": res.quantile_af,
            "meets": res.meets,
        }
    )
    spans = ", ".join(f"{100 * a:.3g}-{100 * b:.3g} %" for a, b in res.intervals)
    result = {
        "mode": "random",
        "target": target,
        "exceedance": allowed,
        "n_samples": n_samples,
        "intervals": [list(iv) for iv in res.intervals],
        "table": table.to_dict("records"),
        "summary": (
            f"random mistuning: ranges with P(AF > {target:g}) <= {allowed:g} "
            f"({n_samples} discs per range): {spans or 'none on the grid'}"
        ),
    }
    return res, table, result


def _pattern(cfg, picked, spec, progress, cancel):
    """Pattern mode: the widest tolerance keeping the pattern's worst case under target."""
    name, d = picked
    eos = [int(e) for e in cfg.engine_orders]
    target, max_range = spec["target"], spec["max_range"]
    res = pattern_tolerance(
        cfg.model,
        d,
        eos,
        target,
        max_range=max_range,
        n=spec["n"],
        starts=spec["starts"],
        budget=spec["budget"],
        seed=spec["seed"],
        band=cfg.band,
        progress=progress,
        cancel=cancel,
    )
    table = pd.DataFrame(
        {
            "tolerance": res.ranges,
            "sampled_worst": res.sampled,
            "searched_worst": res.searched,
            "worst": res.worst,
        }
    )
    for k, e in enumerate(eos):
        table[f"{e}EO searched"] = res.per_eo[:, k]
    if res.holds_to_max:
        summary = (
            f"{name}: the worst case stays under AF {target:g} up to the largest "
            f"tolerance searched, +-{100 * max_range:.3g} % (worst {res.worst[-1]:.4f})"
        )
    else:
        summary = (
            f"{name}: widest tolerance +-{100 * res.tolerance:.4g} % keeps the worst "
            f"case under AF {target:g} (nominal {res.nominal:.4f}; exceeded at "
            f"+-{100 * res.exceeded_at:.4g} %)"
        )
    result = {
        "mode": "pattern",
        "pattern": name,
        "deviations": d.tolist(),
        "target": target,
        "tolerance": res.tolerance,
        "holds_to_max": res.holds_to_max,
        "exceeded_at": res.exceeded_at,
        "max_range": max_range,
        "nominal": res.nominal,
        "draws": spec["n"],
        "starts": spec["starts"],
        "budget": spec["budget"],
        "seed": spec["seed"],
        "table": table.to_dict("records"),
        "summary": summary,
    }
    return res, table, result
