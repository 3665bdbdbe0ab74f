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
import math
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
#: the same for the commands that hand back a partial result when cancelled (the best
#: order so far): writing it (tables, plot) takes longer than stopping
PARTIAL_GRACE = {"sequence": 60.0}
#: seconds between progress/heartbeat writes
FLUSH_EVERY = 0.5
#: the share of a ``sequence`` job's time each phase takes, per search round (measured
#: on configs/sequence_example.toml, effort 1, 26 blades)
#: (a round 160 s, the baselines 64 s: the random orders 16 s, then the out-of-sample
#: validation and the files); ``random`` is the random orders' part of the baselines
SEQUENCE_SHARES = {"balance": 0.02, "round": 1.0, "baselines": 0.4, "random": 0.25}
_FRACTION = re.compile(r"(\d+)\s*/\s*(\d+)")
_ETA = re.compile(r"ETA\s+([0-9.]+)\s*s")


class _Progress:
    """Collects a job's progress from its callback and from what it prints on stderr.

    The fraction shown is monotone and within [0, 1]; with ``phases`` (a
    :class:`SequencePhases`), the job's per-phase fractions become one fraction of the
    whole job and the phase is kept. The ETA is the time so far scaled by the fraction
    left (phases are weighted by their share of the work, so that is honest).
    """

    def __init__(self, hide=(), phases=None):
        self.hide = hide  # (path, shown as) pairs: clients do not see the server's paths
        self.phases = phases
        self.lock = threading.Lock()
        self.lines = collections.deque(maxlen=N_LINES)
        self.fraction = None
        self.eta = None
        self.phase = None if phases is None else phases.phase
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
            if self.phases is not None:
                fraction = self.phases(fraction, message)
                self.phase = self.phases.phase
            if fraction is not None:
                self._advance(fraction)
            self.dirty = True

    def _advance(self, fraction):
        fraction = float(min(max(fraction, 0.0), 1.0))
        if self.fraction is None or fraction > self.fraction:
            self.fraction = fraction
            self._eta()

    def _parse(self, line):
        if self.phases is not None:  # the phases say how far the job is
            return
        m = _FRACTION.search(line)
        if m and int(m.group(2)) > 0 and ("trials" in line or "ETA" in line):
            self._advance(int(m.group(1)) / int(m.group(2)))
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


_SEARCH = re.compile(r"^sequence (best|worst)(?: (\d+))?[^:]*: (\d+)\s*/\s*(\d+) evaluations")
_BASELINE = re.compile(r"^sequence random baseline: (\d+)\s*/\s*(\d+)")


class SequencePhases:
    """A ``sequence`` job's progress as one fraction: balance, best, worst, baselines.

    The search reports each round's evaluations against that round's budget (rounds of
    ``floor(effort)``, at least one) and the random baseline its orders; each phase gets
    the share of the job's time it takes (:data:`SEQUENCE_SHARES`: measured on the
    shipped example). Other messages (``replace``, ``remove``) pass their fraction on.

    Parameters
    ----------
    rounds : int
        Search rounds per extreme (``max(1, floor(effort))``).
    worst : bool
        Whether the worst order is searched too.
    """

    def __init__(self, rounds: int = 1, worst: bool = False):
        self.rounds, self.worst = max(1, int(rounds)), bool(worst)
        w = SEQUENCE_SHARES
        parts = [("balance", w["balance"]), ("best", w["round"] * self.rounds)]
        if self.worst:
            parts.append(("worst", w["round"] * self.rounds))
        parts.append(("baselines", w["baselines"]))
        total = sum(v for _, v in parts)
        self.start, acc = {}, 0.0
        for name, v in parts:
            self.start[name] = (acc / total, v / total)
            acc += v
        self.phase = "balance"

    @classmethod
    def for_job(cls, config: dict, options: dict):
        """The phases of a job from its stored config and options."""
        seq = config.get("sequence") if isinstance(config.get("sequence"), dict) else {}
        effort = seq.get("effort", 1.0)
        rounds = math.floor(effort) if isinstance(effort, (int, float)) else 1
        return cls(rounds, bool(options.get("worst")) or seq.get("worst") is True)

    def _at(self, phase, within):
        start, width = self.start[phase]
        self.phase = phase
        return start + width * min(max(within, 0.0), 1.0)

    def __call__(self, fraction, message):
        """The whole job's fraction for one report (None: no change)."""
        text = str(message or "").strip()
        m = _SEARCH.match(text)
        if m:
            phase = m.group(1) if m.group(1) in self.start else "best"
            r = int(m.group(2) or 1)
            used, budget = int(m.group(3)), int(m.group(4))
            return self._at(phase, (r - 1 + min(used / max(budget, 1), 1.0)) / self.rounds)
        m = _BASELINE.match(text)
        if m:
            done = int(m.group(1)) / max(int(m.group(2)), 1)
            return self._at("baselines", SEQUENCE_SHARES["random"] * done)
        if text.startswith("sequence (exact)"):
            self.phase = "best"  # enumeration: the count of orders, not a fraction
            return None
        if text.startswith("sequence: wrote"):
            self.phase = "done"
            return 1.0
        if text.startswith("sequence:"):  # the balance search is done
            return self._at("balance", 1.0)
        if text.startswith(("replace", "remove")):  # a spare exchange: its own fractions
            self.phase = text.split(":", 1)[0].split()[0]
        return fraction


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


def _monitor(engine, job_id, mine, progress, cancel, state, grace=CANCEL_GRACE):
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
                        phase=progress.phase,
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
        if cancel_seen is not None and time.time() - cancel_seen > grace:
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
    phases = None
    if row["command"] == "sequence":
        config, options = json.loads(row["config"]), json.loads(row["options"] or "{}")
        phases = SequencePhases.for_job(config, options)
    progress = _Progress(hide=((str(out_dir), "out"), (str(in_dir), "in")), phases=phases)
    cancel = threading.Event()
    state = {"done": False}
    mine = (JOBS.c.id == job_id) & (JOBS.c.worker == name) & (JOBS.c.status == "running")
    grace = PARTIAL_GRACE.get(row["command"], CANCEL_GRACE)
    watcher = threading.Thread(
        target=_monitor, args=(engine, job_id, mine, progress, cancel, state, grace), daemon=True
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
    elif progress.phases is not None:
        progress.phase = status  # not "done": a cancelled job's result is partial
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
                phase=progress.phase,
                lines=json.dumps(lines[-N_LINES:]),
                finished_at=time.time(),
                heartbeat=time.time(),
            )
        )
