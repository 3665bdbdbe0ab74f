"""``patopt serve``: the database, K worker processes, their supervisor and uvicorn."""

from __future__ import annotations

import multiprocessing as mp
import socket
import sys
import threading
import time
from pathlib import Path

from patopt.config import ConfigError
from patopt.service.app import Settings, create_app
from patopt.service.db import create_schema, database_url, make_engine, recover
from patopt.service.worker import worker_main

#: seconds between supervisor passes (dead workers restarted, their jobs recovered)
SUPERVISE_EVERY = 1.0


class Supervisor:
    """Starts K spawned worker processes, restarts dead ones and recovers their jobs."""

    def __init__(self, engine, url, data_dir: Path, workers: int, scheduler=None):
        self.engine, self.url, self.data_dir = engine, url, data_dir
        self.n, self.scheduler = workers, scheduler
        self.ctx = mp.get_context("spawn")
        self.procs: list = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True, name="supervisor")

    def _spawn(self):

        p = self.ctx.Process(
            target=worker_main,
            args=(self.url, str(self.data_dir), self.scheduler),
            daemon=False,
            name="patopt-worker",
        )
        p.start()
        return p

    def _alive_names(self):

        host = socket.gethostname()
        return {f"{host}:{p.pid}" for p in self.procs if p.is_alive()}

    def start(self):
        recover(self.engine)
        self.procs = [self._spawn() for _ in range(self.n)]
        self.thread.start()

    def _loop(self):
        while not self.stop.wait(SUPERVISE_EVERY):
            try:
                for i, p in enumerate(self.procs):
                    if not p.is_alive():
                        p.join(0)
                        if not self.stop.is_set():
                            self.procs[i] = self._spawn()
                recover(self.engine, alive_workers=self._alive_names())
            except Exception as exc:  # a busy database: try at the next pass
                print(f"patopt serve: supervisor: {exc}", file=sys.stderr)

    def shutdown(self):
        self.stop.set()
        for p in self.procs:
            if p.is_alive():
                p.terminate()
        for p in self.procs:
            p.join(5)
        time.sleep(0.1)
        recover(self.engine)


def read_token(token_file) -> str | None:
    if token_file is None:
        return None
    try:
        token = Path(token_file).read_text().strip()
    except OSError as exc:
        raise ConfigError(
            f"--token-file: cannot read {str(token_file)!r}: {exc.strerror}"
        ) from None
    if len(token) < 8:
        raise ConfigError(f"--token-file: {str(token_file)!r} must hold a token of >= 8 characters")
    return token


def host_names(host: str, extra=()) -> frozenset:
    """The names the Host header may carry: the bind address, localhost, ``extra``.

    Bound to every interface (``0.0.0.0``, ``::``), also the machine's own name and
    addresses.
    """
    names = {host.lower(), "localhost", "127.0.0.1", "::1"}
    names.update(str(h).strip().lower() for h in extra or () if str(h).strip())
    if host in ("0.0.0.0", "::", ""):
        own = socket.gethostname()
        names.add(own.lower())
        try:
            names.update(socket.gethostbyname_ex(own)[2])
        except OSError:
            pass
    return frozenset(names)


def default_configs_dir() -> Path | None:
    """The checkout's ``configs/`` (or ``./configs``): the configs the web page offers."""
    for d in (Path(__file__).resolve().parents[2] / "configs", Path.cwd() / "configs"):
        if d.is_dir():
            return d
    return None


def serve(
    host="127.0.0.1",
    port=8000,
    data="patopt-data",
    database=None,
    workers=2,
    scheduler=None,
    token_file=None,
    max_request_bytes=20_000_000,
    configs=None,
    allowed_hosts=(),
):
    """Run the service until interrupted (see ``patopt serve --help``)."""
    import uvicorn

    if not isinstance(workers, int) or workers < 0:
        raise ConfigError(f"--workers: must be an integer >= 0, got {workers!r}")
    token = read_token(token_file)
    data_dir = Path(data).resolve()
    (data_dir / "jobs").mkdir(parents=True, exist_ok=True)
    url = database_url(database, data_dir)
    try:
        engine = make_engine(url)
        create_schema(engine)
    except Exception as exc:
        raise ConfigError(f"--database: cannot open {url!r}: {str(exc).splitlines()[0]}") from None
    url_text = url.render_as_string(hide_password=False)
    configs_dir = Path(configs) if configs else default_configs_dir()
    settings = Settings(
        engine=engine,
        data_dir=data_dir,
        token=token,
        max_request_bytes=max_request_bytes,
        configs_dir=configs_dir,
        workers=workers,
        allowed_hosts=host_names(host, allowed_hosts),
    )
    app = create_app(settings)
    supervisor = Supervisor(engine, url_text, data_dir, workers, scheduler)
    supervisor.start()
    print(
        f"patopt serve: http://{host}:{port}/ ({workers} workers, database "
        f"{url.render_as_string(hide_password=True)}, data {data_dir})",
        file=sys.stderr,
        flush=True,
    )
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning", access_log=False)
    finally:
        supervisor.shutdown()
    return 0
