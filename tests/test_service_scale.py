"""Scale-out, with real processes (issue 19, item 8).

- ``dask scheduler`` and ``dask worker`` processes and ``patopt serve --scheduler ADDRESS``:
  an ``mc`` job submitted over HTTP runs its evaluations on that cluster and finishes
  with the same summary as the same job run here.
- Two ``patopt serve`` processes on one PostgreSQL database and one ``--data`` folder
  claim each of 10 jobs exactly once (skips without ``PATOPT_TEST_POSTGRES``).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi", reason="the service needs the serve extra")
pytest.importorskip("httpx", reason="the service tests need httpx")

from service_helpers import DATA, Server, free_port, wait_for  # noqa: E402

import patopt.jobs  # noqa: E402
from patopt.service.db import clean  # noqa: E402

CONFIG = DATA / "service_small.toml"


def _dask_cli() -> list:
    exe = Path(sys.executable).with_name("dask")
    if exe.exists():
        return [str(exe)]
    if shutil.which("dask"):
        return ["dask"]
    pytest.skip("no dask command (pip install 'patopt[dask]')")


def _start(cmd, log: Path):
    fh = open(log, "w")
    return subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT), fh


def _stop(proc, fh):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    fh.close()


def _wait_for_workers(address, n, timeout=120.0):
    from distributed import Client

    with Client(address, timeout=timeout) as client:
        client.wait_for_workers(n, timeout=timeout)
        return client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.workers))


def _tasks_run(address) -> int:
    """How many tasks the scheduler has seen finish (its per-prefix counts)."""
    from distributed import Client

    def count(dask_scheduler):
        return sum(
            sum(p.state_counts.values()) if hasattr(p, "state_counts") else len(p.active)
            for p in dask_scheduler.task_prefixes.values()
        )

    with Client(address, timeout=30) as client:
        return client.run_on_scheduler(count)


def test_serve_with_a_real_dask_scheduler_and_worker(tmp_path):
    pytest.importorskip("distributed", reason="needs the dask extra")
    dask = _dask_cli()
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    try:
        procs.append(
            _start(
                dask + ["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                tmp_path / "scheduler.log",
            )
        )
        procs.append(
            _start(
                dask + [
                    "worker", address, "--nworkers", "1", "--nthreads", "1",
                    "--no-dashboard", "--local-directory", str(tmp_path / "dask-worker"),
                ],
                tmp_path / "worker.log",
            )
        )  # fmt: skip
        assert _wait_for_workers(address, 1) == 1
        before = _tasks_run(address)
        srv = Server(tmp_path / "data", "--scheduler", address, workers=1)
        srv.start()
        try:
            with srv.client() as c:
                r = c.post("/api/v1/jobs", json={"command": "mc", "config": CONFIG.read_text()})
                assert r.status_code == 201, r.text
                job = wait_for(c, r.json()["id"], timeout=300)
            assert job["status"] == "succeeded", job
        finally:
            srv.stop()
        assert _tasks_run(address) > before, "the job ran no task on the Dask cluster"
        want = patopt.jobs.prepare("mc", str(CONFIG), options={}).execute(
            tmp_path / "local", progress=lambda f, m: None
        )
        assert job["result"]["summary"] == clean(want)["summary"]
    finally:
        for proc, fh in reversed(procs):
            _stop(proc, fh)


def test_two_servers_on_one_postgresql_claim_each_job_once(tmp_path):
    url = os.environ.get("PATOPT_TEST_POSTGRES")
    if not url:
        pytest.skip(
            "PATOPT_TEST_POSTGRES is not set (a URL such as "
            "postgresql://patopt:patopt@localhost/patopt_test; .ci/run starts one)"
        )
    pytest.importorskip("psycopg2", reason="PostgreSQL needs psycopg2-binary")
    from sqlalchemy import create_engine, text

    from patopt.service.db import database_url

    engine = create_engine(database_url(url, tmp_path))
    with engine.begin() as conn:
        conn.execute(text("DROP TABLE IF EXISTS patopt_jobs"))
    engine.dispose()
    data = tmp_path / "data"
    a = Server(data, "--database", url, workers=1)
    b = Server(data, "--database", url, workers=1)
    b.log_path = data / "server_b.log"
    a.start()
    b.start()
    time.sleep(10)  # both servers' worker processes up (spawned, patopt imported)
    try:
        ids = []
        with a.client() as ca, b.client() as cb:
            for k in range(10):
                client = ca if k % 2 else cb
                body = {
                    "command": "evaluate",
                    "config": CONFIG.read_text(),
                    "files": {"deviations.csv": (DATA / "service_deviations.csv").read_text()},
                    "label": f"job {k}",
                }
                r = client.post("/api/v1/jobs", json=body)
                assert r.status_code == 201, r.text
                ids.append(r.json()["id"])
            jobs = [
                wait_for(ca if k % 2 else cb, job_id, timeout=240) for k, job_id in enumerate(ids)
            ]
            listed = ca.get("/api/v1/jobs", params={"limit": 100}).json()
        assert [j["status"] for j in jobs] == ["succeeded"] * 10, jobs
        assert [j["attempts"] for j in jobs] == [1] * 10  # each claimed exactly once
        assert {j["id"] for j in listed["jobs"]} == set(ids) and listed["total"] == 10
        results = [j["result"] for j in jobs]
        assert all(r == results[0] for r in results)
        workers = {j["worker"] for j in jobs}
        print(f"workers that ran the 10 jobs: {sorted(workers)}")
        for job_id in ids:  # one --data folder: each job's files where both servers see them
            assert (data / "jobs" / job_id / "out" / "evaluate.json").is_file()
    finally:
        a.stop()
        b.stop()


def test_claims_race_on_postgresql(tmp_path):
    """Eight claimers with their own connections race for 40 queued jobs on PostgreSQL:
    each job is claimed once (what two servers' workers do, made to collide)."""
    import concurrent.futures as cf

    url = os.environ.get("PATOPT_TEST_POSTGRES")
    if not url:
        pytest.skip("PATOPT_TEST_POSTGRES is not set (a postgresql:// URL; .ci/run sets one)")
    pytest.importorskip("psycopg2", reason="PostgreSQL needs psycopg2-binary")
    from sqlalchemy import insert, select, text

    from patopt.service import db

    full = db.database_url(url, tmp_path)
    engine = db.make_engine(full)
    with engine.begin() as conn:
        conn.execute(text("DROP TABLE IF EXISTS patopt_jobs"))
    db.create_schema(engine)
    ids = [db.new_id() for _ in range(40)]
    with engine.begin() as conn:
        for k, job_id in enumerate(ids):
            conn.execute(
                insert(db.JOBS).values(
                    id=job_id, command="evaluate", status="queued", config="{}", options="{}",
                    created_at=float(k), lines="[]", cancel_requested=False, attempts=0,
                )
            )  # fmt: skip

    def claimer(w):
        eng = db.make_engine(full)
        mine = []
        while (row := db.claim(eng, f"race-claimer{w % 2}:{w}")) is not None:
            mine.append(row["id"])
        eng.dispose()
        return mine

    with cf.ThreadPoolExecutor(8) as pool:
        per = list(pool.map(claimer, range(8)))
    claimed = [i for mine in per for i in mine]
    assert len(claimed) == len(set(claimed))  # no job claimed twice
    with engine.connect() as conn:
        rows = conn.execute(select(db.JOBS.c.id, db.JOBS.c.attempts, db.JOBS.c.worker)).all()
    # a server of an earlier test still polling this database may take a job: it must be
    # claimed once too, and none may be left queued
    others = {r.id for r in rows if not str(r.worker).startswith("race-claimer")}
    assert sorted(set(claimed) | others) == sorted(ids)
    assert not set(claimed) & others
    assert all(r.attempts == 1 for r in rows)
    assert sum(1 for mine in per if mine) >= 2  # they did compete
    engine.dispose()
