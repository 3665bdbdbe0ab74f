"""A thin optuna adapter: a pattern space + an objective -> a resumable study.

The study lives in its storage (by default an optuna journal file, ``study.journal``;
any RDB URL such as SQLite or PostgreSQL also works), so a rerun continues it:
``n_trials`` is the total number of finished trials wanted, and only the missing ones
run. Each trial records its result (deviations, blade types, tolerance range and every
objective component) in one user attribute, ``result``.

Several processes may work on one study at once (``workers``, or several ``patopt run``
commands): each claims a trial under a file lock only while fewer than ``n_trials``
are finished or running, so exactly ``n_trials`` finish. Every claimed trial carries a
lease (host, pid, time); a RUNNING trial whose lease has expired (its process is gone
from this host, or, from another host, older than ``lease_seconds``) is stale: it is
failed and its parameters are queued again. A trial another live worker is running is
never touched. A cancelled or interrupted worker finishes or fails its own trial on
the way out, so a clean exit leaves no RUNNING trial.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import socket
import sys
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import optuna
from optuna.storages import JournalStorage, RDBStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

from patopt.errors import ConfigError
from patopt.io.files import file_lock
from patopt.io.interrupt import ignore_sigint, pid_alive, sigint_ignored
from patopt.io.outputs import changed_parts
from patopt.patterns import count_blade_types

__all__ = [
    "SAMPLERS",
    "make_sampler",
    "make_storage",
    "open_study",
    "run_study",
    "trial_objective",
    "trial_result",
    "fail_stale_trials",
    "fail_own_running",
    "sync_journal",
]

SAMPLERS = ("tpe", "random", "grid", "cmaes")

#: A RUNNING trial claimed from another host counts as stale after this many seconds.
LEASE_SECONDS = 6 * 3600.0
#: A RUNNING trial without a lease (its process died between claiming and leasing, or
#: it was made by another program) counts as stale after this many seconds.
UNLEASED_SECONDS = 120.0


def make_sampler(name: str, seed: int, space=None, grid_points: int = 5):
    """An optuna sampler by name; ``cmaes`` needs the ``cmaes`` package (lazy)."""

    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if name == "grid":
        return optuna.samplers.GridSampler(space.grid(grid_points), seed=seed)
    if name == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise ValueError(
                "sampler 'cmaes' needs the cmaes package: pip install 'patopt[cmaes]'"
            ) from None
        return optuna.samplers.CmaEsSampler(seed=seed)
    raise ValueError(f"sampler must be one of {SAMPLERS}, got {name!r}")


def _sqlite_path(url: str) -> Path | None:
    from sqlalchemy.engine import make_url

    try:
        u = make_url(url)
    except Exception:  # noqa: BLE001 - not a URL: the storage itself reports it
        return None
    if u.get_backend_name() == "sqlite" and u.database and u.database != ":memory:":
        return Path(u.database)
    return None


def make_storage(storage, out_dir=None):
    """The optuna storage to use and the lock file that serialises its writers.

    Parameters
    ----------
    storage : str, pathlib.Path, optuna storage or None
        None: the journal file ``out_dir/study.journal`` (or an existing
        ``out_dir/study.db`` from an older run that has no journal). A string with
        ``://``: an RDB URL (``sqlite:///...``, ``postgresql+psycopg2://...``). A path
        ending in ``.journal``: that journal file.
    out_dir : path, optional

    Returns
    -------
    storage : str or optuna.storages.BaseStorage
        What to hand to optuna (an RDB URL stays a string until :func:`open_study`).
    description : str
        For messages (a file name or the URL without its password).
    lock : pathlib.Path
        The lock file for study creation and trial claims.
    """
    out = Path(out_dir) if out_dir is not None else Path.cwd()
    if storage is None:
        journal, legacy = out / "study.journal", out / "study.db"
        if legacy.exists() and not journal.exists():
            from sqlalchemy.engine import URL

            url = URL.create("sqlite", database=str(legacy.resolve()))
            return url.render_as_string(hide_password=False), str(legacy), out / ".study.lock"
        storage = journal
    if isinstance(storage, (str, Path)) and "://" not in str(storage):
        path = Path(storage).resolve()
        return _journal(path), str(path), path.with_name(path.name + ".patopt.lock")
    if isinstance(storage, str):
        from sqlalchemy.engine import make_url

        db = _sqlite_path(storage)
        lock = db.with_name(db.name + ".patopt.lock") if db else out / ".study.lock"
        try:
            shown = make_url(storage).render_as_string(hide_password=True)
        except Exception:  # noqa: BLE001
            shown = storage
        return storage, shown, lock
    return storage, type(storage).__name__, out / ".study.lock"


def _journal(path: Path):

    try:
        from optuna.storages.journal._file import BaseJournalFileLock, get_lock_file
    except ImportError:  # pragma: no cover - optuna moved its private helpers
        return JournalStorage(JournalFileBackend(str(path)))

    class FlockLock(BaseJournalFileLock):
        """``fcntl.flock`` on ``<journal>.flock``: the kernel releases it when its holder
        dies, so a killed writer never leaves a lock behind (optuna's own file locks
        wait out a grace period)."""

        def __init__(self, lock_path):
            self.lock_path, self.fd = lock_path, None

        def acquire(self) -> bool:
            import fcntl

            self.fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            fcntl.flock(self.fd, fcntl.LOCK_EX)
            return True

        def release(self) -> None:
            import fcntl

            fd, self.fd = self.fd, None
            if fd is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_UN)
                finally:
                    os.close(fd)

    class Backend(JournalFileBackend):
        """Appends without an fsync per record (optuna's backend syncs every write,
        about 8 per trial): a killed process loses nothing, since its writes are
        already in the kernel's cache; :func:`sync_journal` flushes the file to disk
        when a run ends. Only a crash of the machine itself can lose the last records
        (a torn last line is skipped when the journal is read)."""

        def append_logs(self, logs):
            text = "\n".join(json.dumps(log, separators=(",", ":")) for log in logs) + "\n"
            with get_lock_file(self._lock):
                with open(self._file_path, "ab") as f:
                    f.write(text.encode("utf-8"))

    path.parent.mkdir(parents=True, exist_ok=True)
    lock = FlockLock(str(path) + ".flock")
    return JournalStorage(Backend(str(path), lock_obj=lock))


def sync_journal(storage) -> None:
    """Flush a journal file storage to disk (no-op for other storages)."""
    path = getattr(getattr(storage, "_backend", None), "_file_path", None)
    if path and os.path.exists(path):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _rdb(url: str):

    kwargs = {}
    if _sqlite_path(url) is not None:
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 60}}
    return RDBStorage(url, **kwargs)


def open_study(storage, study_name: str, sampler, lock=None, fingerprint=None, new=False):
    """Create the study, or load it if it exists (direction: minimise).

    Creation (the RDB schema and the study row) happens under ``lock``, so several
    processes starting at once on a new storage do not race.

    Parameters
    ----------
    storage : str or optuna storage
    study_name : str
    sampler : optuna sampler
    lock : path, optional
        Lock file (see :func:`make_storage`).
    fingerprint : dict, optional
        :func:`patopt.io.outputs.fingerprint` of the config; stored with a new study and
        compared with an existing one: a difference raises ConfigError naming the parts.
    new : bool
        Delete an existing study of that name first and start again.
    """

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with file_lock(lock) if lock is not None else nullcontext():
        if isinstance(storage, str):
            storage = _rdb(storage)
        if new:
            try:
                optuna.delete_study(study_name=study_name, storage=storage)
            except KeyError:
                pass
        study = optuna.create_study(
            storage=storage,
            study_name=study_name,
            sampler=sampler,
            direction="minimize",
            load_if_exists=True,
        )
        if fingerprint is not None:
            stored = study.user_attrs.get("patopt_config")
            if stored is None:
                study.set_user_attr("patopt_config", fingerprint)
            else:
                diff = changed_parts(stored, fingerprint)
                if diff:
                    raise ConfigError(
                        f"[search] study_name: the study {study_name!r} was made with a "
                        f"different {', '.join(diff)}; rerun with --new to start it again, "
                        "or set a new [search] study_name"
                    )
    return study


def _suggest(trial, name, p):
    if p.kind == "choice":
        return trial.suggest_categorical(name, list(p.choices))
    if p.kind == "int":
        return trial.suggest_int(name, int(p.low), int(p.high))
    return trial.suggest_float(name, float(p.low), float(p.high), log=p.log)


def trial_objective(space, objective, model, engine_orders, band, resolution=1e-4):
    """The optuna objective: build the pattern, score it, record every component in one
    user attribute ``result`` (deviations, blade_types, tolerance_range, components)."""

    eos = [int(e) for e in engine_orders]

    def run(trial):
        params = {name: _suggest(trial, name, p) for name, p in space.search.items()}
        d = space.build(params).deviations(model.n_blades)
        score = objective.evaluate(model, d, eos, band)
        comps = {}
        for name, val in score.components.items():
            val = np.asarray(val)
            if val.ndim == 2:
                comps[name] = {str(e): float(v) for e, v in zip(eos, val[0])}
            else:
                comps[name] = float(val[0])
        trial.set_user_attr(
            "result",
            {
                "deviations": [float(v) for v in d],
                "blade_types": count_blade_types(d, resolution),
                "tolerance_range": float(d.max() - d.min()),
                "components": comps,
            },
        )
        return float(score.value[0])

    return run


def trial_result(trial) -> dict:
    """A finished trial's recorded result (also from studies that stored each item as
    its own attribute)."""
    attrs = trial.user_attrs
    if "result" in attrs:
        return attrs["result"]
    keys = ("deviations", "blade_types", "tolerance_range", "components")
    return {k: attrs.get(k) for k in keys}


def _lease() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid(), "time": time.time()}


def _unleased_after(storage) -> float:
    """How long a RUNNING trial without a lease may be live: 0 s when every writer of
    the storage takes our lock to claim and lease (a journal or SQLite file), so such a
    trial's creator died between the two; otherwise :data:`UNLEASED_SECONDS`."""
    inner = getattr(storage, "_backend", storage)
    if type(inner).__name__ == "JournalStorage" or type(storage).__name__ == "JournalStorage":
        return 0.0
    url = str(getattr(inner, "url", ""))
    return 0.0 if url.startswith("sqlite") else UNLEASED_SECONDS


def _is_stale(trial, now: float, host: str, unleased_after: float = UNLEASED_SECONDS) -> bool:

    lease = trial.user_attrs.get("lease")
    if not isinstance(lease, dict):
        start = trial.datetime_start.timestamp() if trial.datetime_start else now
        return now - start >= unleased_after
    if lease.get("host") == host:
        return not pid_alive(lease.get("pid", -1))
    return now - float(lease.get("time", now)) > LEASE_SECONDS


def fail_stale_trials(study, trials=None) -> list[int]:
    """Fail every RUNNING trial whose lease has expired and queue its parameters again.

    Call under the study's lock (trials are claimed and leased under it, so a RUNNING
    trial without a lease on a journal or SQLite file was left by a process that died
    between the two). Returns the numbers of the trials failed.
    """

    now, host = time.time(), socket.gethostname()
    unleased = _unleased_after(study._storage)
    trials = trials if trials is not None else study.get_trials(deepcopy=False)
    failed = []
    for t in trials:
        if t.state != TrialState.RUNNING or not _is_stale(t, now, host, unleased):
            continue
        try:
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        except Exception:  # noqa: BLE001 - finished meanwhile by its owner
            continue
        study.enqueue_trial(t.params, user_attrs={"retry_of": t.number})
        failed.append(t.number)
    return failed


def fail_own_running(study) -> int:
    """Fail the RUNNING trials this process holds (a clean exit leaves none)."""

    host, pid, n = socket.gethostname(), os.getpid(), 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        lease = t.user_attrs.get("lease") or {}
        if lease.get("host") == host and lease.get("pid") == pid:
            try:
                study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
                n += 1
            except Exception:  # noqa: BLE001
                pass
    return n


def _counts(trials):

    done = sum(t.state == TrialState.COMPLETE for t in trials)
    running = sum(t.state == TrialState.RUNNING for t in trials)
    return done, running


class _Progress:
    """A progress line at most every ``every`` seconds: to ``report(fraction, message)``
    (the job's progress callback) when given, else to standard error."""

    def __init__(self, total, start_count, out=None, every=1.0, report=None):
        self.total, self.start, self.out, self.every = total, start_count, out, every
        self.report = report
        self.t0 = time.perf_counter()
        self.last = 0.0

    def __call__(self, study, done=None):
        now = time.perf_counter()
        if done is None:
            done = _counts(study.get_trials(deepcopy=False))[0]
        if now - self.last < self.every and done < self.total:
            return
        self.last = now
        ran = max(done - self.start, 1)
        eta = (now - self.t0) / ran * max(self.total - done, 0)
        try:
            best = f"{study.best_value:.4f}"
        except ValueError:
            best = "-"
        line = f"  trials {done}/{self.total}, best {best}, ETA {eta:.0f} s"
        if self.report is not None:
            self.report(min(done / max(self.total, 1), 1.0), line)
            return
        print(line, file=self.out or sys.stderr, flush=True)


def _work(study, func, n_total, timeout, cancel, lock, progress=None, stop_if=None):
    """Claim and run trials until ``n_total`` are finished; returns why it stopped:
    ``"done"``, ``"cancelled"`` or ``"timeout"``.

    Under the lock: fail stale trials, count finished and running ones, and claim a
    new trial (with its lease) only while their sum is below ``n_total``; when the
    others' running trials would fill the total, wait for them (they may fail).
    """

    t0 = time.monotonic()
    try:
        while True:
            if (cancel is not None and cancel.is_set()) or (stop_if is not None and stop_if()):
                return "cancelled"
            if timeout is not None and time.monotonic() - t0 > timeout:
                return "timeout"
            trial = None
            with file_lock(lock):
                trials = study.get_trials(deepcopy=False)
                if fail_stale_trials(study, trials):
                    trials = study.get_trials(deepcopy=False)
                done, running = _counts(trials)
                if done >= n_total:
                    return "done"
                if done + running < n_total:
                    trial = study.ask()
                    trial.set_user_attr("lease", _lease())
            if trial is None:  # the others' trials fill the total: wait for them
                if hasattr(cancel, "wait"):
                    cancel.wait(0.2)
                else:
                    time.sleep(0.2)
                continue
            try:
                value = func(trial)
            except BaseException:
                study.tell(trial, state=TrialState.FAIL)
                raise
            study.tell(trial, value)
            if progress is not None:
                progress(study, done + 1)
            if getattr(study, "_stop_flag", False):  # the grid sampler has run its grid
                return "done"
    finally:
        # on every way out (a second Ctrl-C included): fail our unfinished trial, and
        # one claimed but not yet leased when the interrupt came
        try:
            fail_own_running(study)
            with file_lock(lock):
                fail_stale_trials(study)
        finally:
            sync_journal(study._storage)


def _worker_init(event):

    ignore_sigint()
    global _CANCEL
    _CANCEL = event


_CANCEL = None


def _worker(args):
    (storage_spec, out_dir, study_name, sampler_name, seed, grid_points, payload) = args
    n_total, timeout = payload[-2:]
    import numba

    numba.set_num_threads(1)
    space, objective, model, eos, band, resolution = payload[:-2]
    storage, _, lock = make_storage(storage_spec, out_dir)
    sampler = make_sampler(sampler_name, seed, space, grid_points)
    study = open_study(storage, study_name, sampler, lock)
    parent = os.getppid()
    return _work(
        study,
        trial_objective(space, objective, model, eos, band, resolution),
        n_total,
        timeout,
        _CANCEL,
        lock,
        stop_if=lambda: os.getppid() != parent,  # the parent was killed: stop too
    )


def run_study(
    *,
    space,
    objective,
    model,
    engine_orders,
    band,
    storage=None,
    study_name="patopt",
    sampler_name="tpe",
    seed=0,
    n_trials=100,
    timeout=None,
    workers=1,
    grid_points=5,
    resolution=1e-4,
    progress=True,
    out_dir=None,
    cancel=None,
    fingerprint=None,
    new=False,
):
    """Run (or continue) a study until it has ``n_trials`` finished trials.

    With ``workers > 1``, that many processes share the storage, each with its own
    sampler seed (``seed + worker``); the study is created once before they start.
    A serial run with a seeded sampler is reproducible; a parallel one is not exactly
    (trial order depends on timing).

    Parameters
    ----------
    storage : see :func:`make_storage` (default: ``out_dir/study.journal``)
    out_dir : path, optional
        Where the default storage and the lock live (default: the current folder).
    cancel : threading.Event-like, optional
        When set, every worker finishes its current trial and stops.
    fingerprint, new : see :func:`open_study`

    Returns
    -------
    study : optuna.Study
    status : str
        ``"done"``, ``"cancelled"`` or ``"timeout"``.
    """

    store, _, lock = make_storage(storage, out_dir)
    sampler = make_sampler(sampler_name, seed, space, grid_points)
    study = open_study(store, study_name, sampler, lock, fingerprint, new)
    start = _counts(study.get_trials(deepcopy=False))[0]
    report = progress if callable(progress) else None
    prog = _Progress(n_trials, start, report=report) if progress else None
    if start >= n_trials:
        return study, "done"
    func = trial_objective(space, objective, model, engine_orders, band, resolution)
    if workers <= 1:
        return study, _work(study, func, n_trials, timeout, cancel, lock, prog)
    payload = (space, objective, model, list(engine_orders), band, resolution, n_trials, timeout)
    spec = storage if not hasattr(storage, "get_all_trials") else None
    jobs = [
        (spec, out_dir, study_name, sampler_name, seed + w, grid_points, payload)
        for w in range(workers)
    ]
    ctx = mp.get_context("spawn")
    event = ctx.Event()
    with sigint_ignored():  # workers start with SIGINT ignored: the parent decides
        pool = ctx.Pool(workers, initializer=_worker_init, initargs=(event,))
    status = "done"
    try:
        result = pool.map_async(_worker, jobs)
        while not result.ready():
            result.wait(0.5)
            if cancel is not None and cancel.is_set():
                event.set()
            if prog is not None:
                prog(study)
        statuses = result.get()
        if "cancelled" in statuses or event.is_set():
            status = "cancelled"
        elif "timeout" in statuses:
            status = "timeout"
        pool.close()
    except BaseException:
        event.set()  # a second Ctrl-C: workers fail their trials and stop
        pool.close()
        raise
    finally:
        pool.join()
    return study, status
