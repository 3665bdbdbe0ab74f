"""Interrupts and output sets: real processes killed (SIGINT, SIGKILL) at seeded random
moments of `patopt run`, `pareto` and `mc`, and the pieces they rely on.

What must hold after every kill: SIGINT exits 130 with one `patopt:` line and no
traceback; no finished trial, generation or range is lost; a clean exit leaves no
RUNNING trial; the output set on disk is the old one or the new one (its manifest
matches the files); a rerun resumes and ends where an uninterrupted run ends.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import optuna
import pandas as pd
import pytest
from conftest import ROOT

from patopt.cli import main
from patopt.io.files import remove_stale_temporaries
from patopt.io.outputs import OutputSet, read_manifest, recover, verify_manifest
from patopt.search.optuna_run import fail_stale_trials, make_storage, open_study

ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
RNG = np.random.default_rng(np.random.SeedSequence(20261214))

MODEL = """
[model]
type = "lumped"
n_blades = 8
blade_mass = 1.0
disc_mass = 1.0
blade_stiffness = 1.0
disc_stiffness = 1.0
coupling_stiffness = 0.05
loss_factor = 0.003
mistuning = "mass"

[excitation]
engine_orders = [2, 3]
"""

RUN = (
    MODEL
    + """
[pattern]
family = "pseudo_linear"
[pattern.search]
amplitude = [0.005, 0.3]
levels = [2, 4]

[objective]
kind = "perturbed"
n = 5
range = 0.005

[search]
sampler = "random"
n_trials = 2000
seed = 1
"""
)

PARETO = (
    MODEL
    + """
[objective]
kind = "perturbed"
n = 5
range = 0.005

[pareto]
families = ["pseudo_linear", "n_periodic"]
blade_types = [1, 4]
pop_size = 8
n_generations = 10
seed = 3
random_reference_samples = 10
"""
)

MC = (
    MODEL
    + """
[mc]
ranges = [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4]
n_samples = 600  # each range takes long enough for a Ctrl-C to land mid-run
seed = 5
batch_size = 10
fit = false
"""
)


def _config(tmp_path, name, text, out):
    path = tmp_path / f"{name}.toml"
    path.write_text(text + f'\n[output]\ndirectory = "{out}"\n')
    return str(path)


def _start(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "patopt", *args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal gives a command
    )


def _finish(p, timeout=120):
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def _wait_for(pred, proc, timeout=90):
    t0 = time.monotonic()
    while not pred():
        if proc.poll() is not None:
            raise AssertionError(f"exited early ({proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("timed out")
        time.sleep(0.05)


def _sigint(p):
    os.killpg(p.pid, signal.SIGINT)  # like Ctrl-C: the whole group, workers included
    rc, _, err = _finish(p)
    lines = [ln for ln in err.splitlines() if ln.startswith("patopt:")]
    assert rc == 130, err
    assert "Traceback" not in err and "Error" not in err, err
    assert len(lines) == 1 and lines[0].startswith("patopt: interrupted: saved"), err
    return lines[0]


def _sigkill(p):
    """SIGKILL; returns False if the process had already finished by itself."""
    finished = p.poll() is not None
    p.kill()
    p.communicate()
    return not finished


def _clean(folder):
    """No temporary file, staging folder or commit journal left behind."""
    left = [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]
    left += [p.name for p in folder.glob(".*.staging.*")] + [
        p.name for p in folder.glob(".*.commit.json")
    ]
    assert not left, left


def _trials(out):
    store, _, _ = make_storage(None, out)
    if not (out / "study.journal").exists():
        return []
    try:
        return optuna.load_study(study_name="patopt", storage=store).get_trials(deepcopy=False)
    except KeyError:
        return []


def _states(out):
    return Counter(t.state.name for t in _trials(out))


def _values(out):
    return {t.number: t.value for t in _trials(out) if t.state.name == "COMPLETE"}


# -- run ------------------------------------------------------------------------------


def test_run_sigint_sigkill_and_resume(tmp_path):
    out = tmp_path / "run"
    cfg = _config(tmp_path, "run", RUN, out)

    # Ctrl-C at a random moment once trials are finishing, with two worker processes
    p = _start("run", cfg, "--workers", "2")
    _wait_for(lambda: _states(out)["COMPLETE"] >= 2, p)
    time.sleep(RNG.uniform(0, 0.5))
    before = _values(out)
    line = _sigint(p)
    states = _states(out)
    assert states["RUNNING"] == 0  # the workers' trials finished (or were failed)
    first = _values(out)
    assert before.items() <= first.items()  # nothing finished was lost or changed
    assert f"{len(first)}/2000 trials finished" in line
    man = read_manifest(out, "run")
    assert man["complete"] is False and man["n_trials"] == len(first)
    assert verify_manifest(out, "run") == []
    assert len(pd.read_csv(out / "trials.csv")) == len(first)
    _clean(out)

    # SIGKILL at a random moment: the running trial stays RUNNING with a dead lease
    p = _start("run", cfg)
    _wait_for(lambda: _states(out)["COMPLETE"] >= len(first) + 2, p)
    time.sleep(RNG.uniform(0, 0.5))
    _sigkill(p)
    killed = _values(out)
    assert first.items() <= killed.items()
    assert _states(out)["RUNNING"] <= 1
    assert verify_manifest(out, "run") == []  # still the set of the SIGINT run

    # the rerun fails the stale trial, retries it and stops at exactly the total
    total = len(killed) + 3
    rc, _, err = _finish(_start("run", cfg, "--n-trials", str(total)))
    assert rc == 0, err
    states = _states(out)
    assert states["COMPLETE"] == total and states["RUNNING"] == 0
    assert killed.items() <= _values(out).items()
    man = read_manifest(out, "run")
    assert man["complete"] is True and verify_manifest(out, "run") == []
    assert {"trials.csv", "best.json", "history.png"} <= set(man["files"])
    _clean(out)


def test_a_second_ctrl_c_stops_at_once_and_leaves_no_running_trial(tmp_path):
    out = tmp_path / "twice"
    p = _start("run", _config(tmp_path, "twice", RUN, out))
    _wait_for(lambda: _states(out)["COMPLETE"] >= 2, p)
    time.sleep(RNG.uniform(0, 0.3))
    os.killpg(p.pid, signal.SIGINT)
    time.sleep(0.002)
    os.killpg(p.pid, signal.SIGINT)  # raises KeyboardInterrupt wherever the run is
    rc, _, err = _finish(p)
    lines = [ln for ln in err.splitlines() if ln.startswith("patopt:")]
    assert rc == 130 and len(lines) == 1 and lines[0].startswith("patopt: interrupted")
    assert "Traceback" not in err, err
    assert _states(out)["RUNNING"] == 0


class _CancelAfter:
    """A cancel event (the jobs contract: ``is_set()``) set after ``n`` checks."""

    def __init__(self, n):
        self.n = n

    def is_set(self):
        self.n -= 1
        return self.n < 0


def test_a_cancelled_run_job_returns_its_partial_result(tmp_path):
    from patopt.jobs import prepare

    out = tmp_path / "job"
    job = prepare("run", _config(tmp_path, "job", RUN, out))
    res = job.execute(out, cancel=_CancelAfter(4), progress=lambda f, m: None)
    assert res["complete"] is False and "trials finished" in res["saved"]
    done = _states(out)
    assert done["RUNNING"] == 0 and res["n_trials"] == done["COMPLETE"] >= 1
    assert read_manifest(out, "run")["complete"] is False


@pytest.mark.parametrize("storage", ["journal", "sqlite"])
def test_two_runs_on_one_fresh_store_give_exactly_n_trials(tmp_path, storage):
    from sqlalchemy.engine import URL

    out = tmp_path / "two"
    text = RUN.replace("n_trials = 2000", "n_trials = 9")
    url = None
    if storage == "sqlite":  # a path with a '?' and spaces: quoted by URL.create
        db = tmp_path / "a b?c" / "study.db"
        db.parent.mkdir()
        url = URL.create("sqlite", database=str(db)).render_as_string()
        text = text.replace("seed = 1", f'seed = 1\nstorage = "{url}"')
    cfg = _config(tmp_path, "two", text, out)
    procs = [_start("run", cfg), _start("run", cfg)]
    for p in procs:
        rc, _, err = _finish(p)
        assert rc == 0 and "Traceback" not in err, err
    store = make_storage(url, out)[0]
    if isinstance(store, str):
        store = optuna.storages.RDBStorage(store)
    trials = optuna.load_study(study_name="patopt", storage=store).get_trials()
    assert Counter(t.state.name for t in trials) == {"COMPLETE": 9}


def test_stale_trials_only_when_their_lease_expired(tmp_path):
    store, _, lock = make_storage(None, tmp_path)
    study = open_study(store, "s", optuna.samplers.RandomSampler(seed=0), lock)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    host, now = socket.gethostname(), time.time()
    leases = [
        {"host": host, "pid": dead.pid, "time": now},  # its process is gone: stale
        {"host": host, "pid": alive.pid, "time": now},  # running on this host: kept
        {"host": "elsewhere", "pid": 1, "time": now},  # another host, recent: kept
        {"host": "elsewhere", "pid": 1, "time": now - 7 * 3600},  # another host, expired
        None,  # claimed but never leased: its process died in between (we hold the lock)
    ]
    try:
        for lease in leases:
            t = study.ask()
            t.suggest_float("x", 0.0, 1.0)
            if lease is not None:
                t.set_user_attr("lease", lease)
        assert fail_stale_trials(study) == [0, 3, 4]
        trials = study.get_trials()
        states = [t.state.name for t in trials[:5]]
        assert states == ["FAIL", "RUNNING", "RUNNING", "FAIL", "FAIL"]
        retries = trials[5:]  # the stale trials' parameters are queued again
        assert [t.state.name for t in retries] == ["WAITING"] * 3
        assert [t.user_attrs["retry_of"] for t in retries] == [0, 3, 4]
        assert retries[0].system_attrs["fixed_params"] == trials[0].params
        assert fail_stale_trials(study) == []  # a live worker's trial is never touched
    finally:
        alive.kill()
        alive.wait()


def test_resuming_a_study_of_another_config_exits_2_unless_new(tmp_path, capsys):
    out = tmp_path / "cfg"
    text = RUN.replace("n_trials = 2000", "n_trials = 2")
    cfg = _config(tmp_path, "cfg", text, out)
    assert main(["run", cfg]) == 0
    changed = _config(tmp_path, "cfg", text.replace("n = 5", "n = 6"), out)
    capsys.readouterr()
    assert main(["run", changed, "--n-trials", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "[objective]" in err and "--new" in err
    assert "[model]" not in err
    assert main(["run", changed, "--n-trials", "3", "--new"]) == 0
    assert _states(out) == {"COMPLETE": 3}


# -- pareto ---------------------------------------------------------------------------


def _generation(out):
    try:
        return json.loads((out / ".checkpoints" / "pareto.json").read_text())["generation"]
    except (OSError, ValueError, KeyError):
        return 0


def test_pareto_sigint_sigkill_and_resume_equal_an_uninterrupted_run(tmp_path):
    ref = tmp_path / "ref"
    assert main(["pareto", _config(tmp_path, "ref", PARETO, ref)]) == 0
    out = tmp_path / "pa"
    cfg = _config(tmp_path, "pa", PARETO, out)

    p = _start("pareto", cfg)
    g = int(RNG.integers(1, 4))
    _wait_for(lambda: _generation(out) >= g, p)
    line = _sigint(p)
    done = _generation(out)
    man = read_manifest(out, "pareto")
    assert man["complete"] is False and man["generations_finished"] == done >= g
    assert f"{done}/10 generations finished" in line
    assert verify_manifest(out, "pareto") == [] and "pareto.png" not in man["files"]
    _clean(out)

    p = _start("pareto", cfg)
    _wait_for(lambda: _generation(out) > done, p)
    time.sleep(RNG.uniform(0, 0.4))
    if _sigkill(p):
        assert _generation(out) > done  # no finished generation lost
    assert verify_manifest(out, "pareto") == []  # the old set (or, if it finished, the new)

    resumable = (out / ".checkpoints" / "pareto.json").exists()
    rc, _, err = _finish(_start("pareto", cfg))
    assert rc == 0 and ("resuming from" in err) == resumable, err
    for name in ("evaluations.csv", "pareto.csv", "history.csv"):
        a, b = pd.read_csv(out / name), pd.read_csv(ref / name)
        cols = [c for c in a.columns if c != "seconds"]
        pd.testing.assert_frame_equal(a[cols], b[cols])
    man = read_manifest(out, "pareto")
    assert man["complete"] is True and "pareto.png" in man["files"]
    assert verify_manifest(out, "pareto") == []
    assert not (out / ".checkpoints" / "pareto.json").exists()
    _clean(out)


# -- mc -------------------------------------------------------------------------------


def _ranges_done(out):
    return len(list((out / ".checkpoints").glob("mc.range_*.npz")))


def test_mc_sigint_sigkill_and_resume_equal_an_uninterrupted_run(tmp_path):
    ref = tmp_path / "ref"
    assert main(["mc", _config(tmp_path, "ref", MC, ref), "--output", str(ref)]) == 0
    out = tmp_path / "mc"
    cfg = _config(tmp_path, "mc", MC, out)

    p = _start("mc", cfg, "--output", str(out))
    k = int(RNG.integers(1, 4))
    _wait_for(lambda: _ranges_done(out) >= k, p)
    line = _sigint(p)
    man = read_manifest(out, "mc")
    n = len(man["ranges_finished"])
    assert man["complete"] is False and n == _ranges_done(out) >= k
    assert f"{n}/8 ranges finished" in line
    summary = pd.read_csv(out / "summary.csv")
    assert sorted(set(summary["range"])) == man["ranges_finished"]
    assert verify_manifest(out, "mc") == []
    _clean(out)

    p = _start("mc", cfg, "--output", str(out))
    _wait_for(lambda: _ranges_done(out) > n, p)
    time.sleep(RNG.uniform(0, 0.3))
    if _sigkill(p):
        assert _ranges_done(out) > n  # no finished range lost
    assert verify_manifest(out, "mc") == []

    rc, _, err = _finish(_start("mc", cfg, "--output", str(out)))
    assert rc == 0, err
    for name in ("samples.csv", "summary.csv", "moments.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(out / name), pd.read_csv(ref / name))
    man = read_manifest(out, "mc")
    assert man["complete"] is True and verify_manifest(out, "mc") == []
    assert not list((out / ".checkpoints").glob("mc.*"))
    _clean(out)


def test_resuming_a_checkpoint_of_another_config_exits_2(tmp_path, capsys):
    from patopt.jobs import prepare

    out = tmp_path / "mc"
    cfg = _config(tmp_path, "mc", MC, out)
    res = prepare("mc", cfg).execute(out, cancel=_CancelAfter(90), progress=lambda f, m: None)
    assert res["complete"] is False and _ranges_done(out) >= 1
    changed = _config(tmp_path, "mc", MC.replace("seed = 5", "seed = 6"), out)
    capsys.readouterr()
    assert main(["mc", changed, "--output", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "[mc] seed" in err and "--new" in err


# -- output sets ----------------------------------------------------------------------


def test_a_commit_killed_half_way_is_finished_on_the_next_start(tmp_path, monkeypatch):
    import patopt.io.outputs as outputs

    old = OutputSet(tmp_path, "x")
    old.text("a.csv", "old a\n")
    old.text("b.csv", "old b\n")
    old.text("gone.csv", "only in the old set\n")
    old.commit(complete=True, config_hash="h0")
    new = OutputSet(tmp_path, "x")
    new.text("a.csv", "new a\n")
    new.text("b.csv", "new b\n")
    calls = {"n": 0}
    real = os.replace

    def dies_after_one(src, dst):
        calls["n"] += 1
        if calls["n"] == 2:  # after the commit journal and the first rename
            raise SystemExit("killed")
        real(src, dst)

    monkeypatch.setattr(outputs.os, "replace", dies_after_one)
    with pytest.raises(SystemExit):
        new.commit(complete=True, config_hash="h1")
    monkeypatch.setattr(outputs.os, "replace", real)
    # half-way: a.csv new, b.csv old, the old manifest; the next start rolls forward
    recover(tmp_path, "x")
    man = read_manifest(tmp_path, "x")
    assert man["config_hash"] == "h1" and set(man["files"]) == {"a.csv", "b.csv"}
    assert verify_manifest(tmp_path, "x") == []
    assert (tmp_path / "b.csv").read_text() == "new b\n" and not (tmp_path / "gone.csv").exists()
    _clean(tmp_path)


def test_stale_temporaries_of_dead_writers_only_are_removed(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".summary.csv.pid{dead.pid}.k2j4h1.tmp"
    live = tmp_path / f".summary.csv.pid{os.getpid()}.a8d9z0.tmp"
    stale.write_text("x")
    live.write_text("x")
    assert remove_stale_temporaries(tmp_path) == [stale.name]
    assert live.exists() and not stale.exists()


# -- caller-owned checkpoints (the jobs contract) -------------------------------------


@pytest.mark.parametrize("command", ["mc", "pareto"])
def test_jobs_resume_from_the_checkpoint_store_their_caller_gives(tmp_path, command):
    """A cancelled job keeps its finished work in the caller's store (here in memory,
    as a notebook would), not in the output folder; the same store resumes it, and the
    result equals an uninterrupted run's."""
    from patopt.io.checkpoints import MemoryCheckpoints
    from patopt.jobs import prepare

    text = {"mc": MC.replace("n_samples = 600", "n_samples = 40"), "pareto": PARETO}[command]
    quiet = dict(progress=lambda f, m: None)
    ref = tmp_path / "ref"
    full = prepare(command, _config(tmp_path, "ref", text, ref)).execute(ref, **quiet)
    assert full["complete"] is True

    class Store(MemoryCheckpoints):  # counts what a rerun takes from the store
        hits = 0

        def load_arrays(self, name):
            found = super().load_arrays(name)
            Store.hits += found is not None
            return found

        def load_json(self, name, default=None):
            found = super().load_json(name, default)
            Store.hits += found is not default
            return found

    out = tmp_path / "out"
    cfg = _config(tmp_path, "out", text, out)
    store = Store()
    part = prepare(command, cfg).execute(out, cancel=_CancelAfter(3), checkpoints=store, **quiet)
    saved = store.names(command)
    assert part["complete"] is False and saved
    assert not (out / ".checkpoints").exists()
    Store.hits = 0
    res = prepare(command, cfg).execute(out, checkpoints=store, **quiet)
    assert Store.hits >= len(saved)  # the finished work came from the store
    assert res["complete"] is True and store.names(command) == []
    key = {"mc": "summary", "pareto": "front"}[command]
    pd.testing.assert_frame_equal(pd.DataFrame(res[key]), pd.DataFrame(full[key]))
