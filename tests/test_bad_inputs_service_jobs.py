"""Bad requests on the jobs list, labels, Idempotency-Key, Origin and Host (issue 19).

One table, in-process (no worker): every case must answer 4xx with a one-line detail
naming the field, and leave no job behind.
"""

from __future__ import annotations

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("sqlalchemy")

from fastapi.testclient import TestClient  # noqa: E402

from patopt.service.app import Settings, create_app  # noqa: E402
from patopt.service.db import create_schema, make_engine  # noqa: E402

LUMPED = (
    '[model]\ntype = "lumped"\nn_blades = 6\nblade_mass = 1.0\ndisc_mass = 1.0\n'
    "blade_stiffness = 1.0\ndisc_stiffness = 1.0\ncoupling_stiffness = 0.05\n"
    'loss_factor = 0.003\nmistuning = "mass"\n[excitation]\nengine_orders = [1]\n'
)
GOOD = {"command": "evaluate", "config": LUMPED}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("svcjobs")
    (root / "jobs").mkdir()
    engine = make_engine(f"sqlite:///{root / 'jobs.db'}")
    create_schema(engine)
    settings = Settings(
        engine=engine,
        data_dir=root,
        workers=0,
        allowed_hosts=frozenset({"testserver", "localhost", "127.0.0.1"}),
    )
    client = TestClient(create_app(settings))
    used = client.post("/api/v1/jobs", json=GOOD, headers={"Idempotency-Key": "used-key"})
    assert used.status_code == 201
    return {"client": client, "root": root}


def _labels():
    bad = {
        "label-101-chars": "x" * 101,
        "label-1000-chars": "disc " * 200,
        "label-newline": "disc\n4711",
        "label-cr": "disc\r4711",
        "label-tab": "disc\t4711",
        "label-nul": "disc\x004711",
        "label-escape": "disc\x1b[31m",
        "label-bell": "\x07disc",
        "label-del": "disc\x7f",
        "label-c1": "disc\x85",
        "label-line-separator": "disc\u20284711",
        "label-paragraph-separator": "disc\u2029",
        "label-zero-width": "disc\u200b4711",
        "label-bidi-override": "disc\u202e1174",
        "label-bom": "\ufeffdisc",
    }
    cases = [
        (k, "post", "/api/v1/jobs", {"json": {**GOOD, "label": v}}, 422, "label")
        for k, v in bad.items()
    ]
    for k, v in {"label-number": 4711, "label-list": ["a"], "label-table": {"a": 1}}.items():
        cases.append((k, "post", "/api/v1/jobs", {"json": {**GOOD, "label": v}}, 422, "label"))
    form = {"command": "evaluate", "config": LUMPED}
    for k, v in {"form-label-newline": "a\nb", "form-label-long": "y" * 150}.items():
        cases.append((k, "post", "/api/v1/jobs/form", {"data": {**form, "label": v}}, 422, "label"))
    return cases


def _file_names():
    files = {"deviations.csv": "p,0,0,0,0,0,0\n"}
    bad = {
        "names-unknown-key": {"blades.csv": "x.csv"},
        "names-newline": {"deviations.csv": "a\nb.csv"},
        "names-nul": {"deviations.csv": "a\x00.csv"},
        "names-too-long": {"deviations.csv": "n" * 201},
        "names-not-text": {"deviations.csv": 5},
    }
    cases = []
    for k, v in bad.items():
        body = {**GOOD, "files": files, "file_names": v}
        cases.append((k, "post", "/api/v1/jobs", {"json": body}, 422, "file_names"))
    body = {**GOOD, "file_names": ["x"]}
    cases.append(("names-list", "post", "/api/v1/jobs", {"json": body}, 422, "file_names"))
    return cases


def _paging():
    bad = {
        "limit-zero": ({"limit": 0}, "limit"),
        "limit-negative": ({"limit": -5}, "limit"),
        "limit-too-big": ({"limit": 10_001}, "limit"),
        "limit-huge": ({"limit": 10**30}, "limit"),
        "limit-text": ({"limit": "all"}, "limit"),
        "limit-float": ({"limit": 2.5}, "limit"),
        "limit-empty": ({"limit": ""}, "limit"),
        "limit-nan": ({"limit": "nan"}, "limit"),
        "offset-negative": ({"offset": -1}, "offset"),
        "offset-text": ({"offset": "next"}, "offset"),
        "offset-float": ({"offset": 0.5}, "offset"),
        "offset-huge": ({"offset": 10**12}, "offset"),
        "q-too-long": ({"q": "q" * 101}, "q"),
        "q-newline": ({"q": "a\nb"}, "q"),
        "q-nul": ({"q": "a\x00b"}, "q"),
        "q-escape": ({"q": "\x1b[2J"}, "q"),
        "q-line-separator": ({"q": "disc\u2028"}, "q"),
        "limit-bool": ({"limit": "true"}, "limit"),
        "offset-empty": ({"offset": ""}, "offset"),
        "offset-hex": ({"offset": "0x10"}, "offset"),
        "status-unknown": ({"status": "done"}, "status"),
        "status-case": ({"status": "Running"}, "status"),
    }
    cases = [(k, "get", "/api/v1/jobs", {"params": p}, 422, w) for k, (p, w) in bad.items()]
    for k, c in {"configs-command-unknown": "sequenc", "configs-command-sql": "x' OR 1=1"}.items():
        cases.append((k, "get", "/api/v1/configs", {"params": {"command": c}}, 422, "command"))
    return cases


def _keys():
    bad = {
        "key-201-chars": "k" * 201,
        "key-space": "my key",
        "key-latin1": "schl\xfcssel".encode("latin-1"),
        "key-empty": "",
        "key-tab": "a\tb",
    }
    cases = []
    for k, v in bad.items():
        headers = {"Idempotency-Key": v}
        cases.append(
            (k, "post", "/api/v1/jobs", {"json": GOOD, "headers": headers}, 422, "Idempotency-Key")
        )
    other = {**GOOD, "label": "another request"}
    cases.append(
        ("key-reused-for-another-request", "post", "/api/v1/jobs",
         {"json": other, "headers": {"Idempotency-Key": "used-key"}}, 422, "Idempotency-Key")
    )  # fmt: skip
    form = {"command": "evaluate", "config": LUMPED}
    cases.append(
        ("form-key-space", "post", "/api/v1/jobs/form",
         {"data": form, "headers": {"Idempotency-Key": "a b"}}, 422, "Idempotency-Key")
    )  # fmt: skip
    return cases


def _origins():
    foreign = [
        {"Origin": "http://evil.example"},
        {"Origin": "null"},
        {"Origin": "http://testserver.evil.example"},
        {"Origin": "http://localhost:9999"},
        {"Referer": "http://evil.example/attack.html"},
        {"Referer": "not a url"},
    ]
    routes = [
        ("post", "/api/v1/jobs", {"json": GOOD}),
        ("post", "/api/v1/jobs/form", {"data": {"command": "evaluate", "config": LUMPED}}),
        ("post", "/api/v1/jobs/x/cancel", {}),
        ("post", "/api/v1/jobs/x/resubmit", {}),
        ("delete", "/api/v1/jobs/x", {}),
    ]
    cases = []
    for i, h in enumerate(foreign):
        for method, url, kw in routes:
            cases.append(
                (f"origin-{i}-{method}-{url}", method, url, {**kw, "headers": h}, 403, "Origin")
            )
    hosts = [
        "evil.example",
        "rebound.attacker.example:8000",
        "127.0.0.2",
        "localhost.evil",
        "[::2]:80",
    ]
    for h in hosts:
        for method, url, kw in routes[:1] + [("get", "/api/v1/jobs", {}), ("get", "/", {})]:
            cases.append(
                (
                    f"host-{h}-{method}-{url}",
                    method,
                    url,
                    {**kw, "headers": {"Host": h}},
                    421,
                    "Host",
                )
            )
    return cases


def _all():
    return _labels() + _file_names() + _paging() + _keys() + _origins()


def test_bad_requests_on_the_new_routes_and_headers(world):
    client, root = world["client"], world["root"]
    before = set((root / "jobs").iterdir())
    total = len(client.get("/api/v1/jobs").json()["jobs"])
    problems, tried = [], 0
    for case_id, method, url, kw, status, word in _all():
        tried += 1
        r = getattr(client, method)(url, **kw)
        try:
            detail = r.json().get("detail", "")
        except ValueError:
            detail = r.text
        bad = []
        if r.status_code != status:
            bad.append(f"status {r.status_code} (want {status})")
        if not isinstance(detail, str) or "\n" in detail:
            bad.append("not one line")
        elif word.lower() not in detail.lower():
            bad.append(f"does not name {word!r}")
        now = set((root / "jobs").iterdir())
        if now != before:
            bad.append("left a job folder")
            before = now
        if bad:
            problems.append(f"{case_id}: {', '.join(bad)}: {r.text[:200]}")
    assert not problems, f"{len(problems)} of {tried} cases:\n" + "\n".join(problems)
    assert len(client.get("/api/v1/jobs").json()["jobs"]) == total
    assert tried >= 100, tried


def test_good_values_next_to_the_bad_ones_are_served(world):
    client = world["client"]
    for label in ("x" * 100, "disc 4711-B", "Scheibe Nr. 12 ÄÖÜ", "  trimmed  "):
        r = client.post("/api/v1/jobs", json={**GOOD, "label": label})
        assert r.status_code == 201, (label, r.text)
    for params in ({"limit": 1}, {"limit": 10_000}, {"offset": 10**9}, {"q": "x" * 100}):
        assert client.get("/api/v1/jobs", params=params).status_code == 200, params
    key = {"Idempotency-Key": "k" * 200}
    assert client.post("/api/v1/jobs", json=GOOD, headers=key).status_code == 201
    for h in ({"Origin": "http://testserver"}, {"Referer": "http://testserver/#sequence"}, {}):
        r = client.post("/api/v1/jobs", json={**GOOD, "label": "same origin"}, headers=h)
        assert r.status_code == 201, (h, r.text)
