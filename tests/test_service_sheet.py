"""Issue 19, item 7 on the service side: a build sheet a fitter can trust.

In-process (no worker): job labels, search and paging with the input file names, the
sequencing configs the Sequence tab may offer, Idempotency-Key on SQLite (and
PostgreSQL when ``PATOPT_TEST_POSTGRES`` names one), the schema upgrade of an older job
table, and the phase progress of a sequence job (monotone, never over 100 %). With a
real server: a cancelled sequence job hands back the best balanced order so far, marked
partial; a headless Chromium checks the build sheet (slot numbers equal the files',
slot 1 at the top and clockwise, the map beside or under the table, never over it), a
double click giving one job, the partial order of a cancelled job and the printed head.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import json
import math
import os
import shutil
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("sqlalchemy")

from fastapi.testclient import TestClient  # noqa: E402
from service_helpers import DATA, ROOT, Server, wait_for  # noqa: E402

from patopt.service.app import Settings, create_app  # noqa: E402
from patopt.service.db import create_schema, make_engine  # noqa: E402
from patopt.service.worker import SequencePhases, _Progress  # noqa: E402

LUMPED = (
    '[model]\ntype = "lumped"\nn_blades = 6\nblade_mass = 1.0\ndisc_mass = 1.0\n'
    "blade_stiffness = 1.0\ndisc_stiffness = 1.0\ncoupling_stiffness = 0.05\n"
    'loss_factor = 0.003\nmistuning = "mass"\n[excitation]\nengine_orders = [1]\n'
)
DEVS = "p1,0.01,-0.01,0.02,-0.02,0.0,0.01\n"
BLADES = ROOT / "configs" / "sequence_blades.csv"
QUICK = DATA / "service_sequence.toml"  # 26 blades, limit 50 g*mm, effort 0.05


def _app(tmp_path, engine=None, configs=None):
    engine = engine or make_engine(f"sqlite:///{tmp_path / 'jobs.db'}")
    create_schema(engine)
    settings = Settings(engine=engine, data_dir=tmp_path, configs_dir=configs)
    return TestClient(create_app(settings))


def _job(label=None, names=None, devs=DEVS):
    body = {"command": "evaluate", "config": LUMPED, "files": {"deviations.csv": devs}}
    if label is not None:
        body["label"] = label
    if names:
        body["file_names"] = names
    return body


# -- labels, search, paging ------------------------------------------------------------


def test_labels_search_and_paging(tmp_path):
    client = _app(tmp_path)
    ids = []
    for k in range(12):
        label = f"disc 47{k:02d}-B" if k % 3 else f"engine ESN-{k}"
        names = {"deviations.csv": f"measured_{k}.csv"}
        r = client.post("/api/v1/jobs", json=_job(label, names, DEVS.replace("p1", f"p{k}")))
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
        time.sleep(0.002)  # distinct created_at: a stable newest-first order
    job = client.get(f"/api/v1/jobs/{ids[4]}").json()
    assert job["label"] == "disc 4704-B"
    assert job["inputs"] == {"config": None, "files": {"deviations.csv": "measured_4.csv"}}
    assert job["partial"] is False
    # pages of 5, newest first, every job exactly once
    seen, offset, totals = [], 0, set()
    while offset is not None:
        page = client.get("/api/v1/jobs", params={"limit": 5, "offset": offset}).json()
        totals.add(page["total"])
        seen += [j["id"] for j in page["jobs"]]
        assert len(page["jobs"]) <= 5
        offset = page["next_offset"]
    assert seen == ids[::-1] and totals == {12}
    # search: label, the client's file name, the id, case-insensitive; % and _ are literal
    want_engine = {ids[k] for k in range(12) if k % 3 == 0}
    got = client.get("/api/v1/jobs", params={"q": "esn-", "limit": 100}).json()
    assert {j["id"] for j in got["jobs"]} == want_engine and got["total"] == 4
    got = client.get("/api/v1/jobs", params={"q": "MEASURED_7"}).json()
    assert [j["id"] for j in got["jobs"]] == [ids[7]]
    got = client.get("/api/v1/jobs", params={"q": ids[3][:10]}).json()
    assert [j["id"] for j in got["jobs"]] == [ids[3]]
    assert client.get("/api/v1/jobs", params={"q": "%"}).json()["total"] == 0
    assert client.get("/api/v1/jobs", params={"q": "d_s"}).json()["total"] == 0
    # a label is trimmed; blank means none
    r = client.post("/api/v1/jobs", json=_job("   ", devs=DEVS.replace("p1", "blank")))
    assert client.get(f"/api/v1/jobs/{r.json()['id']}").json()["label"] is None


def test_sequence_configs_only_with_a_balance_limit(tmp_path):
    configs = tmp_path / "configs"
    configs.mkdir()
    shutil.copy(QUICK, configs / "with_limit.toml")
    text = QUICK.read_text()
    (configs / "no_limit.toml").write_text(text.replace("balance_limit = 50.0\n", ""))
    (configs / "no_section.toml").write_text(text.split("[sequence]")[0])
    (configs / "zero_limit.toml").write_text(text.replace("50.0", "0.0"))
    (configs / "broken.toml").write_text("[sequence\n")
    (configs / "ounce.toml").write_text(text.replace('"g*mm"', '"oz*in"').replace("50.0", "0.7"))
    client = _app(tmp_path, configs=configs)
    every = client.get("/api/v1/configs").json()["configs"]
    assert len(every) == 6
    seq = client.get("/api/v1/configs", params={"command": "sequence"}).json()
    assert seq["configs"] == ["ounce.toml", "with_limit.toml"]
    details = {d["name"]: d for d in seq["details"]}
    assert details["with_limit.toml"]["sequence"] == {
        "balance_limit": 50.0,
        "moment_weight_unit": "g*mm",
    }
    assert details["ounce.toml"]["sequence"]["moment_weight_unit"] == "oz*in"
    assert details["with_limit.toml"]["n_blades"] == 26
    r = client.get("/api/v1/configs", params={"command": "sequenc"})
    assert r.status_code == 422 and r.json()["detail"].startswith("command:")


# -- Idempotency-Key ---------------------------------------------------------------------


def _idempotency(client):
    key = {"Idempotency-Key": f"k-{time.time_ns()}"}
    body = _job("disc 1")
    a = client.post("/api/v1/jobs", json=body, headers=key)
    b = client.post("/api/v1/jobs", json=body, headers=key)
    assert a.status_code == b.status_code == 201 and a.json()["id"] == b.json()["id"]
    c = client.post("/api/v1/jobs", json=_job("disc 2"), headers=key)
    assert c.status_code == 422 and c.json()["detail"].startswith("Idempotency-Key")
    # eight clients racing with one key: one job
    key = {"Idempotency-Key": f"race-{time.time_ns()}"}
    body = _job("race", devs=DEVS.replace("p1", "race"))
    with cf.ThreadPoolExecutor(8) as pool:
        answers = list(
            pool.map(lambda _: client.post("/api/v1/jobs", json=body, headers=key), range(8))
        )
    assert {r.status_code for r in answers} == {201}
    assert len({r.json()["id"] for r in answers}) == 1
    listed = client.get("/api/v1/jobs", params={"q": "race"}).json()
    assert listed["total"] == 1


def test_idempotency_key_sqlite(tmp_path):
    _idempotency(_app(tmp_path))


def _postgres_engine(tmp_path):
    url = os.environ.get("PATOPT_TEST_POSTGRES")
    if not url:
        pytest.skip("PATOPT_TEST_POSTGRES is not set (a postgresql:// URL; .ci/run sets one)")
    pytest.importorskip("psycopg2", reason="PostgreSQL needs psycopg2-binary")
    from sqlalchemy import text

    from patopt.service.db import database_url

    engine = make_engine(database_url(url, tmp_path))
    with engine.begin() as conn:
        conn.execute(text("DROP TABLE IF EXISTS patopt_jobs"))
    return engine


def test_idempotency_key_postgresql(tmp_path):
    engine = _postgres_engine(tmp_path)
    try:
        _idempotency(_app(tmp_path, engine=engine))
    finally:
        engine.dispose()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_an_older_job_table_gets_the_new_columns(tmp_path, backend):
    """A database made before labels, inputs and phases: upgraded in place, rows kept."""
    from sqlalchemy import inspect, text

    if backend == "sqlite":
        engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    else:
        engine = _postgres_engine(tmp_path)
    with engine.begin() as conn:
        conn.execute(
            text(
                "CREATE TABLE patopt_jobs (id VARCHAR(32) PRIMARY KEY, command VARCHAR(64), "
                "status VARCHAR(16), config TEXT, options TEXT, idempotency_key VARCHAR(200), "
                "request_digest VARCHAR(64), created_at FLOAT, started_at FLOAT, finished_at "
                "FLOAT, fraction FLOAT, eta_seconds FLOAT, lines TEXT, result TEXT, error TEXT, "
                "worker VARCHAR(120), heartbeat FLOAT, cancel_requested BOOLEAN, attempts INT)"
            )
        )
        conn.execute(
            text(
                "INSERT INTO patopt_jobs VALUES ('old1', 'evaluate', 'succeeded', '{}', '{}', "
                "NULL, NULL, 1.0, 1.0, 2.0, 1.0, 0.0, '[]', NULL, NULL, NULL, NULL, false, 1)"
            )
        )
    client = _app(tmp_path, engine=engine)
    cols = {c["name"] for c in inspect(engine).get_columns("patopt_jobs")}
    assert {"label", "inputs", "phase"} <= cols
    jobs = client.get("/api/v1/jobs").json()["jobs"]
    assert [(j["id"], j["label"], j["inputs"]) for j in jobs] == [("old1", None, None)]
    create_schema(engine)  # twice: nothing to add
    engine.dispose()


# -- progress by phase -------------------------------------------------------------------


def _messages(rounds, worst):
    """What a sequence job reports (the messages of patopt.sequencing.search), including
    a round that overshoots its budget and a search that stops early."""
    out = [(0.0, "sequence: 26 blades, best balance |U| = 0.1676 g*mm")]
    for phase in ["best"] + (["worst"] if worst else []):
        for r in range(1, rounds + 1):
            label = phase if r == 1 else f"{phase} {r}"
            for used in (100, 900, 1800, 2784):  # 2784/2600: the polish overshoots
                out.append((min(1.0, used / 2600), f"sequence {label}: {used}/2600 evaluations"))
            out.append((1.0, f"sequence {label} (polish): 866/2600 evaluations, x 1.3"))
    for i in (500, 1000):
        out.append((None, f"sequence random baseline: {i}/1000 orders"))
    out.append((1.0, "sequence: wrote out"))
    return out


@pytest.mark.parametrize("rounds, worst", [(1, False), (3, False), (2, True)])
def test_sequence_progress_is_monotone_and_by_phase(rounds, worst):
    config = {"sequence": {"effort": float(rounds), "worst": worst}}
    progress = _Progress(phases=SequencePhases.for_job(config, {}))
    fractions, phases = [], []
    for fraction, message in _messages(rounds, worst):
        progress(fraction, message)
        f, eta, _ = progress.snapshot()
        fractions.append(f)
        phases.append(progress.phase)
        assert eta is None or eta >= 0
    assert all(0 <= f <= 1 for f in fractions)
    assert all(b >= a for a, b in zip(fractions, fractions[1:])), fractions
    assert fractions[-1] == 1.0 and max(fractions[:-1]) < 1.0
    order = ["balance", "best"] + (["worst"] if worst else []) + ["baselines", "done"]
    assert list(dict.fromkeys(phases)) == order
    # each search round advances the bar by the same share (round 2 does not reset it)
    best = [f for f, p in zip(fractions, phases) if p == "best"]
    assert best[-1] > best[0] and len(set(best)) > rounds


def test_spare_replacement_progress_passes_its_fractions_on():
    progress = _Progress(phases=SequencePhases.for_job({"sequence": {}}, {}))
    for fraction, message in [(0.3, "replace: 12 single exchanges evaluated"), (0.2, None)]:
        progress(fraction, message)
    progress(0.9, "remove: 3 options evaluated")
    assert progress.snapshot()[0] == 0.9 and progress.phase == "remove"


def test_progress_of_other_commands_is_monotone_too():
    progress = _Progress()
    for fraction in (0.1, 0.5, 0.4, 2.0, None, 0.3):
        progress(fraction, "x")
    assert progress.snapshot()[0] == 1.0
    progress = _Progress()
    for line in ("trial 5/10", "trial 3/10", "trial 12/10 ETA 3 s"):
        progress(None, line)
    assert progress.snapshot()[0] == 1.0


# -- a real server: cancel hands back the best order so far ------------------------------


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    configs = tmp_path_factory.mktemp("configs") / "configs"
    shutil.copytree(ROOT / "configs", configs)
    shutil.copy(QUICK, configs)
    text = QUICK.read_text()
    (configs / "sequence_no_limit.toml").write_text(text.replace("balance_limit = 50.0\n", ""))
    srv = Server(
        tmp_path_factory.mktemp("serve"),
        "--configs",
        str(configs),
        "--allowed-host",
        "patopt.lab.example",
        "--allowed-host",
        "10.1.2.3",
        workers=1,
    )
    srv.start()
    yield srv
    srv.stop()


def _sequence_request(config="sequence_example.toml", label=None):
    body = {
        "command": "sequence",
        "server_config": config,
        "files": {"blades.csv": BLADES.read_text()},
        "file_names": {"blades.csv": "disc4711_blades.csv"},
    }
    if label:
        body["label"] = label
    return body


@pytest.fixture(scope="module")
def cancelled(server):
    """A long sequence job (the shipped example, effort 1), cancelled mid-search."""
    with server.client() as c:
        r = c.post("/api/v1/jobs", json=_sequence_request(label="ESN 990-123 cancelled"))
        assert r.status_code == 201, r.text
        job_id = r.json()["id"]
        t0 = time.time()
        while True:
            p = c.get(f"/api/v1/jobs/{job_id}/progress").json()
            if p["status"] == "running" and p["phase"] in ("best", "worst"):
                assert p["eta_kind"] == "at_most"  # a search may converge sooner
                assert 0 <= p["fraction"] < 1
                break
            assert p["status"] in ("queued", "running"), p
            assert time.time() - t0 < 240, p
            time.sleep(0.3)
        assert c.post(f"/api/v1/jobs/{job_id}/cancel").status_code == 200
        job = wait_for(c, job_id, timeout=120)
    return job


def test_cancel_returns_the_best_order_so_far_marked_partial(cancelled):
    job = cancelled
    assert job["status"] == "cancelled", job
    assert job["partial"] is True
    result = job["result"]
    assert result is not None and result["complete"] is False
    serials = [ln.split(",")[0] for ln in BLADES.read_text().splitlines()[1:] if ln.strip()]
    assert sorted(result["order"]) == sorted(serials)  # a whole order, every blade once
    assert result["unbalance"] <= 50.0  # balanced: within the limit
    assert job["progress"]["phase"] == "cancelled"


def test_allowed_host_and_origin_on_a_real_server(server):
    """``--allowed-host`` (repeatable) adds names; any other Host is refused (DNS
    rebinding), and without a token a foreign page may not submit (403)."""
    with server.client() as c:
        for host in ("patopt.lab.example", "patopt.lab.example:8000", "10.1.2.3", "localhost"):
            assert c.get("/api/v1/health", headers={"Host": host}).status_code == 200, host
        for host in ("evil.example", "patopt.lab.example.evil", "10.1.2.4"):
            r = c.get("/api/v1/health", headers={"Host": host})
            assert r.status_code == 421 and r.json()["detail"].startswith("Host"), host
        body = _sequence_request(QUICK.name)
        r = c.post("/api/v1/jobs", json=body, headers={"Origin": "http://evil.example"})
        assert r.status_code == 403 and r.json()["detail"].startswith("Origin")
        page = c.get("/docs")
        assert page.status_code == 200 and "/docs-assets/swagger-ui-bundle.js" in page.text
        assert c.get("/docs-assets/swagger-ui-bundle.js").status_code == 200


# -- a real browser ------------------------------------------------------------------------

CHROMIUM = os.environ.get("PATOPT_CHROMIUM", "/usr/bin/chromium")


def _browser():
    if not Path(CHROMIUM).exists() and not shutil.which(CHROMIUM):
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium; .ci/run does)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs playwright")
    return sync_api.sync_playwright()


def _boxes_overlap(a, b) -> bool:
    return not (
        a["x"] + a["width"] <= b["x"]
        or b["x"] + b["width"] <= a["x"]
        or a["y"] + a["height"] <= b["y"]
        or b["y"] + b["height"] <= a["y"]
    )


def _file(client, job_id, name):
    r = client.get(f"/api/v1/jobs/{job_id}/files/{name}")
    assert r.status_code == 200, (name, r.text)
    return r.text


def _csv_slots(text):
    """``{slot: serial}`` of sequence.csv: a line stating the slot convention, the header,
    then one row per slot numbered 1..N (read with the csv module: serials may be quoted)."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("slot,"))
    rows = list(csv.DictReader(lines[start:]))
    return {int(r["slot"]): r["serial"] for r in rows}


def test_browser_build_sheet(server, cancelled, tmp_path):
    pw = _browser()
    with server.client() as c, pw as p:
        before = c.get("/api/v1/jobs").json()["total"]
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(server.url + "/#sequence")
        page.wait_for_selector("#seq-config option", state="attached")
        offered = page.eval_on_selector_all("#seq-config option", "os => os.map(o => o.value)")
        assert QUICK.name in offered and "sequence_no_limit.toml" not in offered
        assert all(not name.startswith(("fan26", "quickstart")) for name in offered)
        page.select_option("#seq-config", QUICK.name)
        assert "50 g*mm" in page.inner_text("#seq-limit")
        page.fill("#seq-label", "disc 4711-B")
        page.set_input_files("#seq-blades", str(BLADES))
        page.dblclick("#seq-form button[type=submit]")  # a double click: one job
        page.wait_for_selector("#seq-table tbody tr", timeout=240_000)
        page.wait_for_selector("#seq-polar text.slotno")
        jobs = c.get("/api/v1/jobs", params={"limit": 100}).json()
        assert jobs["total"] == before + 1
        job = next(j for j in jobs["jobs"] if j["label"] == "disc 4711-B")
        assert job["inputs"]["files"] == {"blades.csv": "sequence_blades.csv"}
        # the page's slots are the files' slots
        data = json.loads(_file(c, job["id"], "sequence.json"))
        want = {k + 1: s for k, s in enumerate(data["order"])}
        if data.get("slots"):
            assert {s["slot"]: s["serial"] for s in data["slots"]} == want
        assert _csv_slots(_file(c, job["id"], "sequence.csv")) == want
        rows = page.locator("#seq-table tbody tr")
        shown = {
            int(rows.nth(i).locator("td.slot").inner_text()): rows.nth(i)
            .locator("td.serial")
            .inner_text()
            for i in range(rows.count())
        }
        assert shown == want
        # the map: slot k at (k-1)/N of a turn clockwise from the top, numbered as the table
        svg = page.locator("#seq-polar")
        box = svg.bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        n = len(want)
        marks = page.locator("#seq-polar text.slotno")
        assert marks.count() == n
        for i in range(n):
            b = marks.nth(i).bounding_box()
            k = int(marks.nth(i).get_attribute("data-slot"))
            x, y = b["x"] + b["width"] / 2 - cx, b["y"] + b["height"] / 2 - cy
            angle = math.degrees(math.atan2(x, -y)) % 360  # clockwise from the top
            want_angle = 360 * (k - 1) / n
            assert abs((angle - want_angle + 180) % 360 - 180) < 4, (k, angle, want_angle)
        text = page.inner_text("#seq-result")
        assert "reference mark" in text.lower() or "reference mark" in svg.inner_html()
        assert "clockwise" in text and "g*mm" in svg.inner_html()
        assert page.locator("#seq-unbalance").count() == 1
        # with the files side's `slots` in sequence.json, the page numbers by them
        got = page.evaluate(
            """() => slotsOf({order: ["A", "B", "C", "D"], slots: [
                {slot: 1, serial: "A", angle_deg: 0, deviation: 0.01, moment_weight: 5},
                {slot: 2, serial: "B", angle_deg: 90, deviation: 0.0, moment_weight: 5},
                {slot: 3, serial: "C", angle_deg: 180, deviation: 0.0, moment_weight: 5},
                {slot: 4, serial: "D", angle_deg: 270, deviation: 0.0, moment_weight: 5}]})
              .map(s => [s.slot, s.serial, s.angle_deg])"""
        )
        assert got == [[1, "A", 0], [2, "B", 90], [3, "C", 180], [4, "D", 270]]
        got = page.evaluate("() => slotsOf({order: ['A', 'B']}).map(s => [s.slot, s.angle_deg])")
        assert got == [[1, 0], [2, 180]]
        html = page.evaluate(
            """() => sequenceView({id: "x", status: "succeeded"},
                {order: ["A", "B"], balance_limit: null, unbalance: 2397.0,
                 moment_weight_unit: "g*mm"})"""
        )
        assert 'id="seq-nolimit"' in html and "2397 g*mm" in html
        # a tablet: the map never covers the table
        for width in (768, 1024, 1280):
            page.set_viewport_size({"width": width, "height": 1000})
            t = page.locator("#seq-table").bounding_box()
            s = svg.bounding_box()
            assert not _boxes_overlap(t, s), (width, t, s)
            assert t["x"] + t["width"] <= width + 1  # the table fits the screen
        page.set_viewport_size({"width": 768, "height": 1000})
        page.screenshot(path=str(tmp_path / "sheet_tablet.png"), full_page=True)
        # the printed sheet: time, label, config, blade file
        page.emulate_media(media="print")
        head = page.inner_text(".sheet-head")
        assert "disc 4711-B" in head and QUICK.name in head and "sequence_blades.csv" in head
        assert page.inner_text("#sheet-time").strip() not in ("", "-")
        page.emulate_media(media="screen")
        # the jobs list: label and input file names, searchable
        page.goto(server.url + "/#jobs")
        page.fill("#jobs-q", "4711-B")
        page.wait_for_function("document.querySelectorAll('#jobs-body tr[data-id]').length === 1")
        row = page.inner_text("#jobs-body tr[data-id]")
        assert "disc 4711-B" in row and "sequence_blades.csv" in row
        # a cancelled job's page: the partial order
        page.goto(server.url + f"/#job/{cancelled['id']}")
        page.wait_for_selector("#job-view #seq-partial")
        rows = page.locator("#job-view #seq-table tbody tr")
        assert rows.count() == len(cancelled["result"]["order"])
        assert [rows.nth(i).locator("td.serial").inner_text() for i in range(rows.count())] == (
            cancelled["result"]["order"]
        )
        assert "partial" in page.inner_text("#job-view #seq-partial").lower()
        browser.close()
        assert not errors
