"""`patopt run` storage benchmark: today's journal storage vs the former SQLite path.

Runs the study of ``configs/fan26.toml`` (harmonic family, worst of 100 +-0.5 %
perturbations at 3, 6 and 13EO, TPE) twice in the same process, side by side:

- **old**: what ``patopt run`` did before: an SQLite study (``sqlite:///.../study.db``),
  ``study.optimize`` with a ``MaxTrialsCallback`` and the progress callback (each
  counting finished trials in the database after every trial), and four user
  attributes written per trial (deviations, blade types, tolerance range, components).
- **new**: :func:`patopt.search.optuna_run.run_study` as ``patopt run`` calls it now:
  the optuna journal file (``study.journal``), trials claimed under a file lock with a
  lease, one ``result`` attribute per trial.

Both use the same sampler seed, objective and model; the engine work per trial is the
same, so the ratio is what the storage and the bookkeeping cost. After each repeat the
engine alone scores the same patterns (no storage, no sampler): run time minus that is
the overhead. The two runs are repeated in alternating order (``--repeats``) and the
best of each is compared, which keeps a busy machine from favouring one of them.

    python benchmarks/bench_run.py                # 200 trials, 2 repeats
    python benchmarks/bench_run.py --trials 50 --repeats 1
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def old_run(storage_url, space, objective, model, eos, band, seed, n_trials, resolution=1e-4):
    """The former adapter: SQLite, study.optimize, four attribute writes per trial."""
    import optuna
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    from patopt.patterns import count_blade_types
    from patopt.search.optuna_run import _suggest, make_sampler

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        storage=storage_url,
        study_name="bench",
        sampler=make_sampler("tpe", seed, space),
        direction="minimize",
        load_if_exists=True,
    )

    def completed(s):
        return len(s.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

    def func(trial):
        params = {name: _suggest(trial, name, p) for name, p in space.search.items()}
        d = space.build(params).deviations(model.n_blades)
        score = objective.evaluate(model, d, eos, band)
        trial.set_user_attr("deviations", [float(v) for v in d])
        trial.set_user_attr("blade_types", count_blade_types(d, resolution))
        trial.set_user_attr("tolerance_range", float(d.max() - d.min()))
        comps = {}
        for name, val in score.components.items():
            val = np.asarray(val)
            if val.ndim == 2:
                comps[name] = {str(e): float(v) for e, v in zip(eos, val[0])}
            else:
                comps[name] = float(val[0])
        trial.set_user_attr("components", comps)
        return float(score.value[0])

    last = {"t": 0.0}

    def progress(s, trial):  # the former progress callback: counts after every trial
        done = completed(s)
        now = time.perf_counter()
        if now - last["t"] >= 1.0 or done >= n_trials:
            last["t"] = now
            _ = s.best_value

    study.optimize(
        func,
        n_trials=n_trials - completed(study),
        callbacks=[MaxTrialsCallback(n_trials, states=(TrialState.COMPLETE,)), progress],
        catch=(),
        gc_after_trial=False,
    )
    return study


def new_run(out_dir, space, objective, model, eos, band, seed, n_trials):
    from patopt.search.optuna_run import run_study

    study, status = run_study(
        space=space,
        objective=objective,
        model=model,
        engine_orders=eos,
        band=band,
        storage=None,
        out_dir=out_dir,
        study_name="bench",
        sampler_name="tpe",
        seed=seed,
        n_trials=n_trials,
        progress=False,
    )
    assert status == "done"
    return study


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--config", default=str(ROOT / "configs" / "fan26.toml"))
    args = parser.parse_args(argv)

    import numba
    from sqlalchemy.engine import URL

    from patopt.config import load_config
    from patopt.config.space import parse_objective, parse_pattern
    from patopt.jobs.run import parse_search
    from patopt.search.optuna_run import trial_result

    numba.set_num_threads(1)
    cfg = load_config(args.config)
    model = cfg.model
    search = parse_search(cfg.raw.get("search"))
    space = parse_pattern(cfg.raw.get("pattern"), model.n_blades)
    objective = parse_objective(cfg.raw.get("objective"), default_seed=search.seed)
    eos = [int(e) for e in cfg.engine_orders]
    objective.evaluate(model, np.zeros(model.n_blades), eos, cfg.band)  # compile first

    times = {"old": [], "new": [], "engine": []}
    values = {}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            order = ("old", "new") if rep % 2 == 0 else ("new", "old")
            for kind in order:
                folder = Path(tmp) / f"{kind}{rep}"
                folder.mkdir()
                t = time.perf_counter()
                if kind == "old":
                    url = URL.create("sqlite", database=str(folder / "study.db"))
                    study = old_run(
                        url.render_as_string(),
                        space,
                        objective,
                        model,
                        eos,
                        cfg.band,
                        search.seed,
                        args.trials,
                    )
                else:
                    study = new_run(
                        folder, space, objective, model, eos, cfg.band, search.seed, args.trials
                    )
                times[kind].append(time.perf_counter() - t)
                values[kind] = [t.value for t in study.trials]
                print(
                    f"  repeat {rep + 1}: {kind} {times[kind][-1]:.2f} s "
                    f"({args.trials / times[kind][-1]:.1f} trials/s)",
                    flush=True,
                )
            # the engine alone on the same patterns: what no storage can remove
            devs = [np.array(trial_result(t)["deviations"]) for t in study.trials]
            t = time.perf_counter()
            for d in devs:
                objective.evaluate(model, d, eos, cfg.band)
            times["engine"].append(time.perf_counter() - t)
            print(f"  repeat {rep + 1}: engine alone {times['engine'][-1]:.2f} s", flush=True)
    same = np.allclose(values["old"], values["new"], rtol=0, atol=0)
    old, new, engine = min(times["old"]), min(times["new"]), min(times["engine"])
    print(
        f"patopt run, {args.trials} trials of {Path(args.config).name} "
        f"(the engine alone on the same patterns: {engine:.2f} s, "
        f"{1e3 * engine / args.trials:.0f} ms/trial):"
    )
    print(
        f"  old (SQLite, optimize, 4 attributes/trial): {old:.2f} s, "
        f"{args.trials / old:.1f} trials/s"
    )
    print(
        f"  new (journal file, lease, 1 attribute):     {new:.2f} s, "
        f"{args.trials / new:.1f} trials/s"
    )
    print(f"  ratio old/new: {old / new:.2f}x (target >= 1.7x); same trial values: {same}")
    print(
        f"  storage and sampler overhead: old {old - engine:.1f} s, new {new - engine:.1f} s "
        "(run time minus the engine alone)"
    )


if __name__ == "__main__":
    main()
