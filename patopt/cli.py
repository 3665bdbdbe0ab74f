"""The ``patopt`` command.

Errors in the input (config, CSV, arguments) end the command with exit code 2 and one
line on standard error, ``patopt: error: ...``, never a traceback.

The parser is built from the job table (:data:`patopt.jobs.COMMANDS` names the same
commands). This module and the package root are the two places that import the layers
below on first use, inside the command functions: ``patopt --help`` must not load numpy,
scipy and numba (``import patopt.jobs`` alone takes about 0.7 s).
"""

from __future__ import annotations

import argparse
import os
import sys

from patopt import __version__


def _abs(path):
    # absolute, not resolved: a symlink loop is the file resolver's to report
    return None if path is None else os.path.abspath(path)


#: The cancel event main() passes to every job (set by its SIGINT handler).
_CANCEL = {"event": None}


def _job(command, args, **options):
    from patopt.io.interrupt import Interrupted
    from patopt.jobs import prepare

    if getattr(args, "new", False):
        options["new"] = True
    options = {k: v for k, v in options.items() if v is not None}
    job = prepare(command, args.config, options=options)
    if getattr(args, "output", None) is not None:
        from patopt.io.files import check_output_directory

        check_output_directory(args.output, "--output")
    execute = job.execute

    def execute_cancellable(out_dir=None, **kw):
        kw.setdefault("cancel", _CANCEL["event"])
        result = execute(out_dir, **kw)
        if result.get("complete") is False:  # stopped by Ctrl-C: say what was saved
            raise Interrupted(result.get("saved", "nothing"), result)
        return result

    job.execute = execute_cancellable
    return job


def _evaluate(args) -> int:
    job = _job("evaluate", args, deviations=_abs(args.deviations))
    if args.json:
        from patopt.io.files import check_output_file

        check_output_file(args.json, "--json")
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
        from patopt.io.files import write_json_atomic

        result = {**result, "config": str(args.config)}
        write_json_atomic(args.json, result)
        print(f"wrote {args.json}")
    return 0


def _mc(args) -> int:
    import pandas as pd

    from patopt.jobs.mc import summary_markdown

    job = _job("mc", args, scheduler=args.scheduler, workers=args.workers)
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

    from patopt.jobs.pareto import front_table

    job = _job("pareto", args, workers=args.workers, scheduler=args.scheduler)
    res = job.execute(args.output)
    print(front_table(pd.DataFrame(res["front"])), end="")
    return 0


def _campbell(args) -> int:
    job = _job(
        "campbell", args, min_speed=args.min_speed, max_speed=args.max_speed, n_speeds=args.n_speeds
    )
    res = job.execute(args.output)
    print(f"tuned family at omega_rotation = {res['omega_rotation']:g} rad/s (rotating frame)")
    print("ND  backward   forward   split %")
    for r in res["at_model_speed"]:
        b, f, s = r["backward"], r["forward"], r["split_percent"]
        print(f"{r['nodal_diameter']:2d}  {b:9.3f}  {f:9.3f}  {s:7.3f}")
    excited = [c for c in res["crossings"] if c["excited"]]
    print(f"{len(res['crossings'])} crossings ({len(excited)} excited) in crossings.csv")
    for c in excited:
        print(
            f"  {c['engine_order']}EO x {c['nodal_diameter']}ND family {c['family']} "
            f"{c['branch']}: {c['speed']:.3f} rad/s, {c['frequency']:.3f} rad/s"
        )
    return 0


def _sensitivity(args) -> int:
    import numpy as np

    res = _job("sensitivity", args, deviations=_abs(args.deviations)).execute(args.output)
    for p in res["patterns"]:
        for e, r in p["per_eo"].items():
            g = np.asarray(r["gradient"])
            tie = " (tied peak)" if r["tied"] else ""
            print(
                f"{p['name']} {e}EO: AF {r['amplification']:.4f} at slot {r['peak_blade']}{tie};"
                f" dAF/dd max {g.max():+.2f}, min {g.min():+.2f} (per unit deviation)"
            )
    print(f"wrote {res['directory']}")
    return 0


def _tolerance(args) -> int:
    res = _job(
        "tolerance",
        args,
        target=args.target,
        deviations=_abs(args.deviations),
        max_range=args.max_range,
        exceedance=args.exceedance,
    ).execute(args.output)
    print(res["summary"])
    return 0


def _serve(args) -> int:
    from patopt.service import serve

    return serve(
        host=args.host,
        port=args.port,
        data=args.data,
        database=args.database,
        workers=args.workers,
        scheduler=args.scheduler,
        token_file=args.token_file,
        max_request_bytes=args.max_request_mb * 1_000_000,
        configs=args.configs,
        allowed_hosts=args.allowed_host,
    )


def _add_serve(sub):
    sv = sub.add_parser(
        "serve",
        help="the optimisation service: REST API, job queue and web page",
        description=(
            "Serve the REST API under /api/v1 (OpenAPI at /docs) and the web page at /: jobs "
            "(any command with its config and files) are validated like the CLI, queued, run "
            "by K worker processes and kept with their progress, result and files. Needs "
            "pip install 'patopt[serve]'."
        ),
    )
    sv.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    sv.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    sv.add_argument(
        "--data", default="patopt-data", metavar="DIR", help="job files and the SQLite database"
    )
    sv.add_argument(
        "--database",
        metavar="URL",
        help="a SQLAlchemy URL, e.g. postgresql://user:pw@host/db (default: SQLite in --data)",
    )
    sv.add_argument("--workers", type=int, default=2, metavar="K", help="worker processes")
    sv.add_argument(
        "--scheduler", metavar="ADDRESS", help="run jobs' evaluations on this Dask scheduler"
    )
    sv.add_argument(
        "--token-file", metavar="F", help="require 'Authorization: Bearer <token in F>'"
    )
    sv.add_argument(
        "--max-request-mb", type=int, default=20, metavar="MB", help="request size limit"
    )
    sv.add_argument("--configs", metavar="DIR", help="example configs offered by the web page")
    sv.add_argument(
        "--allowed-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a further host name clients may use in the Host header (repeatable; the bind "
        "address and localhost are always allowed): the guard against DNS rebinding",
    )
    sv.set_defaults(func=_serve)


def _sequence(args) -> int:
    job = _job(
        "sequence",
        args,
        blades=_abs(args.blades),
        spares=_abs(args.replace),
        remove=args.remove,
        worst=True if args.worst else None,
    )
    res = job.execute(args.output)
    from patopt.reports.sequence import summary_lines

    print("\n".join(summary_lines(res)))
    return 0


def _command(sub, name, *, help, description, config_help, func, output=True):
    """A subcommand with its CONFIG argument (and ``--output DIR``)."""
    cmd = sub.add_parser(name, help=help, description=description)
    cmd.add_argument("config", help=config_help)
    cmd.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG)
    if output:
        cmd.add_argument(
            "--output", metavar="DIR", help="output directory (default: from [output] directory)"
        )
    cmd.set_defaults(func=func)
    return cmd


_DEBUG = "on an internal error, print the Python traceback"


class _Parser(argparse.ArgumentParser):
    """Usage errors are one line too: ``patopt: error: ...`` and exit code 2."""

    def error(self, message):
        self.exit(2, f"patopt: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="patopt",
        description=(
            "Design intentional (large) mistuning patterns for bladed discs: exact "
            "mistuned forced response, robust objectives and pattern search. Every "
            "subcommand reads a TOML config with [model] and [excitation] sections "
            "(see README.md, 'Config reference')."
        ),
    )
    parser.add_argument("--version", action="version", version=f"patopt {__version__}")
    parser.add_argument("--debug", action="store_true", help=_DEBUG)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in (
        _add_evaluate,
        _add_run,
        _add_study,
        _add_pareto,
        _add_mc,
        _add_campbell,
        _add_sequence,
        _add_sensitivity,
        _add_tolerance,
        _add_serve,
    ):
        add(sub)
    return parser


def _add_resume(cmd) -> None:
    """``--new``: the commands that resume from a stored study or checkpoint."""
    cmd.add_argument(
        "--new",
        action="store_true",
        help="start again instead of resuming the stored study or checkpoint (needed "
        "when the model, objective or pattern space changed since it was made)",
    )


def _add_scheduler(cmd) -> None:
    """``--scheduler``: the commands that can evaluate on a Dask cluster."""
    cmd.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="evaluate on a Dask cluster: 'local' or e.g. tcp://host:8786 (needs pip "
        "install 'patopt[dask]'); the same numbers as a local run",
    )


def _add_evaluate(sub) -> None:
    """``patopt evaluate``: amplification factors of given patterns."""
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


def _add_run(sub) -> None:
    """``patopt run``: an optuna study over a pattern family."""
    cmd = _command(
        sub,
        "run",
        func=_run,
        help="optimise a pattern family under a robust objective (optuna)",
        description=(
            "Search the [pattern] family's parameters for the lowest [objective] with an "
            "optuna study ([search]: sampler tpe|random|grid|cmaes, n_trials, timeout, seed, "
            "storage, study_name, workers). The study is stored (default: the optuna journal "
            "file study.journal in the [output] directory; [search] storage takes any "
            "optuna RDB URL such as sqlite:// or postgresql://), so rerunning continues "
            "it: n_trials is the total wanted. Writes trials.csv, best.json (deviations, "
            "blade types, objective breakdown, nominal AF per EO, out-of-sample re-score) "
            "and PNG plots."
        ),
        config_help="TOML config with [model], [excitation], [pattern], [objective], [search]",
    )
    cmd.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="K processes on one storage (overrides [search] workers)",
    )
    cmd.add_argument(
        "--n-trials",
        type=int,
        metavar="N",
        help="total finished trials wanted (overrides [search] n_trials)",
    )

    _add_resume(cmd)


def _add_study(sub) -> None:
    """``patopt study``: named patterns under the robust objectives."""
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


def _add_pareto(sub) -> None:
    """``patopt pareto``: blade types against robust response."""
    cmd = _command(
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
    cmd.add_argument("--workers", type=int, metavar="K", help="evaluate in K local processes")

    _add_resume(cmd)
    _add_scheduler(cmd)


def _add_mc(sub) -> None:
    """``patopt mc``: Monte-Carlo statistics."""
    cmd = _command(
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
    cmd.add_argument("--workers", type=int, metavar="K", help="evaluate in K local processes")
    _add_resume(cmd)
    _add_scheduler(cmd)


def _add_campbell(sub) -> None:
    """``patopt campbell``: tuned frequencies against rotation speed."""
    cb = _command(
        sub,
        "campbell",
        func=_campbell,
        help="tuned forward/backward frequencies per nodal diameter against rotation speed",
        description=(
            'For a rotating cyclic model (sector_gyroscopic, e.g. type = "coriolis"): the '
            "tuned backward (+ND) and forward (-ND) frequencies of every nodal diameter and "
            "family from --min-speed (0) to --max-speed, and every crossing of an "
            "engine-order line with a branch; writes campbell.csv, crossings.csv, "
            "campbell.png and interference.png into [output] directory."
        ),
        config_help="TOML config with a rotating [model] and [excitation]",
    )
    cb.add_argument("--min-speed", type=float, metavar="OMEGA", help="lowest speed, rad/s")
    cb.add_argument("--max-speed", type=float, metavar="OMEGA", help="highest speed, rad/s")
    cb.add_argument("--n-speeds", type=int, metavar="S", help="number of speeds (default 31)")


def _add_sequence(sub) -> None:
    """``patopt sequence``: blade-assembly sequencing."""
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
    seq.add_argument(
        "--remove",
        metavar="SERIAL[,SERIAL]",
        help="with --replace: take these blades out; the best spares go in and at most "
        "[sequence] max_moves (default 4) other blades move to restore balance and response",
    )


def _add_sensitivity(sub) -> None:
    """``patopt sensitivity``: exact dAF/dd per slot."""
    sens = _command(
        sub,
        "sensitivity",
        func=_sensitivity,
        help="exact dAF/dd per slot of given patterns",
        description=(
            "Exact gradient of the amplification factor with respect to every blade's "
            "deviation (one adjoint solve at the peak frequency), per engine order; writes "
            "sensitivity.csv and sensitivity.png (dAF/dd per slot) into [output] "
            "directory/sensitivity. A tied peak (tuned or periodic patterns) has no "
            "gradient: the attained peak's is given and flagged."
        ),
        config_help="TOML config with [model] and [excitation]",
    )
    sens.add_argument(
        "--deviations", metavar="FILE.csv", help="patterns (as for evaluate); default tuned"
    )


def _add_tolerance(sub) -> None:
    """``patopt tolerance``: the widest manufacturing tolerance."""
    tol = _command(
        sub,
        "tolerance",
        func=_tolerance,
        help="widest tolerance keeping a pattern's worst case under a target AF",
        description=(
            "For a pattern (--deviations, or a fully fixed [pattern]) the widest "
            "manufacturing tolerance t whose worst case over |delta| <= t (searched, from "
            "nested draws) stays under --target; without a pattern, every interval of "
            "random-mistuning ranges whose AF exceeds the target with probability <= "
            "--exceedance. Writes tolerance.json, tolerance.csv and tolerance.png."
        ),
        config_help="TOML config with [model], [excitation] (optional [pattern])",
    )
    tol.add_argument("--target", type=float, required=True, metavar="AF", help="target AF")
    tol.add_argument("--deviations", metavar="FILE.csv", help="the pattern (first row)")
    tol.add_argument(
        "--max-range", type=float, metavar="T", help="largest tolerance searched (default 0.4)"
    )
    tol.add_argument(
        "--exceedance",
        type=float,
        metavar="P",
        help="random mistuning: allowed P(AF > target) (default 0.01)",
    )


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _user_error(exc) -> str | None:
    """The one-line message of an error the user caused (a path, a storage, a scheduler,
    the machine's memory), or None for an internal error."""
    if isinstance(exc, OSError):
        what = exc.strerror or _one_line(exc) or type(exc).__name__
        names = [n for n in (exc.filename, exc.filename2) if n]
        return f"{what}: {', '.join(repr(str(n)) for n in names)}" if names else what
    if isinstance(exc, MemoryError):
        return f"out of memory ({_one_line(exc) or 'MemoryError'}); use a smaller problem"
    sa = sys.modules.get("sqlalchemy.exc")
    if sa is not None and isinstance(exc, (sa.ArgumentError, sa.DBAPIError)):
        orig = getattr(exc, "orig", None)
        return f"storage: {_one_line(orig if orig is not None else exc).split(' (Back')[0]}"
    if type(exc).__module__.startswith("distributed") or "CommClosedError" in type(exc).__name__:
        return f"scheduler: {type(exc).__name__}: {_one_line(exc)}"
    return None


def _exit_code(exc: SystemExit) -> int:
    code = exc.code
    if code is None:
        return 0
    return code if isinstance(code, int) else 2


def main(argv=None) -> int:
    """Entry point of the ``patopt`` console script.

    Exit codes: 0 done, 2 bad input (config, files, paths, storage, scheduler: one line
    ``patopt: error: ...``), 1 an internal error (a short message; the traceback with
    ``--debug``), 130 interrupted.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error (one line)
        return _exit_code(exc)
    _one_line_warnings()
    debug = getattr(args, "debug", False)
    from patopt.io.interrupt import Interrupted, SigintCancel

    # Ctrl-C sets the event (jobs stop at their next safe point and save what finished);
    # a second Ctrl-C raises KeyboardInterrupt.
    with SigintCancel() as cancel:
        _CANCEL["event"] = cancel
        try:
            return args.func(args)
        except Interrupted as exc:
            print(f"patopt: interrupted: saved {exc}", file=sys.stderr)
            return 130
        except ValueError as exc:  # includes ConfigError: bad input, one clear line
            if debug:
                import traceback

                traceback.print_exc()
            print(f"patopt: error: {_one_line(exc)}", file=sys.stderr)
            return 2
        except BaseException as exc:  # noqa: BLE001 - the last line of defence
            # a second Ctrl-C may surface as another error from inside numba or optuna
            if isinstance(exc, KeyboardInterrupt) or cancel.is_set():
                print(
                    "patopt: interrupted: finished trials, generations and ranges are kept "
                    "(study storage or checkpoint); rerun the same command to continue",
                    file=sys.stderr,
                )
                return 130
            if isinstance(exc, (SystemExit, GeneratorExit)):
                raise
            message = _user_error(exc)
            if debug:
                import traceback

                traceback.print_exc()
            if message is not None:
                print(f"patopt: error: {message}", file=sys.stderr)
                return 2
            print(
                f"patopt: internal error: {type(exc).__name__}: {_one_line(exc)}"
                + ("" if debug else " (rerun with --debug for the traceback)"),
                file=sys.stderr,
            )
            return 1
        finally:
            _CANCEL["event"] = None


def _one_line_warnings() -> None:
    """Warnings (e.g. a reduced model beyond its accurate range) as one line each."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"patopt: warning: {message}", file=sys.stderr if file is None else file)

    warnings.showwarning = show


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
