"""A worker process: claim a queued job, run it through :mod:`patopt.jobs`, store the result.

The job runs in the worker's main thread; a monitor thread writes its progress (fraction,
ETA, the last lines) and a heartbeat to the database twice a second, and watches for a
cancel request. A job that does not stop within :data:`CANCEL_GRACE` seconds of a cancel
request is cancelled the hard way: the worker marks it and exits, and the server starts a
new worker. A worker whose server has gone (``kill -9``) exits at once, leaving its job
``running`` for the next server to recover.
"""

from __future__ import annotations

import collections
import json
import multiprocessing as mp
import os
import re
import shutil
import sys
import threading
import time
import traceback
from pathlib import Path

from sqlalchemy import select, update

from patopt.config import ConfigError
from patopt.io.resolver import sandbox
from patopt.jobs import prepare
from patopt.jobs.contract import COMMAND_OPTIONS
from patopt.service.db import JOBS, N_LINES, RESUMABLE, claim, make_engine, to_json, worker_name

#: seconds a job has to stop by itself after a cancel request
CANCEL_GRACE = 3.0
#: seconds between progress/heartbeat writes
FLUSH_EVERY = 0.5
_FRACTION = re.compile(r"(\d+)\s*/\s*(\d+)")
_ETA = re.compile(r"ETA\s+([0-9.]+)\s*s")


class _Progress:
    """Collects a job's progress from its callback and from what it prints on stderr."""

    def __init__(self, hide=()):
        self.hide = hide  # (path, shown as) pairs: clients do not see the server's paths
        self.lock = threading.Lock()
        self.lines = collections.deque(maxlen=N_LINES)
        self.fraction = None
        self.eta = None
        self.t0 = time.time()
        self.dirty = True

    def __call__(self, fraction, message):
        with self.lock:
            if message:
                message = str(message)
                for path, shown in self.hide:
                    message = message.replace(path, shown)
                for line in message.splitlines():
                    if line.strip():
                        self.lines.append(line.rstrip()[:300])
                        self._parse(line)
            if fraction is not None:
                self.fraction = float(min(max(fraction, 0.0), 1.0))
                self._eta()
            self.dirty = True

    def _parse(self, line):
        m = _FRACTION.search(line)
        if m and int(m.group(2)) > 0 and ("trials" in line or "ETA" in line):
            self.fraction = min(int(m.group(1)) / int(m.group(2)), 1.0)
            self._eta()
        e = _ETA.search(line)
        if e:
            self.eta = float(e.group(1))

    def _eta(self):
        if self.fraction and self.fraction > 0:
            self.eta = (time.time() - self.t0) / self.fraction * (1 - self.fraction)

    def snapshot(self):
        with self.lock:
            self.dirty = False
            return self.fraction, self.eta, list(self.lines)


class _StderrTee:
    """A text stream that feeds every line to the progress and to the job's log file."""

    def __init__(self, progress: _Progress, log):
        self.progress, self.log, self.buf = progress, log, ""

    def write(self, text):
        self.log.write(text)
        self.buf += text
        while "\n" in self.buf:
            line, self.buf = self.buf.split("\n", 1)
            self.progress(None, line)
        return len(text)

    def flush(self):
        self.log.flush()

    def isatty(self):
        return False


def _watch_parent():
    """Exit at once when the server process is gone."""

    parent = mp.parent_process()
    ppid = os.getppid()
    while True:
        time.sleep(0.5)
        if os.getppid() != ppid or (parent is not None and not parent.is_alive()):
            os._exit(0)


def worker_main(db_url: str, data_dir: str, scheduler: str | None = None):
    """The worker process's loop (the target of a spawned process)."""
    threading.Thread(target=_watch_parent, daemon=True).start()
    engine = make_engine(db_url)
    name = worker_name()
    while True:
        row = claim(engine, name)
        if row is None:
            time.sleep(0.3)
            continue
        run_job(engine, row, Path(data_dir), name, scheduler)


def job_paths(data_dir: Path, job_id: str):
    """``(input directory, output directory)`` of a job."""
    root = Path(data_dir) / "jobs" / job_id
    return root / "in", root / "out"


def _monitor(engine, job_id, mine, progress, cancel, state):
    """The monitor thread: progress and heartbeat to the database, cancel requests back."""
    cancel_seen = None
    while not state["done"]:
        time.sleep(FLUSH_EVERY)
        if state["done"]:
            return
        fraction, eta, lines = progress.snapshot()
        try:
            with engine.begin() as conn:
                conn.execute(
                    update(JOBS)
                    .where(mine)
                    .values(
                        fraction=fraction,
                        eta_seconds=eta,
                        lines=json.dumps(lines),
                        heartbeat=time.time(),
                    )
                )
                flag = conn.execute(
                    select(JOBS.c.cancel_requested).where(JOBS.c.id == job_id)
                ).scalar()
        except Exception:  # a busy database: try again at the next tick
            continue
        if flag and cancel_seen is None:
            cancel_seen = time.time()
            cancel.set()
        if cancel_seen is not None and time.time() - cancel_seen > CANCEL_GRACE:
            # the job does not stop by itself: mark it and leave
            with engine.begin() as conn:
                conn.execute(
                    update(JOBS)
                    .where(mine)
                    .values(
                        status="cancelled",
                        finished_at=time.time(),
                        lines=json.dumps(lines + ["cancelled"]),
                    )
                )
            os._exit(0)


def _execute(row, in_dir, out_dir, progress, cancel, scheduler, log):
    """Run the job in its sandbox: ``(status, result, error)``."""
    status, result, error = "failed", None, None
    try:
        options = json.loads(row["options"] or "{}")
        if scheduler and "scheduler" in COMMAND_OPTIONS.get(row["command"], ()):
            options["scheduler"] = scheduler
        config = json.loads(row["config"])
        with sandbox(in_dir):
            job = prepare(row["command"], config, base_dir=in_dir, options=options)
            result = job.execute(out_dir, progress=progress, cancel=cancel)
        status = "cancelled" if cancel.is_set() else "succeeded"
    except (ConfigError, ValueError) as exc:
        error = _hide(str(exc), in_dir, out_dir).splitlines()[0]
    except BaseException as exc:  # noqa: BLE001  (the job's failure is its result)
        error = _hide(f"{type(exc).__name__}: {exc}", in_dir, out_dir).splitlines()[0]
        log.write(traceback.format_exc())
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
    return status, result, error


def _hide(text: str, in_dir: Path, out_dir: Path) -> str:
    """``text`` with the job's folders as ``in`` and ``out`` (no server paths)."""
    for folder, shown in ((out_dir, "out"), (in_dir, "in")):
        for root in {str(folder), os.path.realpath(folder)}:
            text = text.replace(root + os.sep, "" if shown == "in" else "out/")
            text = text.replace(root, shown)
    return text


def _payload(result, in_dir, out_dir):
    """The result as JSON text with job-relative paths only (``out/...``)."""
    text = to_json(result)
    for folder, shown in ((out_dir, "out"), (in_dir, "in")):
        for root in {str(folder), os.path.realpath(folder)}:
            text = text.replace(json.dumps(root)[1:-1], shown)
    return text


def run_job(engine, row, data_dir: Path, name: str, scheduler=None):
    """Run one claimed job to its end and store the outcome."""

    job_id = row["id"]
    in_dir, out_dir = job_paths(data_dir, job_id)
    if row["command"] not in RESUMABLE and out_dir.exists():
        shutil.rmtree(out_dir)  # a fresh start (a resumed run, mc or pareto keeps its work)
    out_dir.mkdir(parents=True, exist_ok=True)
    progress = _Progress(hide=((str(out_dir), "out"), (str(in_dir), "in")))
    cancel = threading.Event()
    state = {"done": False}
    mine = (JOBS.c.id == job_id) & (JOBS.c.worker == name) & (JOBS.c.status == "running")
    watcher = threading.Thread(
        target=_monitor, args=(engine, job_id, mine, progress, cancel, state), daemon=True
    )
    watcher.start()
    log = open(out_dir.parent / "log.txt", "a")
    old_stderr = sys.stderr
    sys.stderr = _StderrTee(progress, log)
    try:
        status, result, error = _execute(row, in_dir, out_dir, progress, cancel, scheduler, log)
    finally:
        state["done"] = True
        sys.stderr = old_stderr
        log.close()
    _store(engine, mine, progress, status, result, error, in_dir, out_dir)
    watcher.join(timeout=2 * FLUSH_EVERY)


def _store(engine, mine, progress, status, result, error, in_dir, out_dir):
    """Write the job's outcome to its row."""
    fraction, eta, lines = progress.snapshot()
    if status == "succeeded":
        fraction, eta = 1.0, 0.0
    if error:
        lines.append(error)
    try:
        payload = _payload(result, in_dir, out_dir) if result is not None else None
    except (TypeError, ValueError) as exc:
        status, payload, error = "failed", None, f"result is not JSON: {exc}"
    with engine.begin() as conn:
        conn.execute(
            update(JOBS)
            .where(mine)
            .values(
                status=status,
                result=payload,
                error=error,
                fraction=fraction,
                eta_seconds=eta,
                lines=json.dumps(lines[-N_LINES:]),
                finished_at=time.time(),
                heartbeat=time.time(),
            )
        )
