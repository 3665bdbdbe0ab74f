"""The job table and the queue: SQLAlchemy 2 over SQLite (embedded) or PostgreSQL.

One row per job. The queue is the set of ``queued`` rows; a worker claims the oldest one
with a single compare-and-set ``UPDATE ... WHERE id = ? AND status = 'queued'``, so two
workers (or two servers on one PostgreSQL database) never run the same job.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import socket
import time
import uuid

from sqlalchemy import (
    Boolean,
    Float,
    Integer,
    String,
    Text,
    create_engine,
    event,
    inspect,
    select,
    text,
    update,
)
from sqlalchemy.engine import URL, make_url
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

#: every status a job can have (the API contract)
STATUSES = ("queued", "running", "succeeded", "failed", "cancelled", "interrupted")
FINISHED = ("succeeded", "failed", "cancelled")
#: progress lines kept per job
N_LINES = 20
#: the longest job label (characters)
LABEL_CHARS = 100
#: a running job whose worker has not written for this long is dead [s]
STALE_SECONDS = 60.0


class Base(DeclarativeBase):
    pass


class JobRow(Base):
    """A job: its command, config, options, state, progress and result."""

    __tablename__ = "patopt_jobs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    command: Mapped[str] = mapped_column(String(64), index=True)
    status: Mapped[str] = mapped_column(String(16), index=True)
    config: Mapped[str] = mapped_column(Text)  # the parsed config as JSON
    options: Mapped[str] = mapped_column(Text, default="{}")
    idempotency_key: Mapped[str | None] = mapped_column(String(200), unique=True, nullable=True)
    request_digest: Mapped[str | None] = mapped_column(String(64), nullable=True)
    created_at: Mapped[float] = mapped_column(Float, index=True)
    started_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    finished_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    fraction: Mapped[float | None] = mapped_column(Float, nullable=True)
    eta_seconds: Mapped[float | None] = mapped_column(Float, nullable=True)
    lines: Mapped[str] = mapped_column(Text, default="[]")
    result: Mapped[str | None] = mapped_column(Text, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    worker: Mapped[str | None] = mapped_column(String(120), nullable=True)
    heartbeat: Mapped[float | None] = mapped_column(Float, nullable=True)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    #: the client's name for the job (a disc or engine serial), shown and searched
    label: Mapped[str | None] = mapped_column(String(LABEL_CHARS), nullable=True, index=True)
    #: the job's inputs as JSON: ``{"config": name or null, "files": [name, ...]}``
    inputs: Mapped[str | None] = mapped_column(Text, nullable=True)
    #: the phase the job reports (sequence: balance, best, worst, baselines)
    phase: Mapped[str | None] = mapped_column(String(32), nullable=True)


JOBS = JobRow.__table__


def database_url(database: str | None, data_dir) -> URL:
    """The SQLAlchemy URL: ``database`` if given, else SQLite ``jobs.db`` under ``data_dir``."""
    if database:
        url = make_url(database)
        if url.drivername in ("postgres", "postgresql"):
            # a bare postgresql:// means psycopg (3) in SQLAlchemy 2.1; the serve extra
            # installs psycopg2-binary, so use it unless psycopg is there

            if importlib.util.find_spec("psycopg") is None:
                url = url.set(drivername="postgresql+psycopg2")
        return url
    return URL.create("sqlite", database=str(os.path.join(os.path.abspath(data_dir), "jobs.db")))


def make_engine(url):
    """An engine; SQLite gets WAL mode and a busy timeout (several processes share it)."""
    url = make_url(url) if isinstance(url, str) else url
    if url.get_backend_name() == "sqlite":
        engine = create_engine(url, connect_args={"timeout": 30, "check_same_thread": False})

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, record):
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()

        return engine
    # no pre-ping (a round trip per request); recycle idle connections instead
    return create_engine(url, pool_recycle=300, pool_size=10, max_overflow=20)


def create_schema(engine):
    """Create the job table, or add the columns a table from an older version lacks."""
    Base.metadata.create_all(engine)
    have = {c["name"] for c in inspect(engine).get_columns(JOBS.name)}
    missing = [c for c in JOBS.columns if c.name not in have]
    if not missing:
        return
    for col in missing:  # all of them nullable (added after the first release)
        kind = col.type.compile(dialect=engine.dialect)
        try:
            with engine.begin() as conn:
                conn.execute(text(f"ALTER TABLE {JOBS.name} ADD COLUMN {col.name} {kind}"))
        except Exception:  # another server added it meanwhile
            if col.name not in {c["name"] for c in inspect(engine).get_columns(JOBS.name)}:
                raise


def new_id() -> str:
    return uuid.uuid4().hex


def worker_name() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def to_json(value) -> str:
    """JSON text with NaN and infinities as null (the API speaks strict JSON)."""
    return json.dumps(clean(value), default=str, allow_nan=False)


def clean(value):
    """Replace non-finite floats by None, recursively (what the API returns)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "item") and hasattr(value, "dtype"):  # a NumPy scalar
        return clean(value.item())
    return value


def claim(engine, worker: str):
    """Claim the oldest queued job for ``worker``; return its row (a mapping) or None.

    None means every queued job is gone or being claimed by another worker, never that
    this one lost a race: on PostgreSQL the row is locked with ``FOR UPDATE SKIP LOCKED``
    (a racing worker takes the next one); elsewhere a lost race (the update finds the job
    no longer queued) is retried, and each retry means another worker claimed a job, so
    the loop ends.
    """
    queued = select(JOBS.c.id).where(JOBS.c.status == "queued")
    while True:
        with engine.begin() as conn:
            row = conn.execute(
                queued.order_by(JOBS.c.created_at).limit(1).with_for_update(skip_locked=True)
            ).first()
            if row is None:
                # FOR UPDATE re-checks a row another worker has just claimed and, under
                # LIMIT 1, may then return nothing though later jobs are queued: look again
                if conn.execute(queued.limit(1)).first() is None:
                    return None
                continue
            now = time.time()
            done = conn.execute(
                update(JOBS)
                .where(JOBS.c.id == row.id, JOBS.c.status == "queued")
                .values(
                    status="running",
                    worker=worker,
                    heartbeat=now,
                    started_at=now,
                    attempts=JOBS.c.attempts + 1,
                )
            )
            if done.rowcount == 1:
                return conn.execute(select(JOBS).where(JOBS.c.id == row.id)).mappings().first()


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` on this host is alive (a zombie counts as dead)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        return state not in ("Z", "X")
    except FileNotFoundError:
        return False
    except OSError:
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: Commands that continue from their job folder after a restart: ``run`` from its study
#: storage, ``mc`` and ``pareto`` from their checkpoints (finished ranges, generations).
RESUMABLE = ("run", "mc", "pareto")
#: A dead worker's job is requeued at most until it has been claimed this many times;
#: after that it becomes ``interrupted`` (a job that kills its worker must not loop).
MAX_ATTEMPTS = 5


def recover(engine, alive_workers=(), now=None) -> list:
    """Jobs left ``running`` by a dead worker: resumable jobs (:data:`RESUMABLE`) are
    requeued while they have been claimed fewer than :data:`MAX_ATTEMPTS` times, the
    others become ``interrupted``.

    A worker is dead when it ran on this host and its process is gone, or when it has not
    written for :data:`STALE_SECONDS`. ``alive_workers`` are names known to be alive.

    Returns
    -------
    list of (id, new_status)
    """
    now = time.time() if now is None else now
    host = socket.gethostname()
    changed = []
    with engine.begin() as conn:
        rows = conn.execute(
            select(
                JOBS.c.id, JOBS.c.command, JOBS.c.worker, JOBS.c.heartbeat, JOBS.c.attempts
            ).where(JOBS.c.status == "running")
        ).all()
    for r in rows:
        if r.worker in alive_workers:
            continue
        whost, _, wpid = (r.worker or ":").rpartition(":")
        dead = (r.heartbeat or 0) < now - STALE_SECONDS
        if not dead and whost == host and wpid.isdigit():
            dead = not pid_alive(int(wpid))
        if not dead:
            continue
        resumable = r.command in RESUMABLE
        new = "queued" if resumable and (r.attempts or 0) < MAX_ATTEMPTS else "interrupted"
        values = {"status": new, "worker": None}
        if new == "interrupted":
            values["finished_at"] = now
            values["error"] = (
                f"the worker died {r.attempts} times while running this job; resubmit it "
                "once the cause is fixed (it resumes from its finished work)"
                if resumable
                else "the worker died while the job was running; resubmit it"
            )
        with engine.begin() as conn:
            res = conn.execute(
                update(JOBS)
                .where(JOBS.c.id == r.id, JOBS.c.status == "running", JOBS.c.worker == r.worker)
                .values(**values)
            )
        if res.rowcount == 1:
            changed.append((r.id, new))
    return changed
