"""The HTTP API (FastAPI) and the web page.

Routes under ``/api/v1`` (see the README's "Running the service" for the table); the
OpenAPI description is at ``/openapi.json`` and browsable at ``/docs``.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from fastapi import FastAPI, File, Form, Header, HTTPException, Query, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field
from sqlalchemy import delete, func, insert, or_, select, update
from sqlalchemy.exc import IntegrityError

from patopt import __version__
from patopt.config import ConfigError, tomllib
from patopt.io.resolver import sandbox
from patopt.jobs import COMMANDS, prepare
from patopt.service.db import JOBS, LABEL_CHARS, STATUSES, new_id
from patopt.service.inputs import (
    FILE_OPTIONS,
    check_file_name,
    check_file_names,
    check_idempotency_key,
    check_label,
    decode_files,
    job_options,
    parse_config_input,
    sanitize_config,
    server_config,
)
from patopt.service.worker import job_paths

STATIC = Path(__file__).parent / "static"
#: the most jobs one page of the jobs list holds
MAX_PAGE = 10_000
JSON = "application/json"


@dataclass
class Settings:
    """What the app needs: the database engine, the data directory and the limits."""

    engine: Any
    data_dir: Path
    token: str | None = None
    max_request_bytes: int = 20_000_000
    configs_dir: Path | None = None
    workers: int = 0
    #: host names the Host header may carry (None: not checked; ``serve`` sets them)
    allowed_hosts: frozenset | None = None


class SubmitRequest(BaseModel):
    """A job: a command, its config (TOML text or a table) and its input files."""

    command: str = Field(examples=["evaluate"])
    config: str | dict[str, Any] | None = Field(
        default=None, description="TOML text or the same structure as JSON"
    )
    server_config: str | None = Field(
        default=None,
        description="instead of config: the name of one of the server's configs "
        "(GET /api/v1/configs), e.g. sequence_example.toml",
    )
    files: dict[str, str | dict[str, str]] = Field(
        default_factory=dict,
        description='name -> text, or name -> {"base64": "..."} for binary files (.npy)',
    )
    options: dict[str, Any] = Field(
        default_factory=dict,
        description="the CLI's flags by name (n_trials, workers, worst, ...); the file flags "
        "map to the fixed keys deviations.csv, blades.csv, spares.csv",
    )
    label: str | None = Field(
        default=None,
        description=f"the job's name in the jobs list, e.g. the disc or engine serial (at most "
        f"{LABEL_CHARS} characters, no control characters)",
        examples=["disc 4711-B"],
    )
    file_names: dict[str, str] = Field(
        default_factory=dict,
        description="the uploaded files' own names, by key, shown in the jobs list and on "
        'the build sheet: {"blades.csv": "disc4711_blades.csv"}',
    )


class _Limits:
    """ASGI middleware: bearer token on the API and a size limit on every request body."""

    def __init__(self, app, settings: Settings):
        self.app, self.settings = app, settings

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        path = scope.get("path", "")
        s = self.settings
        if s.token is not None and path.startswith("/api/"):
            given = ""
            for k, v in scope.get("headers", []):
                if k == b"authorization":
                    given = v.decode("latin-1")
            scheme, _, token = given.partition(" ")
            ok = scheme.lower() == "bearer" and hmac.compare_digest(
                token.strip().encode(), s.token.encode()
            )
            if not ok:
                resp = JSONResponse(
                    {"detail": "missing or wrong bearer token (Authorization: Bearer ...)"},
                    status_code=401,
                    headers={"WWW-Authenticate": "Bearer"},
                )
                return await resp(scope, receive, send)
        limit = s.max_request_bytes
        too_big = JSONResponse(
            {"detail": f"request body larger than the limit of {limit} bytes"}, status_code=413
        )
        for k, v in scope.get("headers", []):
            if k == b"content-length" and v.isdigit() and int(v) > limit:
                return await too_big(scope, receive, send)
        if scope.get("method") not in ("POST", "PUT", "PATCH"):
            return await self.app(scope, receive, send)
        # read (at most limit + 1 bytes of) the body, then replay it to the app
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            size += len(body)
            if size > limit:
                return await too_big(scope, receive, send)
            chunks.append(body)
            more = message.get("more_body", False)
        data = b"".join(chunks)
        if _too_deep(scope, data):
            resp = JSONResponse({"detail": "body: JSON nested too deeply"}, status_code=422)
            return await resp(scope, receive, send)
        sent = False

        async def replay():
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": data, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)


def _too_deep(scope, data: bytes) -> bool:
    """A JSON body nested beyond what the parser can take (a 422, never a 500)."""
    for k, v in scope.get("headers", []):
        if k == b"content-type" and b"json" in v:
            try:
                json.loads(data)
            except RecursionError:
                return True
            except ValueError:
                return False
    return False


def _header(scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", []):
        if k == name:
            return v.decode("latin-1")
    return None


def _hostname(host: str) -> str:
    """The name of a Host header without its port (``[::1]:8000`` -> ``::1``)."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1:].split("]", 1)[0]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


class _SameOrigin:
    """ASGI middleware against cross-site requests and DNS rebinding.

    - The ``Host`` header must name one of ``settings.allowed_hosts`` (the bind address,
      localhost and ``--allowed-host``): a page on a rebound name is refused (421).
    - In no-token mode a state-changing request (POST, PUT, PATCH, DELETE) whose
      ``Origin`` (or, without one, ``Referer``) is not the server's own is refused (403).
      Clients that send neither (curl, scripts) are served.
    """

    def __init__(self, app, settings: Settings):
        self.app, self.settings = app, settings

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        host = _header(scope, b"host") or ""
        allowed = self.settings.allowed_hosts
        if allowed is not None and _hostname(host) not in allowed:
            resp = JSONResponse(
                {
                    "detail": f"Host {host[:100]!r} is not a name of this server; start it "
                    "with --allowed-host NAME to answer to that name"
                },
                status_code=421,
            )
            return await resp(scope, receive, send)
        if self.settings.token is None and scope.get("method") in _CHANGING:
            origin = _header(scope, b"origin") or _header(scope, b"referer")
            if origin is not None and _netloc(origin) != host.lower():
                resp = JSONResponse(
                    {
                        "detail": "Origin: not this server's own page; without a token "
                        "(--token-file) only the server's page may submit or change jobs"
                    },
                    status_code=403,
                )
                return await resp(scope, receive, send)
        return await self.app(scope, receive, send)


_CHANGING = ("POST", "PUT", "PATCH", "DELETE")


def _netloc(url: str) -> str:
    try:
        return urlsplit(url).netloc.lower()
    except ValueError:
        return ""


#: phases whose ETA is an upper bound: a search may converge before its budget
SEARCH_PHASES = ("best", "worst")


def _progress(row) -> dict:
    return {
        "fraction": row.fraction,
        "eta_seconds": row.eta_seconds,
        "eta_kind": "at_most" if row.phase in SEARCH_PHASES else "estimate",
        "phase": row.phase,
        "lines": json.loads(row.lines or "[]"),
    }


def _summary(row) -> dict:
    return {
        "id": row.id,
        "command": row.command,
        "status": row.status,
        "progress": _progress(row),
        "error": row.error,
        "created_at": row.created_at,
        "started_at": row.started_at,
        "finished_at": row.finished_at,
        "attempts": row.attempts,
        "worker": row.worker,
        "label": row.label,
        "inputs": json.loads(row.inputs) if row.inputs else None,
        # a cancelled (or failed) job that handed back what it had: the best so far
        "partial": row.status != "succeeded" and row.result is not None,
    }


def _digest(body: SubmitRequest) -> str:
    text = json.dumps(body.model_dump(), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class _Context:
    """What the routes share: the settings, the database and the job folders."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.engine = settings.engine
        self.data_dir = Path(settings.data_dir)

    def row(self, job_id: str):
        with self.engine.connect() as conn:
            row = conn.execute(select(JOBS).where(JOBS.c.id == job_id)).first()
        if row is None:
            raise HTTPException(404, f"job {job_id!r} not found")
        return row

    def hide(self, text: str, in_dir: Path) -> str:
        """A message without the server's paths (job-relative names only)."""
        for root in {str(in_dir), os.path.realpath(in_dir)}:
            text = text.replace(root + os.sep, "").replace(root, "in")
        return text.replace(str(self.data_dir), "data")


def _fail(exc) -> HTTPException:
    return HTTPException(422, str(exc).splitlines()[0] if str(exc) else repr(exc))


def create_app(settings: Settings) -> FastAPI:
    """The FastAPI application over ``settings``' database and data directory."""

    app = FastAPI(
        title="patopt service",
        version=__version__,
        description="Queue patopt commands (evaluate, run, study, pareto, mc, sequence, ...) "
        "as jobs, follow their progress and fetch their results.",
        docs_url=None,
        redoc_url=None,
    )
    ctx = _Context(settings)

    @app.exception_handler(RequestValidationError)
    async def _validation(request, exc):
        errs = exc.errors()
        first = errs[0] if errs else {}
        loc = ".".join(str(p) for p in first.get("loc", ()) if p != "body") or "body"
        return JSONResponse({"detail": f"{loc}: {first.get('msg', 'invalid')}"}, 422)

    _submit_routes(app, ctx)
    _list_routes(app, ctx)
    _job_routes(app, ctx)
    _file_routes(app, ctx)
    _server_routes(app, ctx)
    _docs_routes(app)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    app.add_middleware(_Limits, settings=settings)
    app.add_middleware(_SameOrigin, settings=settings)
    return app


# -- submitting ------------------------------------------------------------------------


def _submit_routes(app, ctx: _Context):
    @app.post("/api/v1/jobs", status_code=201, tags=["jobs"], summary="Submit a job")
    def submit(
        body: SubmitRequest,
        idempotency_key: str | None = Header(default=None),
    ):
        """Validate the job as the CLI would (422 with its one-line message), store its
        files in its own directory and queue it. With an ``Idempotency-Key`` header, a
        repeated request answers the first job's id."""
        return _submit(ctx, body, idempotency_key)

    @app.post("/api/v1/jobs/form", status_code=201, tags=["jobs"], summary="Submit a form")
    async def submit_form(
        command: str = Form(),
        config: str | None = Form(default=None),
        server_config: str | None = Form(default=None),
        options: str = Form(default="{}"),
        files: list[UploadFile] = File(default_factory=list),  # noqa: B008
        label: str | None = Form(default=None),
        idempotency_key: str | None = Header(default=None),
    ):
        """The same as ``POST /jobs`` from a multipart form (``curl -F command=evaluate
        -F config=@x.toml -F files=@deviations.csv``): files keep their file names, the
        options are JSON text."""
        try:
            opts = json.loads(options)
        except (json.JSONDecodeError, RecursionError):
            raise HTTPException(422, "options: not valid JSON") from None
        if not isinstance(opts, dict):
            raise HTTPException(422, "options: must be a JSON object of option name -> value")
        uploads = {}
        for f in files:
            content = await f.read()
            try:
                uploads[f.filename] = content.decode()
            except UnicodeDecodeError:
                uploads[f.filename] = {"base64": base64.b64encode(content).decode()}
        body = SubmitRequest(
            command=command,
            config=config,
            server_config=server_config,
            files=uploads,
            options=opts,
            label=label,
        )
        return await run_in_threadpool(_submit, ctx, body, idempotency_key)


def _earlier_job(ctx: _Context, idempotency_key, digest):
    """The id of the job an earlier request with this Idempotency-Key made, or None."""
    if not idempotency_key:
        return None
    with ctx.engine.connect() as conn:
        old = conn.execute(
            select(JOBS.c.id, JOBS.c.request_digest).where(
                JOBS.c.idempotency_key == idempotency_key
            )
        ).first()
    if old is not None and old.request_digest != digest:
        raise HTTPException(422, "Idempotency-Key: already used for a different request")
    return None if old is None else old.id


def _request_parts(ctx: _Context, body: SubmitRequest):
    """``(config table, files, options)`` of a request, checked (ConfigError if bad)."""
    if body.command not in COMMANDS:
        raise ConfigError(f"command: got {body.command!r}; allowed: {', '.join(sorted(COMMANDS))}")
    files = decode_files(body.files)
    if (body.config is None) == (body.server_config is None):
        raise ConfigError("config: give either config or server_config")
    if body.server_config is not None:
        raw, extra = server_config(body.server_config, ctx.settings.configs_dir)
        files = {**extra, **files}
    else:
        raw = parse_config_input(body.config)
    raw = sanitize_config(raw)
    options = job_options(body.command, body.options, files)
    names = check_file_names(body.file_names, body.files)
    inputs = {
        "config": body.server_config,
        "files": {name: names.get(name, name) for name in sorted(body.files)},
    }
    return raw, files, options, inputs


def _submit(ctx: _Context, body: SubmitRequest, idempotency_key):
    try:
        idempotency_key = check_idempotency_key(idempotency_key)
        body.label = check_label(body.label, limit=LABEL_CHARS)
    except ConfigError as exc:
        raise _fail(exc) from None
    digest = _digest(body)
    earlier = _earlier_job(ctx, idempotency_key, digest)
    if earlier is not None:
        return {"id": earlier}
    try:
        raw, files, options, inputs = _request_parts(ctx, body)
    except ConfigError as exc:
        raise _fail(exc) from None
    job_id = new_id()
    in_dir, _ = job_paths(ctx.data_dir, job_id)
    in_dir.mkdir(parents=True)
    try:
        for name, content in files.items():
            (in_dir / name).write_bytes(content)
        try:
            with sandbox(in_dir, ctx.settings.max_request_bytes):
                prepare(body.command, raw, base_dir=in_dir, options=options)
        except (ConfigError, ValueError) as exc:
            raise HTTPException(422, ctx.hide(str(exc), in_dir).splitlines()[0]) from None
        except HTTPException:
            raise
        except Exception as exc:  # a check that broke on extreme input: still the input's
            print(f"patopt serve: validating a {body.command} job: {exc!r}", file=sys.stderr)
            raise HTTPException(
                422,
                "config: the inputs could not be validated (values out of the range that can "
                f"be computed?): {type(exc).__name__}",
            ) from None
        job = {"raw": raw, "options": options, "inputs": inputs}
        return {"id": _insert(ctx, job_id, body, job, idempotency_key, digest)}
    except BaseException:
        shutil.rmtree(in_dir.parent, ignore_errors=True)
        raise


def _insert(ctx: _Context, job_id, body, job: dict, idempotency_key, digest) -> str:
    """Queue the job; the id of the job stored (the first one if its key raced)."""
    try:
        with ctx.engine.begin() as conn:
            conn.execute(
                insert(JOBS).values(
                    id=job_id,
                    command=body.command,
                    status="queued",
                    config=json.dumps(job["raw"], default=str),
                    options=json.dumps(job["options"]),
                    label=body.label,
                    inputs=json.dumps(job["inputs"], ensure_ascii=False),
                    idempotency_key=idempotency_key or None,
                    request_digest=digest,
                    created_at=time.time(),
                    lines="[]",
                    cancel_requested=False,
                    attempts=0,
                )
            )
    except IntegrityError:
        # the same Idempotency-Key raced with this request: answer the first job
        with ctx.engine.connect() as conn:
            old = conn.execute(
                select(JOBS.c.id).where(JOBS.c.idempotency_key == idempotency_key)
            ).first()
        if old is None:
            raise
        shutil.rmtree(job_paths(ctx.data_dir, job_id)[0].parent, ignore_errors=True)
        return old.id
    return job_id


# -- jobs ------------------------------------------------------------------------------


def _matches(q: str):
    """Jobs whose label, id, command or inputs contain ``q`` (case-insensitive)."""
    pattern = q.lower().replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    cols = (JOBS.c.label, JOBS.c.id, JOBS.c.command, JOBS.c.inputs)
    return or_(*(func.lower(func.coalesce(c, "")).like(f"%{pattern}%", escape="\\") for c in cols))


def _list_routes(app, ctx: _Context):
    @app.get("/api/v1/jobs", tags=["jobs"], summary="List jobs")
    def list_jobs(
        command: str | None = None,
        status: str | None = Query(default=None, description=" | ".join(STATUSES)),
        q: str | None = Query(
            default=None,
            max_length=LABEL_CHARS,
            description="only jobs whose label, id, command or input file names contain this "
            "text (case-insensitive)",
        ),
        limit: int = Query(default=200, ge=1, le=MAX_PAGE, description="jobs per page"),
        offset: int = Query(default=0, ge=0, le=10**9, description="jobs to skip (newest first)"),
    ):
        """The newest jobs first, a page at a time: ``total`` is the number of jobs that
        match, ``next_offset`` the offset of the next page (None on the last)."""
        if status is not None and status not in STATUSES:
            raise HTTPException(422, f"status: got {status!r}; allowed: {', '.join(STATUSES)}")
        try:
            q = check_label(q, "q", limit=LABEL_CHARS)
        except ConfigError as exc:
            raise _fail(exc) from None
        where = []
        if command:
            where.append(JOBS.c.command == command)
        if status:
            where.append(JOBS.c.status == status)
        if q:
            where.append(_matches(q))
        page = (
            select(JOBS)
            .where(*where)
            .order_by(JOBS.c.created_at.desc(), JOBS.c.id)
            .limit(limit)
            .offset(offset)
        )
        with ctx.engine.connect() as conn:
            rows = conn.execute(page).all()
            total = conn.execute(select(func.count()).select_from(JOBS).where(*where)).scalar()
            counts = dict(
                conn.execute(select(JOBS.c.status, func.count()).group_by(JOBS.c.status)).all()
            )
        more = offset + len(rows) < total
        return {
            "jobs": [_summary(r) for r in rows],
            "counts": counts,
            "total": total,
            "limit": limit,
            "offset": offset,
            "next_offset": offset + len(rows) if more else None,
        }


def _job_routes(app, ctx: _Context):
    @app.get("/api/v1/jobs/{job_id}", tags=["jobs"], summary="A job with its result")
    def get_job(job_id: str):
        row = ctx.row(job_id)
        out = _summary(row)
        out["options"] = json.loads(row.options or "{}")
        # the stored result is already strict JSON text: splice it in, do not re-encode
        head = json.dumps(out, allow_nan=False)[:-1]
        return Response(f'{head}, "result": {row.result or "null"}}}', media_type=JSON)

    @app.get("/api/v1/jobs/{job_id}/progress", tags=["jobs"], summary="Status and progress")
    def get_progress(job_id: str):
        row = ctx.row(job_id)
        body = {"id": row.id, "status": row.status, **_progress(row)}
        return Response(json.dumps(body, allow_nan=False), media_type=JSON)

    @app.post("/api/v1/jobs/{job_id}/cancel", tags=["jobs"], summary="Cancel a job")
    def cancel(job_id: str):
        """A queued job is cancelled at once; a running one stops at its next safe point
        (or within a few seconds)."""
        ctx.row(job_id)
        with ctx.engine.begin() as conn:
            conn.execute(
                update(JOBS)
                .where(JOBS.c.id == job_id, JOBS.c.status == "queued")
                .values(status="cancelled", finished_at=time.time(), cancel_requested=True)
            )
            conn.execute(
                update(JOBS)
                .where(JOBS.c.id == job_id, JOBS.c.status == "running")
                .values(cancel_requested=True)
            )
        row = ctx.row(job_id)
        return {"id": job_id, "status": row.status, "cancel_requested": row.cancel_requested}

    @app.delete("/api/v1/jobs/{job_id}", status_code=204, tags=["jobs"], summary="Delete a job")
    def delete_job(job_id: str):
        row = ctx.row(job_id)
        if row.status == "running":
            raise HTTPException(409, f"job {job_id} is running; cancel it first")
        with ctx.engine.begin() as conn:
            n = conn.execute(
                delete(JOBS).where(JOBS.c.id == job_id, JOBS.c.status != "running")
            ).rowcount
        if not n:  # a worker claimed it meanwhile
            raise HTTPException(409, f"job {job_id} is running; cancel it first")
        shutil.rmtree(job_paths(ctx.data_dir, job_id)[0].parent, ignore_errors=True)
        return Response(status_code=204)

    _resubmit_routes(app, ctx)


def _requeue(conn, job_id):
    return conn.execute(
        update(JOBS)
        .where(JOBS.c.id == job_id, JOBS.c.status.in_(("interrupted", "cancelled")))
        .values(
            status="queued",
            cancel_requested=False,
            error=None,
            fraction=None,
            eta_seconds=None,
            finished_at=None,
            result=None,
            worker=None,
            lines="[]",
        )
    ).rowcount


def _resubmit_routes(app, ctx: _Context):
    @app.post("/api/v1/jobs/resubmit", tags=["jobs"], summary="Requeue all interrupted jobs")
    def resubmit_all():
        with ctx.engine.begin() as conn:
            ids = [
                r.id for r in conn.execute(select(JOBS.c.id).where(JOBS.c.status == "interrupted"))
            ]
            ids = [i for i in ids if _requeue(conn, i)]
        return {"ids": ids}

    @app.post("/api/v1/jobs/{job_id}/resubmit", tags=["jobs"], summary="Requeue a job")
    def resubmit(job_id: str):
        """An interrupted (or cancelled) job goes back to the queue with its config and
        files."""
        row = ctx.row(job_id)
        with ctx.engine.begin() as conn:
            n = _requeue(conn, job_id)
        if not n:
            raise HTTPException(
                409, f"job {job_id} is {row.status}; only interrupted or cancelled jobs resubmit"
            )
        return {"id": job_id, "status": "queued"}


# -- result files ----------------------------------------------------------------------

#: what a job folder holds that is not a result: locks, temporaries, databases
_NOT_RESULTS = (".db", ".db-wal", ".db-shm", ".tmp", ".lock")


def _is_result(rel: Path) -> bool:
    """A file clients may download: no hidden part (staging, checkpoints), no lock."""
    return not any(p.startswith(".") for p in rel.parts) and not rel.name.endswith(_NOT_RESULTS)


def _files(ctx: _Context, job_id: str) -> list:
    _, out_dir = job_paths(ctx.data_dir, job_id)
    if not out_dir.is_dir():
        return []
    return [
        {"name": p.relative_to(out_dir).as_posix(), "bytes": p.stat().st_size}
        for p in sorted(out_dir.rglob("*"))
        if p.is_file() and _is_result(p.relative_to(out_dir))
    ]


#: the most of a job's log the log route returns, in bytes (its end)
LOG_BYTES = 1_000_000


def _file_routes(app, ctx: _Context):
    @app.get("/api/v1/jobs/{job_id}/results", tags=["results"], summary="Result and files")
    def get_results(job_id: str):
        row = ctx.row(job_id)
        return {
            "id": row.id,
            "status": row.status,
            "result": json.loads(row.result) if row.result else None,
            "files": _files(ctx, job_id),
        }

    @app.get("/api/v1/jobs/{job_id}/files", tags=["results"], summary="The result files")
    def list_files(job_id: str):
        ctx.row(job_id)
        return {"files": _files(ctx, job_id)}

    @app.get("/api/v1/jobs/{job_id}/files/{name:path}", tags=["results"], summary="A file")
    def get_file(job_id: str, name: str):
        ctx.row(job_id)
        parts = name.split("/")
        try:
            for part in parts:
                check_file_name(part, "name")
        except ConfigError as exc:
            raise _fail(exc) from None
        _, out_dir = job_paths(ctx.data_dir, job_id)
        path = out_dir.joinpath(*parts)
        if (
            not _is_result(Path(*parts))
            or not path.is_file()
            or out_dir.resolve() not in path.resolve().parents
        ):
            raise HTTPException(404, f"job {job_id}: no result file {name!r}")
        return FileResponse(path)

    @app.get("/api/v1/jobs/{job_id}/log", tags=["results"], summary="The job's log")
    def get_log(job_id: str):
        """What the job wrote on standard error (its last megabyte), as plain text."""
        ctx.row(job_id)
        in_dir, out_dir = job_paths(ctx.data_dir, job_id)
        path = out_dir.parent / "log.txt"
        if not path.is_file():
            return PlainTextResponse("")
        with open(path, "rb") as fh:
            fh.seek(max(path.stat().st_size - LOG_BYTES, 0))
            text = fh.read().decode("utf-8", errors="replace")
        text = text.replace(str(out_dir), "out")
        return PlainTextResponse(ctx.hide(text, in_dir))


# -- the server ------------------------------------------------------------------------


def _server_routes(app, ctx: _Context):
    settings = ctx.settings

    @app.get("/api/v1/commands", tags=["server"], summary="The commands a job can run")
    def commands():

        return {"commands": sorted(COMMANDS), "file_keys": FILE_OPTIONS}

    def _configs() -> list:
        d = settings.configs_dir
        return sorted(p.name for p in d.glob("*.toml")) if d and d.is_dir() else []

    @app.get("/api/v1/configs", tags=["server"], summary="The server's example configs")
    def configs(
        command: str | None = Query(
            default=None,
            description="only the configs this command can run: sequence needs a [sequence] "
            "section with a balance_limit",
        ),
    ):
        """The configs' names and, in ``details``, what each sets up: for sequencing the
        balance limit and its moment-weight unit (shown before submitting)."""
        if command is not None and command not in COMMANDS:
            raise HTTPException(
                422, f"command: got {command[:40]!r}; allowed: {', '.join(sorted(COMMANDS))}"
            )
        details = [_config_details(settings.configs_dir / name) for name in _configs()]
        if command == "sequence":
            details = [d for d in details if d["sequence"] and d["sequence"]["balance_limit"]]
        return {"configs": [d["name"] for d in details], "details": details}

    @app.get("/api/v1/configs/{name}", tags=["server"], summary="One config's TOML text")
    def config_text(name: str):
        if name not in _configs():
            raise HTTPException(404, f"no config {name!r}; have: {', '.join(_configs())}")
        return PlainTextResponse((settings.configs_dir / name).read_text())

    @app.get("/api/v1/health", tags=["server"], summary="Is the server up")
    def health():
        with ctx.engine.connect() as conn:
            counts = dict(
                conn.execute(select(JOBS.c.status, func.count()).group_by(JOBS.c.status)).all()
            )
        return {"status": "ok", "workers": settings.workers, "jobs": counts}

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html")


def _config_details(path: Path) -> dict:
    """A server config's name, title and ``[sequence]`` balance limit and unit."""
    out = {"name": path.name, "sequence": None, "n_blades": None}
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return out
    model = raw.get("model") if isinstance(raw.get("model"), dict) else {}
    if isinstance(model.get("n_blades"), int):
        out["n_blades"] = model["n_blades"]
    seq = raw.get("sequence")
    if isinstance(seq, dict):
        limit = seq.get("balance_limit")
        out["sequence"] = {
            "balance_limit": limit if isinstance(limit, (int, float)) and limit > 0 else None,
            "moment_weight_unit": str(seq.get("moment_weight_unit", "g*mm")),
        }
    return out


def _docs_routes(app):
    """``/docs``: Swagger UI from the ``swagger-ui-bundle`` package (no CDN), with an
    Authorize button for the bearer token."""
    from fastapi.openapi.docs import get_swagger_ui_html
    from fastapi.openapi.utils import get_openapi

    try:
        from swagger_ui_bundle import swagger_ui_path
    except ImportError:  # pragma: no cover  (the serve extra brings it)
        swagger_ui_path = None
    if swagger_ui_path is not None:
        app.mount("/docs-assets", StaticFiles(directory=swagger_ui_path), name="docs-assets")

    def openapi():
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            schema.setdefault("components", {})["securitySchemes"] = {
                "bearer": {"type": "http", "scheme": "bearer"}
            }
            schema["security"] = [{"bearer": []}, {}]
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi

    @app.get("/docs", include_in_schema=False)
    def docs():
        if swagger_ui_path is None:
            return PlainTextResponse(
                "the API docs need swagger-ui-bundle: pip install 'patopt[serve]'; the "
                "OpenAPI description is at /openapi.json"
            )
        return get_swagger_ui_html(
            openapi_url="/openapi.json",
            title="patopt service - API",
            swagger_js_url="/docs-assets/swagger-ui-bundle.js",
            swagger_css_url="/docs-assets/swagger-ui.css",
            swagger_favicon_url="/docs-assets/favicon-32x32.png",
            swagger_ui_parameters={"persistAuthorization": True},
        )
