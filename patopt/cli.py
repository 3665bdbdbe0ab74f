"""The ``patopt`` command.

Errors in the input (config, CSV, arguments) end the command with exit code 2 and one
line on standard error, ``patopt: error: ...``, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__


def _abs(path):
    return None if path is None else str(Path(path).resolve())


def _job(command, args, **options):
    from .jobs import prepare

    options = {k: v for k, v in options.items() if v is not None}
    return prepare(command, args.config, options=options)


def _evaluate(args) -> int:
    job = _job("evaluate", args, deviations=_abs(args.deviations))
    result = job.execute(None)
    import pandas as pd

    model = job.config.model
    eos = result["engine_orders"]
    table = pd.DataFrame(
        [[p["amplification"][str(e)] for e in eos] for p in result["patterns"]],
        index=[p["name"] for p in result["patterns"]],
        columns=[f"AF {e}EO" for e in eos],
    )
    table["AF max"] = table.max(axis=1)
    table.index.name = "pattern"
    print(
        f"model: {type(model).__name__}, N = {model.n_blades}, loss factor = "
        f"{model.loss_factor:g}, mistuning = {model.mistuning}"
    )
    print(table.to_string(float_format=lambda v: f"{v:.4f}"))
    if args.json:
        from .io import write_json_atomic

        result = {**result, "config": str(args.config)}
        write_json_atomic(args.json, result)
        print(f"wrote {args.json}")
    return 0


def _mc(args) -> int:
    import pandas as pd

    from .mc import summary_markdown

    job = _job("mc", args, scheduler=args.scheduler)
    res = job.execute(args.output)
    print(summary_markdown(pd.DataFrame(res["summary"]), pd.DataFrame(res["reduction"])), end="")
    return 0


def _run(args) -> int:
    job = _job("run", args, workers=args.workers, n_trials=args.n_trials)
    best = job.execute(args.output)
    print(f"best {best['family']} pattern: {best['description']}")
    print(
        f"objective {best['objective']:.4f} "
        f"(out-of-sample {best['out_of_sample']['objective']:.4f}),"
        f" blade types {best['blade_types']}, nominal AF "
        + ", ".join(f"{e}EO {v:.3f}" for e, v in best["nominal_amplification"].items())
    )
    return 0


def _study(args) -> int:
    import pandas as pd

    res = _job("study", args).execute(args.output)
    table = pd.DataFrame(res["patterns"])
    with pd.option_context("display.width", 200, "display.max_columns", 50):
        print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    return 0


def _pareto(args) -> int:
    import pandas as pd

    from .pareto_run import front_table

    job = _job("pareto", args, workers=args.workers, scheduler=args.scheduler)
    res = job.execute(args.output)
    print(front_table(pd.DataFrame(res["front"])), end="")
    return 0


def _sequence(args) -> int:
    job = _job(
        "sequence",
        args,
        blades=_abs(args.blades),
        spares=_abs(args.replace),
        worst=True if args.worst else None,
    )
    res = job.execute(args.output)
    from .sequencing.job import summary_lines

    print("\n".join(summary_lines(res)))
    return 0


def _command(sub, name, *, help, description, config_help, func, output=True):
    """A subcommand with its CONFIG argument (and ``--output DIR``)."""
    cmd = sub.add_parser(name, help=help, description=description)
    cmd.add_argument("config", help=config_help)
    if output:
        cmd.add_argument(
            "--output", metavar="DIR", help="output directory (default: from [output] directory)"
        )
    cmd.set_defaults(func=func)
    return cmd


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="patopt",
        description=(
            "Design intentional (large) mistuning patterns for bladed discs: exact "
            "mistuned forced response, robust objectives and pattern search. Every "
            "subcommand reads a TOML config with [model] and [excitation] sections "
            "(see README.md, 'Config reference')."
        ),
    )
    parser.add_argument("--version", action="version", version=f"patopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    ev = _command(
        sub,
        "evaluate",
        output=False,
        func=_evaluate,
        help="amplification factors of given patterns",
        description=(
            "Evaluate one or more mistuning patterns on the config's model and engine "
            "orders: prints the amplification factor (AF) per engine order and their max, "
            "and optionally writes everything (AF, peak frequencies, blade peaks) as JSON."
        ),
        config_help="TOML config with [model] and [excitation] sections",
    )
    ev.add_argument(
        "--deviations",
        metavar="FILE.csv",
        help=(
            "patterns to evaluate: one row per pattern, N blade frequency deviations as "
            "fractions (0.02 = +2%%), optionally preceded by a name; '#' starts a comment. "
            "Default: the tuned disc"
        ),
    )
    ev.add_argument("--json", metavar="OUT", help="write the results to this JSON file")

    run = _command(
        sub,
        "run",
        func=_run,
        help="optimise a pattern family under a robust objective (optuna)",
        description=(
            "Search the [pattern] family's parameters for the lowest [objective] with an "
            "optuna study ([search]: sampler tpe|random|grid|cmaes, n_trials, timeout, seed, "
            "storage, study_name, workers). The study is stored (default: SQLite "
            "study.db in [output] directory), so rerunning continues it: n_trials is the "
            "total wanted. Writes trials.csv, best.json (deviations, blade types, objective "
            "breakdown, nominal AF per EO, out-of-sample re-score) and PNG plots."
        ),
        config_help="TOML config with [model], [excitation], [pattern], [objective], [search]",
    )
    run.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="K processes on one storage (overrides [search] workers)",
    )
    run.add_argument(
        "--n-trials",
        type=int,
        metavar="N",
        help="total finished trials wanted (overrides [search] n_trials)",
    )

    _command(
        sub,
        "study",
        func=_study,
        help="compare named patterns: nominal, perturbed, %% diff, permuted per EO",
        description=(
            "Evaluate the [study] patterns (thesis Tables 6-10 to 6-15) under the nominal AF, "
            "the worst of n perturbations of +-range and the worst of n random blade "
            "rearrangements; writes study.csv and study.md into [output] directory."
        ),
        config_help="TOML config with [model], [excitation] and [study]",
    )

    pa = _command(
        sub,
        "pareto",
        func=_pareto,
        help="multi-objective search: blade types against robust response (NSGA-II)",
        description=(
            "NSGA-II (pymoo) over a mixed space of [pareto] families, blade types k, "
            "amplitude, harmonic number and phase: minimise the robust response "
            "([objective], default worst of 100 +-0.5 %% perturbations) and the number of "
            "blade types (optionally maximise the tolerance range), under optional "
            "constraints. Writes pareto.csv, history.csv, evaluations.csv and pareto.png."
        ),
        config_help="TOML config with [model], [excitation], [pareto]",
    )
    pa.add_argument("--workers", type=int, metavar="K", help="evaluate in K local processes")

    mc = _command(
        sub,
        "mc",
        func=_mc,
        help="Monte-Carlo statistics of random mistuning over tolerance ranges",
        description=(
            "For each tolerance range of [mc] ranges and each engine order, evaluate "
            "n_samples seeded random patterns; write summary.csv/.md (max, mean, min AF per "
            "range and EO, like thesis Table 6-1), samples.csv (per-disc max, mean, min and "
            "every blade's AF), moments.csv (with confidence intervals), fits.csv (ML fits "
            "with Kolmogorov-Smirnov and chi-square verdicts), sample_size.csv, "
            "exceedance.csv and plots into [output] directory/mc."
        ),
        config_help="TOML config with [model], [excitation] and [mc]",
    )
    seq = _command(
        sub,
        "sequence",
        func=_sequence,
        help="blade-assembly sequencing: best (and worst) order of measured blades",
        description=(
            "Recommend the slot of each measured blade (--blades CSV: serial, frequency or "
            "deviation, optional moment_weight and fixed_slot) that minimises the "
            "[objective] (nominal or perturbed by [sequence] frequency_uncertainty) within "
            "the [sequence] balance_limit; --worst also finds the worst balanced order; "
            "--replace SPARES.csv proposes one- or two-blade swaps for spares on an "
            "assembled disc. Writes sequence.csv, sequence.json, sequence.md and "
            "sequence.png into [output] directory."
        ),
        config_help="TOML config with [model], [excitation], [sequence] and [objective]",
    )
    seq.add_argument("--blades", metavar="BLADES.csv", required=True, help="the measured blades")
    seq.add_argument("--worst", action="store_true", help="also find the worst balanced order")
    seq.add_argument(
        "--replace",
        metavar="SPARES.csv",
        help="spares (serial, frequency or deviation, moment_weight) for an assembled disc "
        "(every blade of --blades has a fixed_slot)",
    )
    for cmd in (pa, mc):
        cmd.add_argument(
            "--scheduler",
            metavar="ADDRESS",
            help="evaluate on a Dask cluster: 'local' or e.g. tcp://host:8786 (needs pip "
            "install 'patopt[dask]'); the same numbers as a local run",
        )
    return parser


def main(argv=None) -> int:
    """Entry point of the ``patopt`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:  # includes ConfigError: bad input, one clear line
        print(f"patopt: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("patopt: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
