"""``patopt pareto``: blade types against robust response, from a config to files.

Writes ``pareto.csv`` (one row per non-dominated design), ``history.csv`` (per
generation), ``evaluations.csv`` (every distinct design) and ``pareto.png`` into
``[output] directory``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from patopt.config import ConfigError, is_int, is_number, section
from patopt.config.settings import Rule, parse_section, setting
from patopt.config.space import parse_objective
from patopt.io.checkpoints import CheckpointStore
from patopt.io.outputs import OutputSet, changed_parts, config_hash, fingerprint, recover
from patopt.jobs.common import check_out, draws_per_candidate, guard_memory, log_lines, scheduler_of
from patopt.reports import pareto as pareto_report
from patopt.search.pareto import PARETO_FAMILIES, ParetoSpace, pareto_search, random_reference
from patopt.search.runners import make_runner

PARETO_KEYS = {
    "families": f"a non-empty list from {', '.join(PARETO_FAMILIES)}",
    "blade_types": "[k_min, k_max], integers >= 1",
    "amplitude": "[low, high] fractions in (0, 1) or {choices = [...]}",
    "harmonic": "[low, high] integers >= 1",
    "phase": "[low, high] radians",
    "n_damaged": "[low, high] integers >= 1",
    "damaged_base": "a number in [0, 1)",
    "pop_size": "an integer >= 4",
    "n_generations": "an integer >= 1",
    "seed": "an integer >= 0",
    "maximize_tolerance_range": "true or false",
    "max_nominal_af": "a number > 0",
    "min_tolerance_range": "a number >= 0",
    "hv_reference": "a list of 2 (or 3) numbers",
    "random_reference_samples": "an integer >= 1",
    "workers": "an integer >= 1",
    "chunks": "an integer >= 1",
}


def _pair(v, ints=False, low=None):
    ok = (
        isinstance(v, list)
        and len(v) == 2
        and all((is_int(x, -(10**9)) if ints else is_number(x)) for x in v)
    )
    return ok and v[0] <= v[1] and (low is None or v[0] >= low)


def _amplitude_check(v, ctx):
    unit = Rule("float", ge=0.0, lt=1.0)
    if isinstance(v, dict):
        ch = v.get("choices")
        ok = set(v) == {"choices"} and isinstance(ch, list) and ch
        return None if ok and all(unit.problem(c) is None for c in ch) else ""
    return Rule("pair", ge=0.0, lt=1.0).problem(v)


def _n(ctx):
    return ctx["n_blades"]


_INT = Rule("int")


@dataclass(frozen=True)
class ParetoSection:
    """``[pareto]`` as written; each field's rule is its validation (N-dependent bounds
    take ``context = {"n_blades": N}``)."""

    families: list = setting(
        None,
        kind="list",
        nonempty=True,
        unique=True,
        items=Rule(choices=PARETO_FAMILIES),
        optional=True,
        allowed=f"a non-empty list of distinct names from {', '.join(PARETO_FAMILIES)}",
    )
    blade_types: list = setting(None, kind="pair", items=_INT, ge=1, le=_n, optional=True)
    amplitude: object = setting(
        None,
        check=_amplitude_check,
        optional=True,
        allowed="[low, high] fractions in [0, 1) with low <= high, or {choices = [...]}",
    )
    harmonic: list = setting(None, kind="pair", items=_INT, ge=1, le=_n, optional=True)
    phase: list = setting(None, kind="pair", optional=True, allowed="[low, high] radians")
    n_damaged: list = setting(None, kind="pair", items=_INT, ge=1, le=_n, optional=True)
    damaged_base: float = setting(None, kind="float", ge=0.0, lt=1.0, optional=True)
    pop_size: int = setting(None, kind="int", ge=4, le=100_000, optional=True)
    n_generations: int = setting(None, kind="int", ge=1, le=1_000_000, optional=True)
    seed: int = setting(None, kind="int", ge=0, optional=True)
    maximize_tolerance_range: bool = setting(None, kind="bool", optional=True)
    max_nominal_af: float = setting(None, kind="float", gt=0.0, optional=True)
    min_tolerance_range: float = setting(None, kind="float", ge=0.0, optional=True)
    hv_reference: list = setting(
        None,
        kind="list",
        items=Rule("float"),
        optional=True,
        check=lambda v, c: None if len(v) in (2, 3) else "",
        allowed="a list of 2 (or 3) finite numbers, one per objective",
    )
    random_reference_samples: int = setting(None, kind="int", ge=1, le=1_000_000, optional=True)
    workers: int = setting(None, kind="int", ge=1, optional=True)
    chunks: int = setting(None, kind="int", ge=1, optional=True)


def parse_pareto(raw: dict, n_blades: int) -> dict:
    """Validate ``[pareto]``; returns keyword arguments for the search."""
    parse_section(
        ParetoSection,
        raw.get("pareto"),
        "pareto",
        {"n_blades": n_blades},
        required="needs pop_size, n_generations, seed",
    )
    sec = section(raw, "pareto", PARETO_KEYS, missing="needs pop_size, n_generations, seed")
    space_kw = _space_keywords(sec, n_blades)
    seed = sec.get("seed", 0)
    space_kw["seed"] = seed
    kw = {
        k: sec[k]
        for k in (
            "pop_size",
            "n_generations",
            "maximize_tolerance_range",
            "max_nominal_af",
            "min_tolerance_range",
            "hv_reference",
            "chunks",
        )
        if k in sec
    }
    n_obj = 3 if kw.get("maximize_tolerance_range") else 2
    if "hv_reference" in kw and len(kw["hv_reference"]) != n_obj:
        raise ConfigError(
            f"[pareto] hv_reference: needs {n_obj} values (one per objective), got "
            f"{kw['hv_reference']!r}"
        )
    return {
        "space": ParetoSpace(**space_kw),
        "seed": seed,
        **kw,
        "random_reference_samples": sec.get("random_reference_samples", 200),
        # [pareto] workers, else the [compute] workers every command reads, else 1
        "workers": sec.get("workers", _compute_workers(raw)),
    }


def _space_keywords(sec, n_blades) -> dict:
    """The :class:`ParetoSpace` keywords of a ``[pareto]`` section that
    :class:`ParetoSection` has checked (families, amplitude, the integer ranges)."""

    def bad(key):
        return ConfigError(f"[pareto] {key}: must be {PARETO_KEYS[key]}, got {sec[key]!r}")

    fams = sec.get("families", ["pseudo_harmonic", "pseudo_linear", "n_periodic"])
    space_kw = {"families": tuple(dict.fromkeys(fams))}
    amp = sec.get("amplitude", [0.005, 0.4])
    if isinstance(amp, dict):
        space_kw.update(amplitude=tuple(float(c) for c in amp["choices"]), amplitude_choices=True)
    elif _pair(amp, low=0) and amp[1] < 1:
        space_kw["amplitude"] = (float(amp[0]), float(amp[1]))
    else:
        raise bad("amplitude")
    for key, ints, low in (
        ("blade_types", True, 1),
        ("harmonic", True, 1),
        ("phase", False, None),
        ("n_damaged", True, 1),
    ):
        if key in sec:
            if not _pair(sec[key], ints, low):
                raise bad(key)
            space_kw[key] = tuple(sec[key])
    if "harmonic" not in sec:
        space_kw["harmonic"] = (1, n_blades // 2)
    if "damaged_base" in sec:
        space_kw["damaged_base"] = float(sec["damaged_base"])
    return space_kw


def _compute_workers(raw) -> int:
    compute = raw.get("compute")
    return compute.get("workers", 1) if isinstance(compute, dict) else 1


def pareto_fingerprint(cfg, objective) -> dict:
    """What a Pareto search's generations depend on (not ``n_generations``, ``workers``,
    ``chunks`` or ``random_reference_samples``: a longer run of the same search
    continues a shorter one)."""
    sec = dict(cfg.raw.get("pareto") or {})
    for k in ("n_generations", "workers", "chunks", "random_reference_samples"):
        sec.pop(k, None)
    return fingerprint(
        {
            "[model]": cfg.model,
            "[excitation]": {"engine_orders": list(cfg.engine_orders), "band": cfg.band},
            "[objective]": objective,
            "[pareto]": sec,
        }
    )


CHECKPOINT = "pareto"


def _read_checkpoint(store, fp: dict, new: bool) -> list | None:
    """The evaluation records of an unfinished run, or None; a different config is an
    error naming the parts that changed."""
    if new:
        store.clear(CHECKPOINT)
        return None
    try:
        data = store.load_json(CHECKPOINT)
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    diff = changed_parts(data.get("fingerprint"), fp)
    if diff:
        raise ConfigError(
            f"[pareto]: the unfinished run kept in {store.location} was made with a "
            f"different {', '.join(diff)}; rerun with --new to start again"
        )
    return data.get("rows") or None


def run_pareto(
    cfg,
    out_dir: Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    log=None,
    cancel=None,
    new: bool = False,
    checkpoints=None,
) -> dict:
    """Run the Pareto study of a config and write its outputs.

    After every generation the evaluations so far go to ``checkpoints`` (a
    :class:`~patopt.io.checkpoints.CheckpointStore`, default ``out_dir/.checkpoints``) as
    ``pareto`` (JSON); a rerun with the same store replays it from there (see
    :func:`patopt.pareto_search`, ``resume``) and continues from the last finished
    generation. When ``cancel`` is set, the search stops before the next generation and
    the tables of the finished generations are written (no plot, no random reference),
    marked ``complete: false`` in ``pareto.manifest.json``; the checkpoint is removed
    once the set is complete.

    Returns
    -------
    dict
        ``front``, ``history``, ``seconds``, ``complete`` and ``saved`` (one line).
    """
    log = log or (lambda m: print(m, file=sys.stderr, flush=True))
    kw = parse_pareto(cfg.raw, cfg.model.n_blades)
    objective = parse_objective(cfg.raw.get("objective"), default_seed=kw["seed"])
    compute = cfg.raw.get("compute", {})
    scheduler = scheduler or (compute.get("scheduler") if isinstance(compute, dict) else None)
    n_workers = workers or kw.pop("workers")
    kw.pop("workers", None)
    n_ref = kw.pop("random_reference_samples")
    out = Path(out_dir) if out_dir is not None else cfg.output_directory
    out.mkdir(parents=True, exist_ok=True)
    recover(out, "pareto")
    fp = pareto_fingerprint(cfg, objective)
    if checkpoints is None:
        checkpoints = CheckpointStore(out / ".checkpoints")
    resume = _read_checkpoint(checkpoints, fp, new)
    n_gen = kw.get("n_generations", 30)
    state = {"generation": 0}

    def on_generation(gen, rows):
        state["generation"] = gen
        checkpoints.save_json(CHECKPOINT, {"fingerprint": fp, "generation": gen, "rows": rows})

    runner = make_runner(n_workers, scheduler)
    log(
        f"patopt pareto: families {', '.join(kw['space'].families)}, population "
        f"{kw.get('pop_size', 40)}, {n_gen} generations, objective "
        f"{objective.name}, runner {type(runner).__name__}"
        + (f"; resuming from {len(resume)} evaluations ({checkpoints.location})" if resume else "")
    )
    try:
        res = pareto_search(
            cfg.model,
            cfg.engine_orders,
            objective=objective,
            band=cfg.band,
            runner=runner,
            cancel=cancel,
            resume=resume,
            on_generation=on_generation,
            **kw,
        )
    finally:
        runner.close()
    gen = state["generation"]
    if not len(res.front) and not res.complete:
        saved = "no generation finished (nothing written); rerun the same command to start again"
        return _result(res.front, res, False, saved)
    front = res.front.copy()
    front["random_reference"] = (
        random_reference(
            cfg.model,
            cfg.engine_orders,
            front["tolerance_range"],
            n_ref,
            kw["seed"],
            cfg.band,
            getattr(objective, "range", 0.0),
        )
        if res.complete
        else np.nan
    )
    _write_set(out, cfg, res, front, kw["seed"], gen, n_gen)
    if not res.complete:
        saved = (
            f"{gen}/{n_gen} generations finished (checkpoint in {checkpoints.location}); "
            "wrote their "
            f"pareto.csv, history.csv and evaluations.csv (pareto.manifest.json: complete "
            "false); rerun the same command to resume"
        )
        return _result(front, res, False, saved)
    checkpoints.clear(CHECKPOINT)
    n_eval = int(res.history["evaluations"].iloc[-1]) if len(res.history) else 0
    designs = len(res.evaluations)
    per_s = designs * getattr(objective, "n", 1) * len(cfg.engine_orders) / res.seconds
    log(
        f"{n_eval} evaluations ({designs} distinct designs) in {res.seconds:.1f} s: "
        f"{designs / res.seconds:.1f} designs/s, {per_s:,.0f} pattern x EO evaluations/s; "
        f"front of {len(front)}; wrote {out}"
    )
    return _result(front, res, True, f"all {gen} generations; wrote {out}")


def _result(front, res, complete: bool, saved: str) -> dict:
    return {
        "front": front,
        "history": res.history,
        "seconds": res.seconds,
        "complete": complete,
        "saved": saved,
    }


def _write_set(out, cfg, res, front, seed, gen, n_gen) -> None:
    """Stage the tables (and the plot when complete); commit the manifest last."""
    outset = OutputSet(out, "pareto")
    try:
        outset.text("pareto.csv", front.to_csv(index=False))
        outset.text("history.csv", res.history.to_csv(index=False))
        outset.text("evaluations.csv", res.evaluations.to_csv(index=False))
        if res.complete:
            pareto_report.plot(front, outset, front["random_reference"].to_numpy())
        outset.commit(
            complete=res.complete,
            config_hash=config_hash(cfg),
            seed=seed,
            generations_finished=gen,
            generations_wanted=n_gen,
        )
    except BaseException:
        outset.discard()
        raise


def front_table(front) -> str:
    """Markdown: k, robust AF, family, tolerance range, random reference."""
    lines = [
        "| k | robust AF | family | tolerance range | random mistuning at that range |",
        "|---|---|---|---|---|",
    ]
    for _, r in front.iterrows():
        lines.append(
            f"| {int(r['blade_types'])} | {r['objective']:.4f} | {r['family']} | "
            f"±{50 * r['tolerance_range']:.1f}% | {r.get('random_reference', np.nan):.3f} |"
        )
    return "\n".join(lines) + "\n"


# -- the job -----------------------------------------------------------------------------


def prepare(cfg, options, base_dir):

    kw = parse_pareto(cfg.raw, cfg.model.n_blades)
    objective = parse_objective(cfg.raw.get("objective"), default_seed=kw["seed"])
    scheduler_of(cfg, options)
    pop = kw.get("pop_size", 40)
    guard_memory(
        cfg.model, pop * draws_per_candidate(objective), len(cfg.engine_orders), "[pareto] pop_size"
    )

    def run(job, out_dir, progress, cancel):

        check_out(job, out_dir)

        res = run_pareto(
            cfg,
            out_dir=out_dir,
            workers=options.get("workers"),
            scheduler=options.get("scheduler"),
            log=log_lines(progress),
            cancel=cancel,
            new=bool(options.get("new")),
            checkpoints=job.checkpoints,
        )
        return {
            "front": res["front"].to_dict("records"),
            "complete": res["complete"],
            "saved": res["saved"],
        }

    return run
