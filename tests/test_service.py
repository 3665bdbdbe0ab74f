"""``patopt serve`` against a real server process on localhost.

Every command's result through the API equals the same job run in this process (same
config, same seed); security answers (401, 422, 413); a ``kill -9`` of the server in the
middle of an optuna run loses no trial; 50 concurrent submissions and ~200 status polls a
second; PostgreSQL when ``PATOPT_TEST_POSTGRES`` names one; a real Chromium on the page.
"""

from __future__ import annotations

import base64
import concurrent.futures as cf
import io
import json
import os
import shutil
import signal
import time
from contextlib import redirect_stderr
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the service needs the serve extra (fastapi)")
pytest.importorskip("uvicorn", reason="the service needs the serve extra (uvicorn)")
pytest.importorskip("sqlalchemy", reason="the service needs the serve extra (sqlalchemy)")
pytest.importorskip("httpx", reason="the service tests need httpx")

from service_helpers import DATA, ROOT, Server, wait_for  # noqa: E402

import patopt.jobs  # noqa: E402
from patopt.service.db import clean  # noqa: E402

CONFIG = DATA / "service_small.toml"
DEVIATIONS = DATA / "service_deviations.csv"
TOKEN = "test-token-0123456789"
COMMANDS = ["evaluate", "run", "study", "pareto", "mc"]
#: keys of a result that name where it was computed, not what
PLACE_KEYS = {
    "evaluate": ("config",),
    "run": ("storage",),
    "sequence": ("config", "blades", "spares"),
}
#: a quick sequence config, offered as one of the server's configs
SEQUENCE = DATA / "service_sequence.toml"


def _has_sequence() -> bool:
    return "sequence" in patopt.jobs.COMMANDS


def _request(command):
    if command == "sequence":
        files = {"blades.csv": (ROOT / "configs" / "sequence_blades.csv").read_text()}
        # a server config by name (the fixture's --configs holds it)
        return {"command": "sequence", "server_config": SEQUENCE.name, "files": files}
    files = {"deviations.csv": DEVIATIONS.read_text()} if command == "evaluate" else {}
    return {"command": command, "config": CONFIG.read_text(), "files": files}


def _local(command, out):
    """The same job run here, the way the CLI runs it."""
    if command == "sequence":
        cfg = SEQUENCE
        options = {"blades": str(ROOT / "configs" / "sequence_blades.csv")}
    else:
        cfg = CONFIG
        options = {"deviations": str(DEVIATIONS)} if command == "evaluate" else {}
    job = patopt.jobs.prepare(command, str(cfg), options=options)
    return job.execute(out, progress=lambda f, m: None)


def _strip(command, result):
    """The result without what names where it ran (paths in "saved", storage, ...)."""
    place = set(PLACE_KEYS.get(command, ())) | {"saved"}
    return {k: v for k, v in result.items() if k not in place}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    configs = tmp_path_factory.mktemp("configs") / "configs"
    shutil.copytree(ROOT / "configs", configs)
    shutil.copy(SEQUENCE, configs)
    srv = Server(
        tmp_path_factory.mktemp("serve"),
        "--max-request-mb",
        "2",
        "--configs",
        str(configs),
        token=TOKEN,
    )
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def client(server):
    with server.client() as c:
        yield c


@pytest.fixture(scope="module")
def submitted(client):
    """Every command submitted at once (they queue while the tests compute locally)."""
    ids = {}
    for command in COMMANDS + ["sequence"]:
        r = client.post("/api/v1/jobs", json=_request(command))
        assert r.status_code == 201, r.text
        ids[command] = r.json()["id"]
    return ids


# -- every command: the API's numbers are the CLI's ------------------------------------


@pytest.mark.parametrize("command", COMMANDS + ["sequence"])
def test_command_result_equals_the_cli(command, client, submitted, tmp_path, server):
    assert _has_sequence(), "the sequence command must be registered"
    expected = clean(_local(command, tmp_path / "local"))
    job = wait_for(client, submitted[command])
    assert job["status"] == "succeeded", job
    assert set(job) >= {"id", "command", "status", "progress", "result"}
    assert job["id"] == submitted[command] and job["command"] == command
    assert job["progress"]["fraction"] == 1.0
    assert _strip(command, job["result"]) == _strip(command, expected)
    # results hold job-relative paths only
    assert str(server.data.resolve()) not in json.dumps(job), job
    # every file the CLI writes is there (but locks and hidden staging), and the JSON ones
    # hold the same numbers
    files = {f["name"] for f in client.get(f"/api/v1/jobs/{job['id']}/files").json()["files"]}
    local_files = {
        p.relative_to(tmp_path / "local").as_posix()
        for p in (tmp_path / "local").rglob("*")
        if p.is_file()
        and not p.name.endswith((".db", ".db-wal", ".db-shm", ".lock"))
        and not any(part.startswith(".") for part in p.relative_to(tmp_path / "local").parts)
    }
    assert local_files <= files
    assert not any(n.endswith(".lock") or "/." in "/" + n for n in files), files
    for name in sorted(n for n in files if n.endswith(".csv") and "trials" not in n):
        r = client.get(f"/api/v1/jobs/{job['id']}/files/{name}")
        assert r.status_code == 200
        if "evaluations" not in name and "history" not in name:
            assert r.text == (tmp_path / "local" / name).read_text(), name
    res = client.get(f"/api/v1/jobs/{job['id']}/results").json()
    assert res["result"] == job["result"]


def test_evaluate_equals_cli_json(client, submitted, tmp_path):
    """`patopt evaluate --json` and the API give the same object (AF keyed by EO)."""
    from patopt.cli import main

    out = tmp_path / "ev.json"
    with redirect_stderr(io.StringIO()):
        argv = ["evaluate", str(CONFIG), "--deviations", str(DEVIATIONS), "--json", str(out)]
        assert main(argv) == 0
    cli = json.loads(out.read_text())
    job = wait_for(client, submitted["evaluate"])
    assert _strip("evaluate", job["result"]) == _strip("evaluate", cli)
    pat = job["result"]["patterns"][0]
    assert pat["name"] == "alternate" and set(pat["amplification"]) == {"2", "3"}
    # the numbers are the engine's: the first pattern re-evaluated directly
    cfg = patopt.jobs.read_config(str(CONFIG))
    d = np.loadtxt(DEVIATIONS, delimiter=",", usecols=range(1, 13), ndmin=2)
    direct = patopt.forced_response(cfg.model, d, cfg.engine_orders).amplification
    assert pat["amplification"]["3"] == pytest.approx(direct[0, 1], rel=1e-12)


def test_server_config_by_name(client, tmp_path):
    r = client.post("/api/v1/jobs", json={"command": "evaluate", "server_config": "fan26.toml"})
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    local = patopt.jobs.prepare("evaluate", str(ROOT / "configs" / "fan26.toml")).execute(
        tmp_path, progress=lambda f, m: None
    )
    assert _strip("evaluate", job["result"]) == _strip("evaluate", clean(local))
    for name, start in [("../fan26.toml", "server_config"), ("nope.toml", "server_config")]:
        r = client.post("/api/v1/jobs", json={"command": "evaluate", "server_config": name})
        assert r.status_code == 422 and r.json()["detail"].startswith(start)
    both = {"command": "evaluate", "server_config": "fan26.toml", "config": "x = 1"}
    r = client.post("/api/v1/jobs", json=both)
    assert r.status_code == 422 and r.json()["detail"].startswith("config")
    names = client.get("/api/v1/configs").json()["configs"]
    assert "fan26.toml" in names
    text = client.get("/api/v1/configs/fan26.toml").text
    assert text == (ROOT / "configs" / "fan26.toml").read_text()


def test_list_filters_and_statuses(client, submitted):
    wait_for(client, submitted["evaluate"])
    jobs = client.get("/api/v1/jobs", params={"command": "evaluate"}).json()["jobs"]
    assert jobs and all(j["command"] == "evaluate" for j in jobs)
    assert submitted["evaluate"] in {j["id"] for j in jobs}
    done = client.get("/api/v1/jobs", params={"status": "succeeded"}).json()["jobs"]
    assert all(j["status"] == "succeeded" for j in done)
    r = client.get("/api/v1/jobs", params={"status": "finished"})
    assert r.status_code == 422 and "queued, running, succeeded" in r.json()["detail"]
    assert client.get("/api/v1/jobs/nope").status_code == 404
    spec = client.get("/openapi.json").json()
    for path in ("/api/v1/jobs", "/api/v1/jobs/{job_id}", "/api/v1/jobs/{job_id}/cancel"):
        assert path in spec["paths"]


# -- security ---------------------------------------------------------------------------


def test_token_required(server):
    with server.client(token=None) as anon:
        for method, path in [
            ("get", "/api/v1/jobs"),
            ("post", "/api/v1/jobs"),
            ("get", "/api/v1/health"),
        ]:
            r = getattr(anon, method)(path)
            assert r.status_code == 401, (method, path)
            assert isinstance(r.json()["detail"], str)
        assert anon.get("/").status_code == 200  # the page holds no data; it asks for the token
        # the API docs hold no data either: they load offline and ask for the token
        assert anon.get("/docs").status_code == 200
        assert "bearer" in anon.get("/openapi.json").json()["components"]["securitySchemes"]
    with server.client(token=TOKEN + "x") as wrong:
        assert wrong.get("/api/v1/jobs").status_code == 401
    with server.client(token=TOKEN[:-1]) as short:
        assert short.get("/api/v1/jobs").status_code == 401


def _cli_message(text, tmp_path, command="evaluate"):
    from patopt.cli import main

    path = tmp_path / "bad.toml"
    path.write_text(text)
    err = io.StringIO()
    with redirect_stderr(err):
        assert main([command, str(path)]) == 2
    line = err.getvalue().strip().splitlines()[-1]
    assert line.startswith("patopt: error: ")
    return line[len("patopt: error: ") :]


@pytest.mark.parametrize(
    "old, new",
    [
        ("coupling_stiffness = 0.05", "coupling_stiffness = -1"),
        ("engine_orders = [2, 3]", "engine_orders = [2.5, 3]"),
        ('mistuning = "mass"', 'mistuning = "mass"\ncolour = 3'),
        ("n_blades = 12", 'n_blades = "twelve"'),
    ],
)
def test_bad_config_gives_the_cli_message(client, tmp_path, old, new):
    text = CONFIG.read_text().replace(old, new)
    r = client.post("/api/v1/jobs", json={"command": "evaluate", "config": text})
    assert r.status_code == 422
    assert r.json() == {"detail": _cli_message(text, tmp_path)}


@pytest.mark.parametrize(
    "body, key",
    [
        ({"command": "evaluate", "files": {"../x.csv": "1"}}, "files"),
        ({"command": "evaluate", "files": {"sub/x.csv": "1"}}, "files"),
        ({"command": "evaluate", "files": {"..": "1"}}, "files"),
        ({"command": "evaluate", "files": {"x.npy": {"base64": "@@"}}}, "files"),
        ({"command": "evaluate", "options": {"deviations": "../../etc/passwd"}}, "options"),
        ({"command": "evaluate", "options": {"deviations": "other.csv"}}, "options"),
        ({"command": "evaluate", "options": {"scheduler": "tcp://x:1"}}, "options"),
        ({"command": "launch"}, "command"),
    ],
)
def test_bad_files_and_options(client, body, key):
    body = {"config": CONFIG.read_text(), **body}
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, str) and detail.startswith(key)


def test_server_keys_rejected(client):
    from patopt.config import tomllib

    text = CONFIG.read_text()
    storage = text.replace("[search]\n", '[search]\nstorage = "sqlite:////tmp/x.db"\n')
    scheduler = text + '\n[compute]\nscheduler = "tcp://10.0.0.1:8786"\n'
    for config, key in [(storage, "[search] storage"), (scheduler, "[compute] scheduler")]:
        for body in (config, tomllib.loads(config)):  # TOML text or the same as JSON
            r = client.post("/api/v1/jobs", json={"command": "run", "config": body})
            assert r.status_code == 422
            assert r.json()["detail"].startswith(key)


def test_config_paths_outside_the_job_rejected(client):
    raw = patopt.jobs.read_config(str(CONFIG)).raw
    for value in ["../models/x.toml", "/etc/passwd.toml", "models/x.toml", "~/x.toml"]:
        model = {**raw["model"], "file": value}
        r = client.post(
            "/api/v1/jobs", json={"command": "evaluate", "config": {**raw, "model": model}}
        )
        assert r.status_code == 422
        assert r.json()["detail"].startswith("[model] file: ")
        assert (
            "outside the job directory" in r.json()["detail"] or "not allowed" in r.json()["detail"]
        )
    # a matrix file uploaded with the job is fine: read from the job's own directory
    m = np.eye(2)
    buf = io.BytesIO()
    np.save(buf, m)
    cyclic = {
        "type": "cyclic",
        "n_blades": 6,
        "sector_mass": "m.npy",
        "sector_stiffness": [[2.0, -1.0], [-1.0, 2.2]],
        "sector_coupling": [[0.0, 0.0], [0.0, -0.05]],
        "blade_dofs": [0],
        "force_dofs": [0],
        "response_dofs": [0],
        "loss_factor": 0.003,
        "mistuning": "stiffness",
    }
    body = {
        "command": "evaluate",
        "config": {"model": cyclic, "excitation": {"engine_orders": [1]}},
        "files": {"m.npy": {"base64": base64.b64encode(buf.getvalue()).decode()}},
    }
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 201, r.text
    assert wait_for(client, r.json()["id"])["status"] == "succeeded"


def test_oversized_upload_413(client, server):
    before = len(list((server.data / "jobs").iterdir()))
    big = "0.01," * 600_000  # 3 MB > the server's 2 MB limit
    r = client.post(
        "/api/v1/jobs",
        json={"command": "evaluate", "config": CONFIG.read_text(), "files": {"d.csv": big}},
    )
    assert r.status_code == 413
    assert isinstance(r.json()["detail"], str)
    assert len(list((server.data / "jobs").iterdir())) == before


def test_file_download_stays_in_the_job(client, submitted):
    job_id = submitted["evaluate"]
    wait_for(client, job_id)
    assert client.get(f"/api/v1/jobs/{job_id}/files/evaluate.json").status_code == 200
    for name in ["..%2F..%2Fjobs.db", "..%2Fin%2Fdeviations.csv", "nothing.csv"]:
        assert client.get(f"/api/v1/jobs/{job_id}/files/{name}").status_code in (404, 422)


def test_idempotent_submit(client):
    body = {"command": "evaluate", "config": CONFIG.read_text()}
    key = {"Idempotency-Key": f"key-{time.time()}"}
    a = client.post("/api/v1/jobs", json=body, headers=key)
    b = client.post("/api/v1/jobs", json=body, headers=key)
    assert a.status_code == b.status_code == 201
    assert a.json()["id"] == b.json()["id"]
    c = client.post("/api/v1/jobs", json={**body, "options": {"x": 1}}, headers=key)
    assert c.status_code == 422 and c.json()["detail"].startswith("Idempotency-Key")
    d = client.post("/api/v1/jobs", json=body)
    assert d.json()["id"] != a.json()["id"]


def test_cancel_and_delete(client, server):
    text = CONFIG.read_text().replace("n_samples = 20", "n_samples = 200000")
    job_id = client.post("/api/v1/jobs", json={"command": "mc", "config": text}).json()["id"]
    wait_for(client, job_id, until=("running",) + ("succeeded", "failed"), timeout=120)
    r = client.post(f"/api/v1/jobs/{job_id}/cancel")
    assert r.status_code == 200 and r.json()["cancel_requested"]
    assert client.delete(f"/api/v1/jobs/{job_id}").status_code in (204, 409)
    job = wait_for(client, job_id, timeout=60)
    assert job["status"] == "cancelled"
    assert client.post(f"/api/v1/jobs/{job_id}/resubmit").status_code == 200
    client.post(f"/api/v1/jobs/{job_id}/cancel")
    assert wait_for(client, job_id, timeout=60)["status"] == "cancelled"
    assert client.delete(f"/api/v1/jobs/{job_id}").status_code == 204
    assert client.get(f"/api/v1/jobs/{job_id}").status_code == 404
    assert not (server.data / "jobs" / job_id).exists()
    # the worker that was stopped the hard way is replaced: new jobs still run
    r = client.post("/api/v1/jobs", json=_request("evaluate"))
    assert wait_for(client, r.json()["id"], timeout=120)["status"] == "succeeded"


# -- load: 50 concurrent submissions, then ~200 status polls a second ---------------------


def test_concurrent_submissions_and_polls(client, server):
    base = np.loadtxt(DEVIATIONS, delimiter=",", usecols=range(1, 13), ndmin=2)[0]

    def submit(i):
        d = ",".join(f"{v * (1 + i / 100):.6f}" for v in base)
        with server.client() as c:
            r = c.post(
                "/api/v1/jobs",
                json={
                    "command": "evaluate",
                    "config": CONFIG.read_text(),
                    "files": {"deviations.csv": f"p{i},{d}\n"},
                },
            )
        return r.status_code, r.json().get("id"), i

    with cf.ThreadPoolExecutor(50) as pool:
        results = list(pool.map(submit, range(50)))
    assert all(code == 201 for code, _, _ in results), results
    ids = {i: job_id for _, job_id, i in results}
    assert len(set(ids.values())) == 50

    lat, errors = [], []
    stop = time.time() + float(os.environ.get("PATOPT_LOAD_SECONDS", "3"))
    targets = list(ids.values())

    def poll(k):  # 16 pollers at up to 12.5/s each: ~200 polls a second
        with server.client() as c:
            n = 0
            while time.time() < stop:
                t = time.perf_counter()
                r = c.get(f"/api/v1/jobs/{targets[(k + n) % 50]}/progress")
                lat.append(time.perf_counter() - t)
                if r.status_code != 200:
                    errors.append(r.status_code)
                n += 1
                time.sleep(max(0.0, 0.08 - (time.perf_counter() - t)))  # ~12.5/s per poller

    with cf.ThreadPoolExecutor(16) as pool:
        list(pool.map(poll, range(16)))
    assert not errors
    lat = np.sort(lat)
    print(
        f"\n{len(lat)} polls, p50 {1e3 * lat[len(lat) // 2]:.1f} ms, "
        f"p99 {1e3 * lat[int(0.99 * (len(lat) - 1))]:.1f} ms"
    )
    for i, job_id in ids.items():
        job = wait_for(client, job_id, timeout=300)
        assert job["status"] == "succeeded"
        assert job["result"]["patterns"][0]["name"] == f"p{i}"  # no job got another's files
    listed = {j["id"] for j in client.get("/api/v1/jobs", params={"limit": 1000}).json()["jobs"]}
    assert set(ids.values()) <= listed


# -- durability: kill -9 of the server in the middle of an optuna run ----------------------


def _complete_trials(storage_path):
    """Finished trials of the job's study: its journal file (the default storage)."""
    import optuna

    from patopt.search.optuna_run import make_storage

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if not storage_path.exists():
        return {}
    storage, _, _ = make_storage(storage_path)
    from sqlalchemy.exc import SQLAlchemyError

    try:
        study = optuna.load_study(study_name="patopt", storage=storage)
    except (KeyError, SQLAlchemyError):  # the file is there, the study (or table) not yet
        return {}
    return {
        t.number: (t.params, t.value)
        for t in study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    }


#: Trials of the kill test's run: enough that it is still running when killed (the
#: journal storage makes trials fast).
N_KILL = 300


def test_kill9_of_the_server_loses_no_trial(tmp_path):
    srv = Server(tmp_path / "data", workers=2)
    srv.start()
    try:
        with srv.client() as c:
            run_cfg = (  # slower trials, so that the run is still going when killed
                CONFIG.read_text()
                .replace("n_trials = 6", f"n_trials = {N_KILL}")
                .replace('kind = "perturbed"\nn = 5\n', 'kind = "perturbed"\nn = 400\n')
            )
            assert "n = 400" in run_cfg
            run_id = c.post("/api/v1/jobs", json={"command": "run", "config": run_cfg}).json()["id"]
            mc_cfg = CONFIG.read_text().replace("n_samples = 20", "n_samples = 200000")
            mc_id = c.post("/api/v1/jobs", json={"command": "mc", "config": mc_cfg}).json()["id"]
            queued_id = c.post("/api/v1/jobs", json=_request("evaluate")).json()["id"]
            db = srv.data / "jobs" / run_id / "out" / "study.journal"
            t0 = time.time()
            # follow the progress through the API only: opening the study file while the
            # worker creates it could race with its table creation
            while (c.get(f"/api/v1/jobs/{run_id}/progress").json()["fraction"] or 0) < 3 / N_KILL:
                assert time.time() - t0 < 180, "the run job did not start"
                time.sleep(0.3)
            assert c.get(f"/api/v1/jobs/{mc_id}").json()["status"] == "running"
            assert c.get(f"/api/v1/jobs/{queued_id}").json()["status"] == "queued"
    except BaseException:
        srv.stop()
        raise
    srv.kill9()
    time.sleep(1.5)  # the orphaned workers notice and exit
    before = _complete_trials(db)
    assert 3 <= len(before) < N_KILL
    srv.start()
    try:
        with srv.client() as c:
            # then kill -9 of the worker running it: the server requeues it again
            killed = False
            while (j := c.get(f"/api/v1/jobs/{run_id}").json())["status"] != "succeeded":
                n_done = round(N_KILL * (j["progress"]["fraction"] or 0))
                if j["status"] == "running" and j["worker"] and len(before) < n_done < N_KILL - 2:
                    os.kill(int(j["worker"].rpartition(":")[2]), signal.SIGKILL)
                    killed = True
                    break
                time.sleep(0.2)
            job = wait_for(c, run_id, timeout=300)
            assert job["status"] == "succeeded", job
            print(f"\nworker killed after the restart: {killed}")
            assert job["attempts"] == 2 + killed
            after = _complete_trials(db)
            assert len(after) == N_KILL == job["result"]["n_trials"]
            for number, (params, value) in before.items():
                assert after[number] == (params, value)  # nothing finished is lost
            # the mc job was running too: requeued (it resumes from its checkpoints)
            mc = c.get(f"/api/v1/jobs/{mc_id}").json()
            assert mc["status"] in ("queued", "running") and mc["attempts"] >= 1, mc
            assert wait_for(c, queued_id)["status"] == "succeeded"
            assert c.post("/api/v1/jobs/resubmit").json()["ids"] == []  # none interrupted
            c.post(f"/api/v1/jobs/{mc_id}/cancel")
            assert wait_for(c, mc_id, timeout=60)["status"] == "cancelled"
    finally:
        srv.stop()


def test_a_killed_worker_s_mc_job_is_requeued_and_resumes(tmp_path):
    """kill -9 of the worker after some ranges: the server requeues the job, the next
    worker takes the finished ranges from the job folder's checkpoints, and the result
    equals an uninterrupted run's (the CLI's)."""
    text = (
        CONFIG.read_text()
        .replace("ranges = [0.01, 0.2]", "ranges = [0.005, 0.01, 0.02, 0.05, 0.1, 0.2]")
        .replace("n_samples = 20\n", "n_samples = 3000\n")
        .replace("sample_sizes = [10, 20]", "sample_sizes = [10, 100]")
    )
    assert "n_samples = 3000" in text
    cli_cfg = tmp_path / "mc.toml"
    cli_cfg.write_text(text)
    want = patopt.jobs.prepare("mc", cli_cfg).execute(tmp_path / "cli", progress=lambda f, m: 0)
    srv = Server(tmp_path / "data", workers=1)
    srv.start()
    try:
        with srv.client() as c:
            job_id = c.post("/api/v1/jobs", json={"command": "mc", "config": text}).json()["id"]
            ckpt = srv.data / "jobs" / job_id / "out" / ".checkpoints"
            t0 = time.time()
            while len(list(ckpt.glob("mc.range_*.npz"))) < 2:
                assert time.time() - t0 < 120, "no range finished"
                time.sleep(0.1)
            job = c.get(f"/api/v1/jobs/{job_id}").json()
            assert job["status"] == "running", job  # 4 of 6 ranges still to go
            os.kill(int(job["worker"].rpartition(":")[2]), signal.SIGKILL)
            job = wait_for(c, job_id, timeout=180)
            assert job["status"] == "succeeded", job
            lines = "\n".join(job["progress"]["lines"])
            assert job["attempts"] == 2 and "taken from the checkpoint" in lines, lines
            pd = pytest.importorskip("pandas")
            got = pd.DataFrame(job["result"]["summary"])
            pd.testing.assert_frame_equal(got, pd.DataFrame(want["summary"]))
            assert not list(ckpt.glob("mc.*"))  # removed once complete
    finally:
        srv.stop()


# -- PostgreSQL --------------------------------------------------------------------------


def test_postgresql(tmp_path):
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
    srv = Server(tmp_path / "data", "--database", url, workers=2)
    srv.start()
    try:
        with srv.client() as c:
            with cf.ThreadPoolExecutor(10) as pool:
                ids = list(
                    pool.map(
                        lambda _: c.post("/api/v1/jobs", json=_request("evaluate")).json()["id"],
                        range(10),
                    )
                )
            expected = clean(_local("evaluate", tmp_path / "local"))
            for job_id in ids:
                job = wait_for(c, job_id, timeout=120)
                assert job["status"] == "succeeded"
                assert job["attempts"] == 1  # claimed exactly once
                assert _strip("evaluate", job["result"]) == _strip("evaluate", expected)
    finally:
        srv.stop()


# -- a real browser ------------------------------------------------------------------------

CHROMIUM = os.environ.get("PATOPT_CHROMIUM", "/usr/bin/chromium")


def _browser():
    if not Path(CHROMIUM).exists() and not shutil.which(CHROMIUM):
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium; .ci/run does)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs playwright")
    return sync_api.sync_playwright()


def _shot(page, name, tmp_path, full_page=True):
    page.screenshot(path=str(tmp_path / name), full_page=full_page)
    if os.environ.get("PATOPT_SCREENSHOTS"):
        page.screenshot(path=str(ROOT / "docs" / name), full_page=full_page)


def _page(p, server):
    browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
    context = browser.new_context(viewport={"width": 1024, "height": 900})
    context.add_init_script(f"localStorage.setItem('patopt_token', {json.dumps(TOKEN)})")
    return browser, context.new_page()


def test_browser_sequence(server, tmp_path):
    pw = _browser()
    assert _has_sequence(), "the sequence command must be registered"
    blades = ROOT / "configs" / "sequence_blades.csv"
    n_blades = sum(
        1 for ln in blades.read_text().splitlines()[1:] if ln.strip() and not ln.startswith("#")
    )
    with pw as p:
        browser, page = _page(p, server)
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(server.url + "/#sequence")
        page.wait_for_selector("#seq-config option", state="attached")
        page.select_option("#seq-config", SEQUENCE.name)
        page.set_input_files("#seq-blades", str(blades))
        page.click("#seq-form button[type=submit]")
        page.wait_for_selector("#seq-table tbody tr", timeout=240_000)
        page.wait_for_selector("#seq-polar circle")
        rows = page.locator("#seq-table tbody tr")
        assert rows.count() == n_blades
        serials = [rows.nth(i).locator("td").nth(1).inner_text() for i in range(rows.count())]
        listed = [ln.split(",")[0] for ln in blades.read_text().splitlines()[1:] if ln.strip()]
        assert sorted(serials) == sorted(listed)  # every blade in exactly one slot
        assert page.locator("#seq-polar circle").count() >= n_blades
        page.wait_for_selector("img[alt='sequence.png']")
        assert "gain over as-listed" in page.inner_text("#seq-result")
        _shot(page, "service_sequence.png", tmp_path)
        page.goto(server.url + "/#jobs")
        page.wait_for_selector("#jobs-body tr[data-id]")
        _shot(page, "service_jobs.png", tmp_path, full_page=False)
        browser.close()
        assert not errors


def test_browser_jobs_and_submit(server, client, submitted, tmp_path):
    pw = _browser()
    wait_for(client, submitted["pareto"])
    with pw as p:
        browser, page = _page(p, server)
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        # a job's page: its result table and plots
        page.goto(server.url + f"/#job/{submitted['pareto']}")
        page.wait_for_selector(".resultview table")
        page.wait_for_selector("img[alt='pareto.png']")
        assert "Pareto front" in page.inner_text(".resultview")
        _shot(page, "service_job.png", tmp_path)
        # Submit: the error is shown next to the key
        page.goto(server.url + "/#submit")
        page.wait_for_selector("#sub-command option", state="attached")
        page.select_option("#sub-command", "evaluate")
        bad = CONFIG.read_text().replace("loss_factor = 0.003", "loss_factor = -0.5")
        page.fill("#sub-config", bad)
        page.click("#sub-form button[type=submit]")
        page.wait_for_selector("#sub-error-line")
        line = page.inner_text("#sub-error-line")
        assert line.startswith("loss_factor = -0.5") and "[model] loss_factor" in line
        _shot(page, "service_submit.png", tmp_path)
        browser.close()
        assert not errors


def test_multipart_form_submit(client, tmp_path):
    """`curl -F command=evaluate -F config=@x.toml -F files=@deviations.csv`."""
    r = client.post(
        "/api/v1/jobs/form",
        data={"command": "evaluate", "config": CONFIG.read_text()},
        files={"files": ("deviations.csv", DEVIATIONS.read_bytes(), "text/csv")},
    )
    assert r.status_code == 201, r.text
    job = wait_for(client, r.json()["id"])
    expected = clean(_local("evaluate", tmp_path / "local"))
    assert _strip("evaluate", job["result"]) == _strip("evaluate", expected)
    bad = client.post(
        "/api/v1/jobs/form",
        data={"command": "evaluate", "config": CONFIG.read_text()},
        files={"files": ("../deviations.csv", b"x", "text/csv")},
    )
    assert bad.status_code == 422 and isinstance(bad.json()["detail"], str)


# -- the pieces, without a server ---------------------------------------------------------


def test_claim_is_atomic(tmp_path):
    """Eight threads, each with its own engine, claim 60 jobs: each job exactly once."""
    from sqlalchemy import insert, select

    from patopt.service import db

    url = db.database_url(None, tmp_path)
    engine = db.make_engine(url)
    db.create_schema(engine)
    ids = [db.new_id() for _ in range(60)]
    with engine.begin() as conn:
        for k, job_id in enumerate(ids):
            conn.execute(
                insert(db.JOBS).values(
                    id=job_id, command="evaluate", status="queued", config="{}", options="{}",
                    created_at=float(k), lines="[]", cancel_requested=False, attempts=0,
                )
            )  # fmt: skip
    claimed = []

    def claimer(w):
        eng = db.make_engine(url)
        mine = []
        while (row := db.claim(eng, f"test:{w}")) is not None:
            mine.append(row["id"])
        eng.dispose()
        return mine

    with cf.ThreadPoolExecutor(8) as pool:
        for mine in pool.map(claimer, range(8)):
            claimed += mine
    assert sorted(claimed) == sorted(ids)
    with engine.connect() as conn:
        rows = conn.execute(select(db.JOBS.c.status, db.JOBS.c.attempts)).all()
    assert all(r.status == "running" and r.attempts == 1 for r in rows)
    # other hosts' workers count as alive until silent for STALE_SECONDS
    assert db.recover(engine) == []
    with engine.begin() as conn:
        conn.execute(
            db.JOBS.update().where(db.JOBS.c.id == ids[0]).values(command="run")
        )  # fmt: skip
    changed = dict(db.recover(engine, now=time.time() + db.STALE_SECONDS + 1))
    assert changed == {i: ("queued" if i == ids[0] else "interrupted") for i in ids}
    # a worker on this host whose process is gone is dead at once
    import socket
    import subprocess
    import sys

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    with engine.begin() as conn:
        conn.execute(
            db.JOBS.update().where(db.JOBS.c.id == ids[1]).values(
                status="running", worker=f"{socket.gethostname()}:{gone.pid}",
                heartbeat=time.time(),
            )
        )  # fmt: skip
    assert db.recover(engine) == [(ids[1], "interrupted")]
    # resumable commands are requeued until they have been claimed MAX_ATTEMPTS times
    with engine.begin() as conn:
        for i, (command, attempts) in enumerate(
            [("mc", 1), ("pareto", db.MAX_ATTEMPTS - 1), ("mc", db.MAX_ATTEMPTS)]
        ):
            conn.execute(
                db.JOBS.update().where(db.JOBS.c.id == ids[i]).values(
                    command=command, attempts=attempts, status="running", worker="x:1",
                    heartbeat=0.0,
                )
            )  # fmt: skip
    changed = dict(db.recover(engine))
    assert changed == {ids[0]: "queued", ids[1]: "queued", ids[2]: "interrupted"}
    with engine.connect() as conn:
        err = conn.execute(select(db.JOBS.c.error).where(db.JOBS.c.id == ids[2])).scalar()
    assert f"died {db.MAX_ATTEMPTS} times" in err


@pytest.mark.parametrize(
    "name, ok",
    [
        ("deviations.csv", True),
        ("m.npy", True),
        ("a b.csv", True),
        ("../x", False),
        ("a/b", False),
        ("a\\b", False),
        ("..", False),
        ("x..y", False),
        (".", False),
        ("", False),
        ("~root", False),
        ("x" * 201, False),
    ],
)
def test_file_names(name, ok):
    from patopt.config import ConfigError
    from patopt.service.inputs import check_file_name

    if ok:
        assert check_file_name(name) == name
    else:
        with pytest.raises(ConfigError, match="^files: file name"):
            check_file_name(name)


def test_sanitize_config_names_the_key():
    from patopt.config import ConfigError
    from patopt.service.inputs import sanitize_config

    raw = {"model": {"type": "lumped"}, "output": {"directory": "results/x"}}
    assert sanitize_config(raw) == {"model": {"type": "lumped"}}  # the server decides
    cases = [
        ({"model": {"file": "../m.toml"}}, r"^\[model\] file: '\.\./m\.toml' names a file"),
        ({"study": {"patterns": [{"base": "C:x.csv"}]}}, r"^\[study\] patterns\[0\]\.base: "),
        ({"pattern": {"search": {"x": "/etc/p"}}}, r"^\[pattern\] search\.x: "),
        ({"search": {"storage": "sqlite:///x"}}, r"^\[search\] storage: chosen by the server"),
        ({"compute": {"scheduler": "local"}}, r"^\[compute\] scheduler: chosen by the server"),
    ]
    for raw, match in cases:
        with pytest.raises(ConfigError, match=match):
            sanitize_config(raw)
