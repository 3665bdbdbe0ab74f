"""``patopt mc``: Monte-Carlo statistics of random mistuning, from a config to files.

Reads ``[mc]`` and ``[compute]``, runs :func:`patopt.stats.monte_carlo`, and writes
``summary.csv``/``summary.md`` (Table 6-1 style), ``samples.csv`` (per-disc max, mean,
min and every blade's AF), ``moments.csv``, ``fits.csv``, ``sample_size.csv``,
``exceedance.csv`` and PNG plots into ``[output] directory``.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import pandas as pd

from patopt.config import ConfigError
from patopt.config.settings import ComputeSettings, Rule, parse_compute, parse_section, setting
from patopt.io.checkpoints import CheckpointStore
from patopt.io.files import write_text_atomic
from patopt.io.outputs import OutputSet, changed_parts, config_hash, fingerprint, recover
from patopt.jobs.common import check_normal_draws, check_out, guard_memory, log_lines, scheduler_of
from patopt.reports import mc as mc_report
from patopt.search.runners import SerialRunner, make_runner
from patopt.stats import DISTRIBUTIONS, exceedance, fit_all, moments, monte_carlo
from patopt.stats.montecarlo import DISTRIBUTION_KINDS, MonteCarloResult, evaluate_batch


@dataclass(frozen=True)
class McSection:
    """``[mc]`` as written in the config; each field's rule is its validation."""

    ranges: list = setting(
        kind="list",
        nonempty=True,
        unique=True,
        items=Rule("float", gt=0.0, lt=1.0),
        allowed="a non-empty list of distinct fractions in (0, 1), e.g. [0.005, 0.01, 0.4]",
    )
    n_samples: int = setting(kind="int", ge=10)
    seed: int = setting(kind="int", ge=0)
    distribution: str = setting("uniform", choices=tuple(DISTRIBUTION_KINDS))
    batch_size: int = setting(500, kind="int", ge=1)
    confidence: float = setting(0.95, kind="float", gt=0.0, lt=1.0)
    alpha: float = setting(0.01, kind="float", gt=0.0, lt=1.0)
    exceedance: list = setting(
        [1.5, 2.0],
        kind="list",
        unique=True,
        items=Rule("float", gt=0.0),
        allowed="a list of distinct AF levels > 0",
    )
    fit: bool = setting(True, kind="bool")
    distributions: list = setting(
        list(DISTRIBUTIONS),
        kind="list",
        nonempty=True,
        unique=True,
        items=Rule(choices=tuple(DISTRIBUTIONS)),
        allowed=f"a non-empty list of distinct names from {', '.join(DISTRIBUTIONS)}",
    )
    sample_sizes: list = setting(
        [1000, 6500, 13000],
        kind="list",
        items=Rule("int", ge=10),
        allowed="a list of integers >= 10",
    )
    fit_blades: bool = setting(False, kind="bool")
    # a rotating model: with Coriolis forces (as configured), without them
    # (omega_rotation = 0), or both, side by side (patopt mc writes both and their ratio)
    coriolis: str = setting("with", choices=("with", "without", "both"))


MC_KEYS = {f.name: f.metadata["rule"].describe() for f in fields(McSection)}
COMPUTE_KEYS = {f.name: f.metadata["rule"].describe() for f in fields(ComputeSettings)}


@dataclass(frozen=True)
class McSettings:
    ranges: list
    n_samples: int
    seed: int
    distribution: str = "uniform"
    batch_size: int = 500
    confidence: float = 0.95
    alpha: float = 0.01
    exceedance: tuple = (1.5, 2.0)
    fit: bool = True
    distributions: tuple = tuple(DISTRIBUTIONS)
    sample_sizes: tuple = (1000, 6500, 13000)
    fit_blades: bool = False
    coriolis: str = "with"
    scheduler: str | None = None
    workers: int = 2


def parse_mc(raw: dict) -> McSettings:
    """Validate the ``[mc]`` and ``[compute]`` sections."""
    mc = parse_section(McSection, raw.get("mc"), "mc", required="needs ranges, n_samples, seed")
    compute = parse_compute(raw)
    given = {k: v for k, v in raw["mc"].items() if k != "ranges"}
    compute_given = raw.get("compute") if isinstance(raw.get("compute"), dict) else {}
    return McSettings(
        ranges=[float(r) for r in mc.ranges],
        scheduler=compute.scheduler,
        # local processes only when asked for; a Dask cluster gets [compute] workers
        workers=compute.workers if compute.scheduler or "workers" in compute_given else 1,
        **{k: tuple(v) if isinstance(v, list) else v for k, v in given.items()},
    )


def summarise(result) -> pd.DataFrame:
    """Table 6-1: per range and EO, the extreme per-disc max and min and the mean."""
    rows = []
    for i, r in enumerate(result.ranges):
        for k, e in enumerate(result.engine_orders):
            mx, mn, me = result.disc_max[i, k], result.disc_min[i, k], result.disc_mean[i, k]
            rows.append(
                {
                    "range": r,
                    "engine_order": int(e),
                    "max": mx.max(),
                    "mean": me.mean(),
                    "min": mn.min(),
                    "mean_of_max": mx.mean(),
                    "std_of_max": mx.std(ddof=1),
                    "p99_of_max": np.quantile(mx, 0.99),
                    "mean_of_min": mn.mean(),
                }
            )
    return pd.DataFrame(rows)


def reduction(summary: pd.DataFrame) -> pd.DataFrame:
    """% reduction of the max AF from its peak range to the widest range, per EO."""
    rows = []
    for e, g in summary.groupby("engine_order"):
        g = g.sort_values("range")
        peak = g.loc[g["max"].idxmax()]
        last = g.iloc[-1]
        rows.append(
            {
                "engine_order": e,
                "peak_range": peak["range"],
                "peak_max": peak["max"],
                "widest_range": last["range"],
                "widest_max": last["max"],
                "reduction_pct": 100 * (peak["max"] - last["max"]) / peak["max"],
            }
        )
    return pd.DataFrame(rows)


def summary_markdown(summary: pd.DataFrame, red: pd.DataFrame) -> str:
    eos = sorted(summary["engine_order"].unique())
    head = "| range | " + " | ".join(f"{e}EO max | {e}EO min | {e}EO mean" for e in eos) + " |"
    sep = "|---" * (1 + 3 * len(eos)) + "|"
    lines = [head, sep]
    for r, g in summary.groupby("range"):
        g = g.set_index("engine_order")
        cells = " | ".join(
            f"{g.at[e, 'max']:.2f} | {g.at[e, 'min']:.2f} | {g.at[e, 'mean']:.2f}" for e in eos
        )
        lines.append(f"| ±{100 * r:g}% | {cells} |")
    lines.append("")
    for _, row in red.iterrows():
        lines.append(
            f"- {int(row.engine_order)}EO: max AF {row.peak_max:.2f} at ±{100 * row.peak_range:g}% "
            f"falls to {row.widest_max:.2f} at ±{100 * row.widest_range:g}%: "
            f"{row.reduction_pct:.1f}% reduction"
        )
    return "\n".join(lines) + "\n"


def _fit_rows(x, s, **keys):
    fits = fit_all(x, s.distributions, s.alpha)
    rows = [
        {
            **keys,
            "distribution": f.name,
            "rank": rank + 1,
            "best": rank == 0,
            "params": " ".join(f"{p:.6g}" for p in f.params),
            "ks_D": f.ks_statistic,
            "ks_lambda": f.ks_lambda,
            "ks_critical": f.ks_critical,
            "ks_accept": f.ks_accept,
            "chi2": f.chi2_statistic,
            "chi2_dof": f.chi2_dof,
            "chi2_critical": f.chi2_critical,
            "chi2_accept": f.chi2_accept,
            "log_likelihood": f.log_likelihood,
        }
        for rank, f in enumerate(fits)
    ]
    return rows, (fits[0] if fits else None)


def _statistics(result, s: McSettings):
    """Moments, fits, the sample-size effect and exceedance, as tables."""
    mom_rows, fit_rows, size_rows, exc_rows = [], [], [], []
    best_fits = {}
    for i, r in enumerate(result.ranges):
        for k, e in enumerate(result.engine_orders):
            samples = {
                "max": result.disc_max[i, k],
                "mean": result.disc_mean[i, k],
                "min": result.disc_min[i, k],
                "blades": result.blade_af[i, k].ravel(),
            }
            for stat, x in samples.items():
                m = moments(x, s.confidence)
                row = {"range": r, "engine_order": int(e), "statistic": stat}
                for key, v in m.items():
                    if isinstance(v, tuple):
                        row[f"{key}_low"], row[f"{key}_high"] = v
                    else:
                        row[key] = v
                mom_rows.append(row)
                if s.fit and (stat != "blades" or s.fit_blades):
                    rows, best = _fit_rows(x, s, range=r, engine_order=int(e), statistic=stat)
                    fit_rows += rows
                    best_fits[(i, k, stat)] = best
            if s.fit and i == 0:
                # Table 6-6: goodness of fit of the pooled blade AFs against sample size
                pooled = samples["blades"]
                sizes = sorted({n for n in s.sample_sizes if n < pooled.size} | {pooled.size})
                for size in sizes:
                    rows, _ = _fit_rows(
                        pooled[:size],
                        s,
                        range=r,
                        engine_order=int(e),
                        statistic="blades",
                        sample_size=size,
                    )
                    size_rows += rows
            for level in s.exceedance:
                best = best_fits.get((i, k, "max"))
                ex = exceedance(samples["max"], level, s.confidence, best)
                exc_rows.append(
                    {
                        "range": r,
                        "engine_order": int(e),
                        "level": level,
                        "empirical": ex["empirical"],
                        "ci_low": ex["ci"][0],
                        "ci_high": ex["ci"][1],
                        "fitted": ex.get("fitted"),
                        "best_fit": getattr(best, "name", None),
                    }
                )
    return (
        pd.DataFrame(mom_rows),
        pd.DataFrame(fit_rows),
        pd.DataFrame(size_rows),
        pd.DataFrame(exc_rows),
        best_fits,
    )


class _Cancelled(Exception):
    pass


def mc_fingerprint(cfg, s: McSettings) -> dict:
    """What one range's numbers depend on: model, excitation and the draws."""
    return fingerprint(
        {
            "[model]": cfg.model,
            "[excitation]": {"engine_orders": list(cfg.engine_orders), "band": cfg.band},
            "[mc] n_samples": s.n_samples,
            "[mc] seed": s.seed,
            "[mc] distribution": s.distribution,
        }
    )


def _checkpoint(store, name: str, fp: dict, new: bool) -> None:
    """Open (or start) the per-range checkpoints ``<name>.*``; another config is an error."""
    if new:
        store.clear_prefix(name + ".")
    meta = store.load_json(f"{name}.meta")
    if meta is not None:
        diff = changed_parts(meta, fp)
        if diff:
            raise ConfigError(
                f"[mc]: the unfinished run kept in {store.location} was made with a "
                f"different {', '.join(diff)}; rerun with --new to start again"
            )
    else:
        store.save_json(f"{name}.meta", fp)


def _load_range(store, name: str, shape) -> np.ndarray | None:
    data = store.load_arrays(name)
    af = None if data is None else data.get("blade_af")
    return af if af is not None and af.shape == tuple(shape) else None


def run_mc(
    cfg,
    settings: McSettings,
    out_dir: Path,
    log=None,
    cancel=None,
    new=False,
    checkpoints=None,
    checkpoint_name: str = "mc",
) -> dict:
    """Run the study and write every output; returns the tables.

    Each finished range is kept in ``checkpoints`` (a
    :class:`~patopt.io.checkpoints.CheckpointStore`, default ``out_dir/.checkpoints``) as
    ``<checkpoint_name>.range_<r>`` (NPZ), so an interrupted run (``cancel`` set, or a
    kill) loses no finished range and a rerun with the same store computes only the
    missing ones; they are removed once the set is complete. An interrupted run writes
    the tables of the finished ranges, marked ``complete: false`` in
    ``mc.manifest.json``.

    Returns
    -------
    dict
        The tables, ``plots``, ``seconds``, ``complete`` and ``saved`` (one line).
    """
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    recover(out_dir, "mc")
    model = cfg.model
    eos = list(cfg.engine_orders)
    if checkpoints is None:
        checkpoints = CheckpointStore(out_dir / ".checkpoints")
    _checkpoint(checkpoints, checkpoint_name, mc_fingerprint(cfg, settings), new)
    log(
        f"Monte Carlo: {settings.n_samples} discs x {len(settings.ranges)} ranges x "
        f"{len(eos)} EOs on {type(model).__name__} (N = {model.n_blades})"
    )
    t0 = time.perf_counter()
    done, computed = _compute_ranges(cfg, settings, checkpoints, checkpoint_name, log, cancel)
    t_mc = time.perf_counter() - t0
    finished = sorted(done)
    complete = len(finished) == len(settings.ranges)
    if not finished:
        saved = "no range finished (nothing written); rerun the same command to start again"
        empty = pd.DataFrame()
        return {
            "summary": empty,
            "reduction": empty,
            "complete": False,
            "saved": saved,
            "seconds": t_mc,
        }
    result = MonteCarloResult(
        ranges=np.array([settings.ranges[i] for i in finished]),
        engine_orders=np.asarray(eos, dtype=int),
        blade_af=np.stack([done[i] for i in finished]),
    )
    summary = summarise(result)
    red = reduction(summary)
    t1 = time.perf_counter()
    # an interrupted run writes its finished ranges quickly: no fits, no plots
    stat_settings = settings if complete else replace(settings, fit=False)
    mom, fits, sizes, exc, best = _statistics(result, stat_settings)
    t_stats = time.perf_counter() - t1
    tables = [
        ("summary.csv", summary),
        ("samples.csv", _samples_table(result)),
        ("moments.csv", mom),
    ]
    if complete:
        tables += [("fits.csv", fits), ("sample_size.csv", sizes), ("exceedance.csv", exc)]
    plots = _write_set(
        out_dir, cfg, settings, result, tables, summary_markdown(summary, red), best, complete
    )
    if complete:
        checkpoints.clear_prefix(checkpoint_name + ".")
        rate = settings.n_samples * computed * len(eos) / t_mc
        log(
            f"forced response {t_mc:.1f} s ({rate:,.0f} pattern x EO evaluations/s), "
            f"statistics {t_stats:.1f} s; wrote {out_dir}"
        )
        saved = f"all {len(finished)} ranges; wrote {out_dir}"
    else:
        saved = (
            f"{len(finished)}/{len(settings.ranges)} ranges finished (kept in "
            f"{checkpoints.location}); wrote "
            f"their summary, samples and moments to {out_dir} (mc.manifest.json: complete "
            "false); rerun the same "
            "command to compute the rest"
        )
    return {
        "complete": complete,
        "saved": saved,
        "result": result,
        "summary": summary,
        "reduction": red,
        "moments": mom,
        "fits": fits,
        "sample_size": sizes,
        "exceedance": exc,
        "plots": plots,
        "seconds": t_mc,
    }


def _compute_ranges(cfg, settings, checkpoints, checkpoint_name, log, cancel):
    """Every range's blade AFs, (n_eo, n_samples, N) each, from the checkpoint where it
    has them; stops at ``cancel``. Returns ``({range index: AFs}, ranges computed)``."""
    model, eos = cfg.model, list(cfg.engine_orders)

    def cancelled():
        return cancel is not None and cancel.is_set()

    runner = make_runner(settings.workers, settings.scheduler)

    def map_batches(batches):
        if cancelled():
            raise _Cancelled
        if not isinstance(runner, SerialRunner):  # processes or Dask: a range at a time
            return runner.map(evaluate_batch, [(model, b, eos, cfg.band) for b in batches])
        out = []
        for b in batches:  # serially: stop between batches
            if cancelled():
                raise _Cancelled
            out.append(evaluate_batch(model, b, eos, cfg.band))
        return out

    t0 = time.perf_counter()
    shape = (len(eos), settings.n_samples, model.n_blades)
    done: dict = {}
    computed = 0
    n_ranges = len(settings.ranges)
    try:
        for i, r in enumerate(settings.ranges):
            key = f"{checkpoint_name}.range_{float(r)!r}"
            af = _load_range(checkpoints, key, shape)
            if af is not None:
                log(f"  range {i + 1}/{n_ranges} taken from the checkpoint")
                done[i] = af
                continue
            if cancelled():
                break
            try:
                res = monte_carlo(
                    model,
                    [r],
                    eos,
                    settings.n_samples,
                    settings.seed,
                    settings.distribution,
                    cfg.band,
                    settings.batch_size,
                    map_batches=map_batches,
                )
            except _Cancelled:
                break
            done[i] = res.blade_af[0]
            checkpoints.save_arrays(key, range=np.float64(r), blade_af=done[i])
            computed += 1
            el = time.perf_counter() - t0
            eta = el / computed * (n_ranges - i - 1)
            log(f"  range {i + 1}/{n_ranges} done, {el:.1f} s elapsed, ETA {eta:.1f} s")
    finally:
        runner.close()
    return done, computed


def _samples_table(result) -> pd.DataFrame:
    """``samples.csv``: one row per range, engine order and disc, with every blade's AF."""
    n_r, n_e, n, nb = result.blade_af.shape
    samples = pd.DataFrame(
        {
            "range": np.repeat(result.ranges, n_e * n),
            "engine_order": np.tile(np.repeat(result.engine_orders, n), n_r),
            "disc": np.tile(np.arange(n), n_r * n_e),
            "max": result.disc_max.ravel(),
            "mean": result.disc_mean.ravel(),
            "min": result.disc_min.ravel(),
        }
    )
    blades = pd.DataFrame(result.blade_af.reshape(-1, nb), columns=[f"b_{j}" for j in range(nb)])
    return pd.concat([samples, blades], axis=1)


def _write_set(out_dir, cfg, settings, result, tables, markdown, best, complete) -> list:
    """Stage the tables, the Markdown summary and (when complete) the plots; commit the
    manifest last. Returns the plot file names."""
    outset = OutputSet(out_dir, "mc")
    try:
        for name, table in tables:
            outset.text(name, table.to_csv(index=False))
        outset.text("summary.md", markdown)
        plots = mc_report.plots(result, best, outset) if complete else []
        outset.commit(
            complete=complete,
            config_hash=config_hash(cfg),
            seed=settings.seed,
            ranges_finished=[float(r) for r in result.ranges],
            ranges_wanted=[float(r) for r in settings.ranges],
        )
    except BaseException:
        outset.discard()
        raise
    return plots


# -- the job -----------------------------------------------------------------------------


def prepare(cfg, options, base_dir):

    settings = parse_mc(cfg.raw)
    scheduler_of(cfg, options)
    for key in ("scheduler", "workers"):
        if options.get(key) is not None:
            settings = type(settings)(**{**settings.__dict__, key: options[key]})
    n_values = len(settings.ranges) * len(cfg.engine_orders) * settings.n_samples
    guard_memory(
        cfg.model,
        min(settings.batch_size, settings.n_samples),
        len(cfg.engine_orders),
        "[mc] n_samples",
        results=4 * 8 * n_values * (cfg.model.n_blades + 3),  # AFs, tables and their copies
    )
    check_normal_draws(settings, cfg.model.n_blades)
    variants = {"with": cfg}

    if settings.coriolis != "with":
        if not getattr(cfg.model, "omega_rotation", 0):
            raise ConfigError(
                "mc", "coriolis", settings.coriolis, '"with" (the model does not rotate)'
            )

        still = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, omega_rotation=0.0))
        variants = (
            {"without": still}
            if settings.coriolis == "without"
            else {"with": cfg, "without": still}
        )

    def run(job, out_dir, progress, cancel):

        out = check_out(job, out_dir, "mc")
        new = bool(options.get("new"))
        if len(variants) == 1:
            (config,) = variants.values()
            res = run_mc(
                config,
                settings,
                out,
                log=log_lines(progress),
                cancel=cancel,
                new=new,
                checkpoints=job.checkpoints,
            )
            return {
                "summary": res["summary"].to_dict("records"),
                "reduction": res["reduction"].to_dict("records"),
                "complete": res["complete"],
                "saved": res["saved"],
            }
        return _mc_both(variants, settings, out, progress, cancel, new, job.checkpoints)

    return run


def _mc_both(variants, settings, out, progress, cancel, new, checkpoints=None) -> dict:
    """``[mc] coriolis = "both"``: the study with and without Coriolis forces (same draws),
    in ``with_coriolis/`` and ``without_coriolis/``, and ``coriolis_comparison.csv``."""

    results = {}
    for name, config in variants.items():
        progress(None, f"patopt mc: {name} Coriolis forces")
        res = run_mc(
            config,
            settings,
            out / f"{name}_coriolis",
            log=log_lines(progress),
            cancel=cancel,
            new=new,
            checkpoints=checkpoints,
            checkpoint_name=f"mc.{name}_coriolis",
        )
        results[name] = res
        if not res["complete"]:
            return {"complete": False, "saved": res["saved"], "variants": list(results)}
    keys = ["range", "engine_order"]
    w = results["with"]["summary"][keys + ["max", "mean"]]
    wo = results["without"]["summary"][keys + ["max", "mean"]]
    table = w.merge(wo, on=keys, suffixes=("_with", "_without"))
    table["max_ratio"] = table["max_with"] / table["max_without"]
    write_text_atomic(out / "coriolis_comparison.csv", table.to_csv(index=False))
    progress(None, f"wrote {out / 'coriolis_comparison.csv'}")
    return {
        "comparison": table.to_dict("records"),
        "summary_with": results["with"]["summary"].to_dict("records"),
        "summary_without": results["without"]["summary"].to_dict("records"),
        "complete": True,
        "saved": f"both studies and {out / 'coriolis_comparison.csv'}",
        "summary": results["with"]["summary"].to_dict("records"),
        "reduction": results["with"]["reduction"].to_dict("records"),
    }
