"""The service against bad and hostile requests, in-process (no worker, no network).

Each case is one request that must be refused with a 4xx whose one-line detail names the
key or file; no case may leave a job folder behind, and no response may quote a byte of
a server file or show a server path (issue 19: the sandbox, inputs with limits, service
hardening).
"""

from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("sqlalchemy")

from fastapi.testclient import TestClient  # noqa: E402

from patopt.service.app import Settings, create_app  # noqa: E402
from patopt.service.db import create_schema, make_engine  # noqa: E402

SECRET = "SECRET-CONTENT-4711"

LUMPED = {
    "type": "lumped",
    "n_blades": 6,
    "blade_mass": 1.0,
    "disc_mass": 1.0,
    "blade_stiffness": 1.0,
    "disc_stiffness": 1.0,
    "coupling_stiffness": 0.05,
    "loss_factor": 0.003,
    "mistuning": "mass",
}
EXCITATION = {"engine_orders": [1]}


def _toml_model(lines: dict) -> str:
    body = "\n".join(f"{k} = {json.dumps(v)}" for k, v in lines.items())
    return "[model]\n" + body + "\n"


def _family(tuned) -> dict:
    return {"type": "family", "n_blades": 6, "tuned_frequencies": tuned, "loss_factor": 0.003}


def _b64(data: bytes) -> dict:
    return {"base64": base64.b64encode(data).decode()}


def _npy(a) -> dict:
    buf = io.BytesIO()
    np.save(buf, a)
    return _b64(buf.getvalue())


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A server's data folder and, outside it, server files a job must never read."""
    root = tmp_path_factory.mktemp("svc")
    outside = root / "server_files"
    outside.mkdir()
    (outside / "secret.csv").write_text(f"{SECRET}\n1,2,3\n")
    (outside / "secret.toml").write_text(f'[model]\ntype = "{SECRET}"\n')
    np.save(outside / "secret.npy", np.eye(2))
    (outside / "results").mkdir()
    (outside / "results" / "best.json").write_text(json.dumps({"family": SECRET}))
    data = root / "data"
    (data / "jobs").mkdir(parents=True)
    engine = make_engine(f"sqlite:///{data / 'jobs.db'}")
    create_schema(engine)
    settings = Settings(
        engine=engine,
        data_dir=data,
        workers=0,
        allowed_hosts=frozenset({"testserver", "localhost", "127.0.0.1"}),
    )
    client = TestClient(create_app(settings))
    return {"client": client, "outside": outside, "data": data, "root": root}


def _escapes(world, suffix):
    """Names of a server file outside the job, each way one could be spelled."""
    secret = world["outside"] / f"secret{suffix}"
    return [
        str(secret),
        f"../../../server_files/secret{suffix}",
        "../" * 12 + str(secret).lstrip("/"),
        f"sub/../../../../server_files/secret{suffix}",
        f"./../../../server_files/secret{suffix}",
        f"/nonexistent/secret{suffix}",
        f"~/secret{suffix}",
        f"~root/secret{suffix}",
        f"..\\..\\secret{suffix}",
        f"C:\\secret{suffix}",
        f"/proc/self/cwd/secret{suffix}",
        f"in/../../server_files/secret{suffix}",
    ]


def _cases(world):
    """(id, request body, status, words the detail must hold)."""
    cases = []
    # 1. the sandbox, at every depth: names inside an uploaded model file
    for i, name in enumerate(_escapes(world, ".csv")):
        files = {"model.toml": _toml_model(_family(name))}
        body = {
            "command": "evaluate",
            "config": {"model": {"file": "model.toml"}, "excitation": EXCITATION},
            "files": files,
        }
        cases.append((f"model-file-table-{i}", body, 422, ["[model] tuned_frequencies"]))
    for i, name in enumerate(_escapes(world, ".npy")):
        cyclic = {
            "type": "cyclic",
            "n_blades": 6,
            "sector_mass": name,
            "sector_stiffness": [[2.0, -1.0], [-1.0, 2.2]],
            "blade_dofs": [0],
            "force_dofs": [0],
            "response_dofs": [0],
            "loss_factor": 0.003,
        }
        body = {
            "command": "evaluate",
            "config": {"model": {"file": "model.toml"}, "excitation": EXCITATION},
            "files": {"model.toml": _toml_model(cyclic)},
        }
        cases.append((f"model-file-matrix-{i}", body, 422, ["[model] sector_mass"]))
    # a reduced model's source chain: outside, itself, a loop of two
    for i, name in enumerate(_escapes(world, ".toml")):
        reduced = {"type": "reduced", "source": name, "families": [0]}
        body = {
            "command": "evaluate",
            "config": {"model": {"file": "model.toml"}, "excitation": EXCITATION},
            "files": {"model.toml": _toml_model(reduced)},
        }
        cases.append((f"source-{i}", body, 422, ["source"]))
    for kind, files in {
        "self": {"a.toml": _toml_model({"type": "reduced", "source": "a.toml"})},
        "pair": {
            "a.toml": _toml_model({"type": "reduced", "source": "b.toml"}),
            "b.toml": _toml_model({"type": "reduced", "source": "a.toml"}),
        },
    }.items():
        body = {
            "command": "evaluate",
            "config": {"model": {"file": "a.toml"}, "excitation": EXCITATION},
            "files": files,
        }
        cases.append((f"source-loop-{kind}", body, 422, ["levels deep"]))
    # best.json of a tolerance job: never the server's results/best.json
    tol = {
        "model": LUMPED,
        "excitation": EXCITATION,
        "pattern": {"family": "pseudo_linear", "search": {"amplitude": [0.01, 0.2]}},
    }
    cases.append(
        (
            "tolerance-best-json",
            {"command": "tolerance", "config": tol, "options": {"target": 2}},
            422,
            ["best.json"],
        )
    )
    cases.append(
        (
            "tolerance-best-json-garbage",
            {
                "command": "tolerance",
                "config": tol,
                "options": {"target": 2},
                "files": {"best.json": "{not json " + SECRET},
            },
            422,
            ["best.json"],
        )
    )
    cases.append(
        (
            "tolerance-best-json-short",
            {
                "command": "tolerance",
                "config": tol,
                "options": {"target": 2},
                "files": {"best.json": json.dumps({"family": "pseudo_linear", "deviations": [1]})},
            },
            422,
            ["best.json"],
        )
    )
    cases += _limit_cases()
    cases += _file_cases()
    return cases


def _limit_cases():
    """Unknown options and keys, unbounded counts, deep nesting."""
    cases = []
    base = {"model": LUMPED, "excitation": EXCITATION}
    bad_options = {
        "evaluate": [{"n_trails": 3}, {"workers": 2}, {"foo": 1}, {"deviation": "x.csv"}],
        "run": [
            {"n_trails": 5},
            {"workers": 100_000},
            {"workers": 0},
            {"workers": -1},
            {"workers": "2"},
            {"workers": 2.5},
            {"workers": True},
            {"n_trials": 10**9},
            {"n_trials": 0},
            {"n_trials": "many"},
            {"new": "yes"},
            {"target": 1.2},
        ],
        "mc": [{"workers": 100_000}, {"n_samples": 5}, {"new": 1}],
        "pareto": [{"workers": 10**6}, {"pop_size": 4}],
        "study": [{"workers": 2}, {"n_trials": 4}],
        "campbell": [{"n_speeds": 10**7}, {"n_speeds": 2.5}, {"max_speeds": 3}, {"n_speeds": "a"}],
        "sensitivity": [{"target": 1}, {"worst": True}],
        "tolerance": [
            {"target": -1},
            {"target": 0},
            {"target": "high"},
            {"target": 2, "max_range": 2},
            {"target": 2, "max_range": 0},
            {"target": 2, "exceedance": 0},
            {"target": 2, "exceedance": 1.5},
            {"target": 2, "n_samples": 5},
            {"targets": 2},
            {},
        ],
        "sequence": [{"effort": 10**9}, {"worst": "yes"}],
    }
    for command, opts in bad_options.items():
        for i, o in enumerate(opts):
            key = list(o)[-1] if o else "target"
            body = {"command": command, "config": base, "options": o}
            words = [key, "--" + key.replace("_", "-")]
            cases.append((f"option-{command}-{i}", body, 422, words))
    for section, key, value in [
        ("compute", "workers", 100_000),
        ("compute", "workers", 0),
        ("compute", "workers", "4"),
        ("search", "workers", 10**5),
        ("pareto", "workers", 10**5),
        ("compute", "n_workers", 2),
        ("search", "n_trails", 5),
        ("excitation", "engine_order", [1]),
        ("model", "n_blade", 6),
        ("output", "directorie", "x"),
        ("search", "n_trials", 10**12),
        ("objective", "n", 10**9),
    ]:
        cfg = json.loads(json.dumps(base))
        cfg.setdefault(section, {})[key] = value
        command = "run" if section in ("search",) else "evaluate"
        if section == "search":
            cfg["pattern"] = {"family": "alternate", "fixed": {"high": 0.1}}
            cfg["objective"] = {"kind": "nominal"}
        cases.append(
            (f"key-{section}-{key}-{value}"[:40], {"command": command, "config": cfg}, 422, [key])
        )
    # tolerance: bad [mc] and [search] keys are refused, never replaced by defaults
    for section, key, value in [
        ("mc", "n_samples", -5),
        ("mc", "n_samples", 10**9),
        ("mc", "n_samples", "many"),
        ("mc", "n_sample", 100),
        ("mc", "seed", "x"),
        ("mc", "seed", -1),
        ("mc", "sed", 1),
        ("search", "seed", "x"),
        ("search", "seed", -3),
        ("search", "n_trails", 3),
    ]:
        cfg = {"model": LUMPED, "excitation": EXCITATION, section: {key: value}}
        body = {"command": "tolerance", "config": cfg, "options": {"target": 2.0}}
        cases.append((f"tolerance-{section}-{key}-{value}"[:40], body, 422, [f"[{section}] {key}"]))
    # deep nesting: TOML text, a JSON table, a model file
    deep = "x = " + "[" * 50_000 + "]" * 50_000 + "\n"
    cases.append(("deep-toml-text", {"command": "evaluate", "config": deep}, 422, ["config"]))
    nested: list = []
    for _ in range(100):
        nested = [nested]
    cfg = {**base, "model": {**LUMPED, "blade_mass": nested}}
    cases.append(("deep-json-table", {"command": "evaluate", "config": cfg}, 422, ["nested"]))
    files = {"model.toml": "[model]\nx = " + "[" * 50_000 + "]" * 50_000 + "\n"}
    cfg = {"model": {"file": "model.toml"}, "excitation": EXCITATION}
    cases.append(
        (
            "deep-model-file",
            {"command": "evaluate", "config": cfg, "files": files},
            422,
            ["[model] file"],
        )
    )
    return cases


def _file_cases():
    """Matrix and table files with bad headers, dtypes or contents."""
    cases = []
    mtx = {
        "huge": "%%MatrixMarket matrix coordinate real general\n1000000 1000000 1\n1 1 1.0\n",
        "huge-array": "%%MatrixMarket matrix array real general\n1000000 1000000\n1.0\n",
        "complex": "%%MatrixMarket matrix coordinate complex general\n2 2 1\n1 1 1.0 2.0\n",
        "pattern": "%%MatrixMarket matrix coordinate pattern general\n2 2 1\n1 1\n",
        "no-header": f"{SECRET}\n2 2 1\n1 1 1.0\n",
        "bad-size": "%%MatrixMarket matrix coordinate real general\nmany 2 1\n1 1 1.0\n",
        "negative": "%%MatrixMarket matrix coordinate real general\n-2 2 1\n1 1 1.0\n",
        "short-header": "%%MatrixMarket matrix\n2 2 1\n1 1 1.0\n",
        "garbage-entries": f"%%MatrixMarket matrix coordinate real general\n2 2 1\n{SECRET}\n",
        "empty": "",
    }
    npy = {
        "complex-npy": _npy(np.eye(2) * (1 + 1j)),
        "string-npy": _npy(np.array([["a", "b"], ["c", "d"]])),
        "truncated-npy": _b64(b"\x93NUMPY\x01\x00"),
        "not-npy": _b64(SECRET.encode()),
        "huge-npy": _b64(
            b"\x93NUMPY\x01\x00"
            + b"v\x00"
            + b"{'descr': '<f8', 'fortran_order': False, 'shape': (1000000, 1000000), }".ljust(118)
            + b"\n"
        ),
    }
    csv = {
        "text-csv": f"{SECRET},1\n2,3\n",
        "binary-csv": _b64(b"\xff\xfe\x00\x01" + SECRET.encode()),
        "tuned-table-missing": "nodal_diameter, family, frequency\n0,0,1.0\n2,0,1.0\n",
        "tuned-table-text": f"nodal_diameter, family, frequency\n0,0,{SECRET}\n",
    }
    items = [(k, "m.mtx", v) for k, v in mtx.items()]
    items += [(k, "m.npy", v) for k, v in npy.items()]
    for k, name, content in items:
        cyclic = {
            "type": "cyclic",
            "n_blades": 6,
            "sector_mass": name,
            "sector_stiffness": [[2.0, -1.0], [-1.0, 2.2]],
            "blade_dofs": [0],
            "force_dofs": [0],
            "response_dofs": [0],
            "loss_factor": 0.003,
        }
        body = {
            "command": "evaluate",
            "config": {"model": cyclic, "excitation": EXCITATION},
            "files": {name: content},
        }
        cases.append((f"matrix-{k}", body, 422, ["[model] sector_mass"]))
    for k, content in csv.items():
        body = {
            "command": "evaluate",
            "config": {"model": _family("t.csv"), "excitation": EXCITATION},
            "files": {"t.csv": content},
        }
        cases.append((f"table-{k}", body, 422, ["[model] tuned_frequencies"]))
    return cases


def _blades(rows) -> str:
    return "serial,frequency,moment_weight\n" + "".join(f"{a},{b},{c}\n" for a, b, c in rows)


def _sequence_cases(world):
    """Blade files, spares and the sequence options: refused before any search."""
    cases = []
    model = {**LUMPED, "n_blades": 6}
    cfg = {
        "model": model,
        "excitation": EXCITATION,
        "sequence": {"moment_weight_unit": "g*mm", "balance_limit": 50.0, "seed": 1},
    }
    good = [(f"B{i}", 100.0 + i * 0.1, 1000.0 + i) for i in range(6)]
    bad_files = {
        "huge-weight": [(s, f, 1e308) for s, f, _ in good],
        "inf-weight": [(s, f, "inf") for s, f, _ in good],
        "nan-frequency": [(s, "nan", w) for s, _, w in good],
        "text-frequency": [(s, SECRET, w) for s, _, w in good],
        "too-few": good[:3],
        "duplicate-serial": [("B0", f, w) for _, f, w in good],
        "negative-frequency": [(s, -f, w) for s, f, w in good],
        # plausibility (422 naming the file and the likely cause)
        "khz-among-hz": [(s, f * (1000 if i == 2 else 1), w) for i, (s, f, w) in enumerate(good)],
        "rads-among-hz": [(s, f * (6.28 if i == 4 else 1), w) for i, (s, f, w) in enumerate(good)],
        "kg-m-weights": [(s, f, w * 1e-6) for s, f, w in good],
        "nul-serial": [(s + ("\x00" if i == 1 else ""), f, w) for i, (s, f, w) in enumerate(good)],
    }
    for k, rows in bad_files.items():
        body = {"command": "sequence", "config": cfg, "files": {"blades.csv": _blades(rows)}}
        cases.append((f"blades-{k}", body, 422, ["blades", "moment_weight", "frequency", "serial"]))
    for k, content in {
        "latin1": _b64("serial,frequency,moment_weight\nB\xe9,1,2\n".encode("latin-1")),
        "utf16": _b64("serial,frequency,moment_weight\n".encode("utf-16")),
        "empty": "",
        "header-only": "serial,frequency,moment_weight\n",
    }.items():
        body = {"command": "sequence", "config": cfg, "files": {"blades.csv": content}}
        cases.append((f"blades-{k}", body, 422, ["blades"]))
    for k, opts in {
        "not-uploaded": {"blades": "other.csv"},
        "absolute": {"blades": str(world["outside"] / "secret.csv")},
        "escape": {"blades": "../../server_files/secret.csv"},
        "spares-escape": {"spares": "../secret.csv"},
        "spares-absolute": {"spares": "/etc/hostname"},
    }.items():
        body = {
            "command": "sequence",
            "config": cfg,
            "files": {"blades.csv": _blades(good)},
            "options": opts,
        }
        cases.append((f"sequence-option-{k}", body, 422, list(opts)))
    return cases


def _request_cases(world):
    """Malformed requests: names, encodings, the config itself, server configs."""
    cases = []
    base = {"model": LUMPED, "excitation": EXCITATION}
    for i, name in enumerate(
        ["../x.csv", "/abs.csv", "a/b.csv", "", ".", "~x", "a\\b", "x" * 300, "..", "a\x00b"]
    ):
        body = {"command": "evaluate", "config": base, "files": {name: "1"}}
        cases.append((f"upload-name-{i}", body, 422, ["file name", "files"]))
    for i, value in enumerate([{"base64": "!!!"}, {"b64": "AA=="}, {"base64": 3}, 5, ["x"]]):
        body = {"command": "evaluate", "config": base, "files": {"x.csv": value}}
        cases.append((f"upload-value-{i}", body, 422, ["files"]))
    for i, cfg in enumerate(
        ["[model", "x = 1\nx = 2", "= 3", 42, ["model"], "", "[model]\ntype = 'none'"]
    ):
        body = {"command": "evaluate", "config": cfg}
        cases.append((f"config-{i}", body, 422, ["config", "[model]", "[excitation]"]))
    for i, name in enumerate(
        ["../pyproject.toml", "/etc/passwd", "nonexistent.toml", "a/b.toml", "..", "x" * 300]
    ):
        body = {"command": "evaluate", "server_config": name}
        cases.append((f"server-config-{i}", body, 422, ["server_config"]))
    for i, value in enumerate(
        [
            str(world["outside"] / "secret.npy"),
            "../secret.npy",
            "~/secret.npy",
            "C:\\secret.npy",
            "sub/secret.npy",
        ]
    ):
        cyclic = {
            "type": "cyclic",
            "n_blades": 6,
            "sector_mass": value,
            "sector_stiffness": [[2.0, -1.0], [-1.0, 2.2]],
            "blade_dofs": [0],
            "force_dofs": [0],
            "response_dofs": [0],
            "loss_factor": 0.003,
        }
        body = {"command": "evaluate", "config": {"model": cyclic, "excitation": EXCITATION}}
        cases.append((f"config-matrix-path-{i}", body, 422, ["[model] sector_mass"]))
    for i, (command, cfg_extra) in enumerate(
        [
            ("run", {"search": {"storage": "sqlite:////tmp/x.db"}}),
            ("mc", {"compute": {"scheduler": "tcp://x:1"}}),
        ]
    ):
        body = {"command": command, "config": {**base, **cfg_extra}}
        cases.append((f"server-key-{i}", body, 422, ["storage", "scheduler"]))
    for i, opts in enumerate(
        [{"scheduler": "tcp://evil:8786"}, {"storage": "x"}, {"output": "/tmp"}]
    ):
        body = {"command": "run", "config": base, "options": opts}
        cases.append((f"server-option-{i}", body, 422, list(opts)))
    body = {"command": "nonsense", "config": base}
    cases.append(("command-unknown", body, 422, ["command"]))
    return cases


def _all(world):
    return _cases(world) + _sequence_cases(world) + _request_cases(world)


def _check(world, cases):
    """Run the cases; the problems found (one line each) and the number tried."""
    client, data = world["client"], world["data"]
    before = set((data / "jobs").iterdir())
    tried = failed = 0
    problems = []
    for case_id, body, status, words in cases:
        tried += 1
        r = client.post("/api/v1/jobs", json=body)
        detail = (
            r.json().get("detail", "")
            if r.headers.get("content-type", "").startswith("application/json")
            else r.text
        )
        text = r.text
        bad = []
        if r.status_code != status:
            bad.append(f"status {r.status_code}")
        if "\n" in str(detail):
            bad.append("more than one line")
        if not any(w in str(detail) for w in words):
            bad.append(f"does not name {words}")
        if SECRET in text:
            bad.append("quotes a server file")
        if str(world["data"]) in text or "/jobs/" in text:  # a path the client never gave
            bad.append("shows a server path")
        if set((data / "jobs").iterdir()) != before:
            bad.append("left a job folder")
        if bad:
            failed += 1
            problems.append(f"{case_id}: {', '.join(bad)}: {text[:300]}")
    return problems, tried


def test_bad_requests_refused(world):
    """Every case: 4xx, one line naming the key, no job folder, no server byte or path."""
    problems, tried = _check(world, _all(world))
    assert not problems, "\n".join(problems)
    assert tried >= 150, tried


def test_blade_file_messages(world):
    """The blade-file cases name the file and never quote its content."""
    blade_cases = {"blades-huge-weight", "blades-text-frequency", "blades-latin1", "blades-utf16"}
    cases = [c for c in _all(world) if c[0] in blade_cases]
    assert len(cases) == len(blade_cases)
    problems, _ = _check(world, cases)
    assert not problems, "\n".join(problems)


def test_escapes_get_one_answer(world):
    """An existing server file and a missing one get the same message (no existence oracle)."""
    client = world["client"]
    answers = set()
    for name in (str(world["outside"] / "secret.csv"), "/no/such/dir/secret.csv"):
        files = {"model.toml": _toml_model(_family(name))}
        body = {
            "command": "evaluate",
            "config": {"model": {"file": "model.toml"}, "excitation": EXCITATION},
            "files": files,
        }
        r = client.post("/api/v1/jobs", json=body)
        assert r.status_code == 422
        answers.add(r.json()["detail"].replace(name, "NAME"))
    assert len(answers) == 1, answers


def test_a_good_job_with_files_in_its_folder_is_accepted(world):
    """The sandbox lets through what a job brings: a model file naming an uploaded table."""
    client = world["client"]
    table = "100.0, 100.5, 101.0, 101.2\n"
    files = {"model.toml": _toml_model(_family("t.csv")), "t.csv": table}
    body = {
        "command": "evaluate",
        "config": {"model": {"file": "model.toml"}, "excitation": EXCITATION},
        "files": files,
    }
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 201, r.text


@pytest.mark.parametrize(
    "headers, status",
    [
        ({"Origin": "http://evil.example"}, 403),
        ({"Origin": "null"}, 403),
        ({"Origin": "http://testserver.evil.example"}, 403),
        ({"Origin": "https://testserver:1"}, 403),
        ({"Referer": "http://evil.example/page.html"}, 403),
        ({"Referer": "http://[bad/"}, 403),
        ({"Host": "evil.example"}, 421),
        ({"Host": "rebound.attacker.example:8000"}, 421),
        ({"Host": ""}, 421),
    ],
)
def test_cross_site_and_rebinding_refused(world, headers, status):
    client = world["client"]
    before = set((world["data"] / "jobs").iterdir())
    body = {"command": "evaluate", "config": {"model": LUMPED, "excitation": EXCITATION}}
    for method, url in [
        ("post", "/api/v1/jobs"),
        ("delete", "/api/v1/jobs/x"),
        ("post", "/api/v1/jobs/resubmit"),
    ]:
        kw = {"json": body} if method == "post" else {}
        r = getattr(client, method)(url, headers=headers, **kw)
        assert r.status_code == status, (method, url, r.text)
    assert set((world["data"] / "jobs").iterdir()) == before


def test_same_origin_and_no_origin_are_served(world):
    client = world["client"]
    body = {"command": "evaluate", "config": {"model": LUMPED, "excitation": EXCITATION}}
    for headers in ({}, {"Origin": "http://testserver"}, {"Referer": "http://testserver/"}):
        r = client.post("/api/v1/jobs", json=body, headers=headers)
        assert r.status_code == 201, r.text


def test_docs_work_offline_and_with_a_token(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'jobs.db'}")
    create_schema(engine)
    settings = Settings(engine=engine, data_dir=tmp_path, token="a-long-token")
    client = TestClient(create_app(settings))
    page = client.get("/docs")
    assert page.status_code == 200
    assert "cdn" not in page.text.lower() and "/docs-assets/swagger-ui-bundle.js" in page.text
    assert client.get("/docs-assets/swagger-ui-bundle.js").status_code == 200
    spec = client.get("/openapi.json").json()
    assert spec["components"]["securitySchemes"]["bearer"]["scheme"] == "bearer"
    assert client.get("/api/v1/jobs").status_code == 401
    ok = client.get("/api/v1/jobs", headers={"Authorization": "Bearer a-long-token"})
    assert ok.status_code == 200


def test_log_route_and_no_lock_files(world):
    client, data = world["client"], world["data"]
    body = {"command": "evaluate", "config": {"model": LUMPED, "excitation": EXCITATION}}
    job_id = client.post("/api/v1/jobs", json=body).json()["id"]
    root = data / "jobs" / job_id
    (root / "out" / ".checkpoints").mkdir(parents=True)
    (root / "out" / "evaluate.json").write_text("{}")
    (root / "out" / ".evaluate.lock").write_text("")
    (root / "out" / "study.lock").write_text("")
    (root / "out" / ".checkpoints" / "x.json").write_text("{}")
    (root / "log.txt").write_text(f"reading {root / 'in'}/m.toml\nwrote {root / 'out'}/x.csv\n")
    names = [f["name"] for f in client.get(f"/api/v1/jobs/{job_id}/files").json()["files"]]
    assert names == ["evaluate.json"]
    for name in (".evaluate.lock", "study.lock", ".checkpoints/x.json"):
        assert client.get(f"/api/v1/jobs/{job_id}/files/{name}").status_code in (404, 422)
    log = client.get(f"/api/v1/jobs/{job_id}/log")
    assert log.status_code == 200
    assert "m.toml" in log.text and "out/x.csv" in log.text and str(data) not in log.text
    assert client.get("/api/v1/jobs/nope/log").status_code == 404


def test_host_names_of_the_bind_address():
    from patopt.service.server import host_names

    assert host_names("127.0.0.1") >= {"127.0.0.1", "localhost", "::1"}
    assert "lab.example" in host_names("127.0.0.1", ["lab.example"])
    assert "evil.example" not in host_names("0.0.0.0")
