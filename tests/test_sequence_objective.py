"""Issue 21, items 3, 4 and 7 and the API leftover of issue 19: the sequencing statistic
(CVaR against a sort, the default), the out-of-sample block and the 80 % rule's label in
every output (json, csv, md, the page), why this order (the named pattern of constructed
orders, the sensitivities against a forward difference), and a sequence job on the
server without a balance limit.
"""

from __future__ import annotations

import json
import types

import numpy as np
import pytest
from conftest import ROOT, lumped, lumped_toml, run_sequence, sequence_case

import objectives
import patopt
from patopt.cli import main
from patopt.config import ConfigError
from patopt.config.space import parse_objective
from patopt.sequencing.explain import explain
from patopt.sequencing.search import ArrangementObjective


def _disc(n):
    return lumped(n, eta=0.01)


# -- the statistic -------------------------------------------------------------------------


@pytest.mark.parametrize("n, q, k", [(50, 0.8, 10), (20, 0.9, 2), (20, 0.99, 1), (7, 0.5, 4)])
def test_cvar_is_the_mean_of_the_worst_share(n, q, k):
    """Against a plain sort: the mean of the ceil((1 - q) n) largest draws per EO."""
    model = _disc(6)
    d = np.array([0.01, -0.02, 0.015, 0.0, -0.01, 0.005])
    obj = objectives.Perturbed(n=n, range=0.01, statistic="cvar", q=q, seed=3)
    got = obj.evaluate(model, d, [1, 2]).per_eo[0]
    delta = obj.draws(6)
    af = np.array([patopt.forced_response(model, d + x, [1, 2]).amplification for x in delta])
    want = [np.mean(sorted(af[:, e])[-k:]) for e in range(2)]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert objectives.base.cvar_count(n, q) == k


def test_cvar_lies_between_the_mean_and_the_max():
    model = _disc(6)
    d = np.array([0.01, -0.02, 0.015, 0.0, -0.01, 0.005])
    vals = {
        s: objectives.Perturbed(n=30, statistic=s, q=0.8, seed=1)(model, d, [1])[0]
        for s in ("mean", "cvar", "max")
    }
    assert vals["mean"] < vals["cvar"] < vals["max"]


@pytest.mark.parametrize(
    "section, words",
    [
        ({"kind": "perturbed", "statistic": "cvarr"}, ["statistic", "cvarr", "cvar", "mean"]),
        ({"kind": "perturbed", "statistic": "cvar", "q": 1.5}, ["q", "1.5"]),
        ({"kind": "perturbed", "statistic": "cvar", "q": 0}, ["q", "0"]),
    ],
)
def test_bad_statistic_names_field_value_and_allowed(section, words):
    with pytest.raises(ConfigError) as exc:
        parse_objective(section)
    text = str(exc.value)
    assert all(w in text for w in words), text


def test_default_sequencing_objective_and_max_kept():
    from patopt.jobs.sequence import DEFAULT_OBJECTIVE, SequenceSettings, sequence_objective

    obj = sequence_objective(None, SequenceSettings(frequency_uncertainty=0.004))
    for key, value in DEFAULT_OBJECTIVE.items():
        assert getattr(obj, key) == value
    assert obj.range == 0.004
    kept = sequence_objective({"kind": "perturbed", "statistic": "max"}, SequenceSettings())
    assert kept.statistic == "max"
    cfg = patopt.load_config(ROOT / "configs" / "sequence_example.toml")
    example = cfg.raw["objective"]
    assert all(example.get(k) == v for k, v in DEFAULT_OBJECTIVE.items()), example


# -- out of sample and the label in every output ------------------------------------------

#: Every field of sequence.json's validation that the page, the md and the csv read.
VALIDATION_KEYS = {
    "n_sets", "n_draws", "frequency_uncertainty", "n_random", "streams", "recommended",
    "balance_only", "random_median", "gain_vs_balance_only", "percentile",
    "percentile_sets", "p_beats_balance_only", "p_beats_random_median",
    "better_than_balance_only", "threshold", "seed",
}  # fmt: skip


@pytest.fixture(scope="module")
def normal_run(tmp_path_factory):
    """8 blades of +-3 % measured with +-0.4 % uncertainty: the folder and sequence.json."""
    tmp = tmp_path_factory.mktemp("normal")
    sequence_case(tmp, 8, 0.03, 0.004)
    return tmp, run_sequence(tmp, "a")


def test_validation_fields_and_why_in_json_and_md(normal_run):
    tmp_path, data = normal_run
    v = data["validation"]
    assert VALIDATION_KEYS <= set(v), VALIDATION_KEYS - set(v)
    for key in ("recommended", "balance_only", "random_median", "gain_vs_balance_only"):
        lo, hi = v[key]["ci95"]
        assert lo <= v[key]["mean"] <= hi
    for key in ("p_beats_balance_only", "p_beats_random_median"):
        p = v[key]
        assert 0 <= p["ci95"][0] <= p["p"] <= p["ci95"][1] <= 1 and p["n"] == 50
    assert v["frequency_uncertainty"] == 0.004 and len(v["percentile_sets"]) == v["n_sets"]
    assert {"sensitivity", "top_slots", "patterns", "nearest_pattern"} <= set(data["why"])
    md = (tmp_path / "a" / "sequence.md").read_text()
    for words in (
        "## Out of sample", "frequency uncertainty +-0.4 %", "random median",
        "responds less than balance-only", "median random balanced order",
        "percentile among the random balanced orders on fresh draws", "(in sample:",
        "## Why this order", "Expected gain over balancing alone", "blades that matter most",
        "resemble the",
    ):  # fmt: skip
        assert words in md, words
    if data["recommended"] == "searched":  # no label anywhere
        assert "NOTE" not in (tmp_path / "a" / "sequence.csv").read_text().splitlines()[0]
        assert "not better than balance-only" not in md


def test_another_seed_changes_the_fresh_figures(normal_run, tmp_path):
    """(That the same seed reproduces them: test_sequence_exact.py.)"""
    a = normal_run[1]
    sequence_case(tmp_path, 8, 0.03, 0.004)
    text = (tmp_path / "c.toml").read_text().replace("seed = 6", "seed = 7")
    (tmp_path / "c.toml").write_text(text)
    c = run_sequence(tmp_path, "c")
    assert c["validation"]["recommended"] != a["validation"]["recommended"]


def test_label_in_every_output_when_balance_only_is_recommended(tmp_path, capsys):
    """Blades within +-0.01 % measured with +-1 % uncertainty: the order is noise."""
    sequence_case(tmp_path, 8, 0.0001, 0.01)
    data = run_sequence(tmp_path, "a")
    out = capsys.readouterr().out
    v = data["validation"]
    assert not v["better_than_balance_only"] and data["recommended"] == "balance_only"
    label = v["label"]
    assert label.startswith("not better than balance-only with 80 % probability")
    assert data["order"] == data["baselines"]["balance_only"]["order"]
    first = (tmp_path / "a" / "sequence.csv").read_text().splitlines()[0]
    assert first.startswith("# slots 1..N") and f"NOTE: {label}" in first
    md = (tmp_path / "a" / "sequence.md").read_text()
    assert label in md and "the searched order (not recommended) is at the" in md
    assert f"NOTE: {label}" in out


# -- why this order ------------------------------------------------------------------------


def _problem(model, dev, eos, objective=None):
    """The parts of a sequencing problem :func:`explain` reads."""
    objective = objective or objectives.Nominal()
    f = ArrangementObjective(model, dev, eos, objective)
    return types.SimpleNamespace(model=model, d=np.asarray(dev), eos=eos, f=f, n=len(dev))


def _shuffled(target, seed):
    """Blades (canonical index) whose arrangement ``order`` gives exactly ``target``."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(target))
    dev = np.empty(len(target))
    dev[perm] = target  # blade perm[j] has the deviation of slot j
    return dev, perm


@pytest.mark.parametrize(
    "name, target",
    [
        ("alternate", 0.01 * (-1.0) ** np.arange(12)),
        ("harmonic 2", 0.01 * np.cos(2 * np.pi * 2 * np.arange(12) / 12 + 0.4)),
        ("harmonic 3", 0.01 * np.sin(2 * np.pi * 3 * np.arange(12) / 12)),
        ("linear", np.linspace(-0.02, 0.02, 12)),
        ("harmonic 1", 0.01 * np.cos(2 * np.pi * np.arange(12) / 12)),
    ],
)
def test_constructed_orders_are_named_right(name, target):
    dev, order = _shuffled(target, seed=len(name))
    p = _problem(_disc(12), dev, [2])
    serials = [f"B{i:02d}" for i in range(12)]
    why = explain(p, order, serials)
    assert why["nearest_pattern"]["name"] == name, why["patterns"]
    assert abs(why["nearest_pattern"]["correlation"]) == pytest.approx(1.0, abs=1e-12)


def test_sensitivities_against_a_forward_difference():
    """The slot sensitivities (central, step 1e-4) against a forward difference of the
    engine's AF at another step, and the top slots are the largest."""
    rng = np.random.default_rng(5)
    dev = rng.uniform(-0.02, 0.02, 9)
    model, order = _disc(9), rng.permutation(9)
    p = _problem(model, dev, [2, 3])
    why = explain(p, order, [f"B{i}" for i in range(9)], top=3)
    d, h = dev[order], 1e-6
    base = patopt.forced_response(model, d, [2, 3]).amplification.max()
    fwd = [
        (patopt.forced_response(model, d + h * np.eye(9)[j], [2, 3]).amplification.max() - base) / h
        for j in range(9)
    ]
    np.testing.assert_allclose(why["sensitivity"], fwd, rtol=2e-3, atol=1e-3)
    top = [t["slot"] - 1 for t in why["top_slots"]]
    assert top == list(np.argsort(-np.abs(fwd))[:3])
    assert [t["serial"] for t in why["top_slots"]] == [f"B{order[j]}" for j in top]


# -- the server: a sequence job needs a balance limit when the blades have weights ----------


def _service_client(tmp_path):
    pytest.importorskip("fastapi")
    pytest.importorskip("sqlalchemy")
    from fastapi.testclient import TestClient

    from patopt.service.app import Settings, create_app
    from patopt.service.db import create_schema, make_engine

    engine = make_engine(f"sqlite:///{tmp_path / 'jobs.db'}")
    create_schema(engine)
    return TestClient(create_app(Settings(engine=engine, data_dir=tmp_path, configs_dir=None)))


def _blade_csv(weights: bool) -> str:
    rows = [f"B{i},{0.01 * (-1) ** i * (1 + i / 10)!r}" for i in range(6)]
    if weights:
        return "serial,deviation,moment_weight\n" + "\n".join(
            f"{r},{1000.0 + 3 * i}" for i, r in enumerate(rows)
        )
    return "serial,deviation\n" + "\n".join(rows)


@pytest.mark.parametrize(
    "limit, weights, status",
    [(None, True, 422), (50.0, True, 201), (None, False, 201)],
)
def test_api_sequence_job_without_a_balance_limit(tmp_path, limit, weights, status):
    client = _service_client(tmp_path)
    cfg = lumped_toml(6) + '[objective]\nkind = "nominal"\n[sequence]\neffort = 0.05\n'
    if limit is not None:
        cfg += f"balance_limit = {limit}\n"
    body = {"command": "sequence", "config": cfg, "files": {"blades.csv": _blade_csv(weights)}}
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == status, r.text
    if status == 422:
        detail = r.json()["detail"]
        assert detail.startswith("[sequence] balance_limit: missing") and "moment_weight" in detail


def test_cli_keeps_accepting_no_limit(tmp_path):
    (tmp_path / "b.csv").write_text(_blade_csv(True) + "\n")
    (tmp_path / "c.toml").write_text(
        lumped_toml(6) + '[objective]\nkind = "nominal"\n[sequence]\neffort = 0.05\n'
    )
    argv = ["sequence", str(tmp_path / "c.toml"), "--blades", str(tmp_path / "b.csv")]
    assert main([*argv, "--output", str(tmp_path / "o")]) == 0
    data = json.loads((tmp_path / "o" / "sequence.json").read_text())
    assert data["balance_limit"] is None


# -- the page ------------------------------------------------------------------------------


def test_browser_shows_validation_why_and_label(tmp_path):
    """A real server, a real sequence job whose order is noise (balance-only
    recommended): the page shows the label, the out-of-sample table and why this order,
    with the numbers of the job's sequence.json."""
    import os
    import shutil
    from pathlib import Path

    from service_helpers import Server, wait_for

    chromium = os.environ.get("PATOPT_CHROMIUM", "/usr/bin/chromium")
    if not Path(chromium).exists() and not shutil.which(chromium):
        pytest.skip(f"no Chromium at {chromium} (apt-get install chromium; .ci/run does)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs playwright")
    sequence_case(tmp_path, 8, 0.0001, 0.01)
    srv = Server(tmp_path / "serve", workers=1)
    srv.start()
    try:
        with srv.client() as c:
            body = {
                "command": "sequence",
                "config": (tmp_path / "c.toml").read_text(),
                "files": {"blades.csv": (tmp_path / "b.csv").read_text()},
            }
            r = c.post("/api/v1/jobs", json=body)
            assert r.status_code == 201, r.text
            job = wait_for(c, r.json()["id"], timeout=180)
            assert job["status"] == "succeeded", job
            data = job["result"]
        v = data["validation"]
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1024, "height": 900})
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(srv.url + f"/#job/{job['id']}")
            page.wait_for_selector("#seq-validation")
            assert v["label"] in page.inner_text("#seq-not-better")
            rec = page.inner_text("#val-recommended")
            assert "searched (not recommended)" in rec and f"{v['recommended']['mean']:.4f}" in rec
            assert f"{v['balance_only']['mean']:.4f}" in page.inner_text("#val-balance")
            assert f"{v['random_median']['mean']:.4f}" in page.inner_text("#val-random")
            pb = v["p_beats_balance_only"]
            assert f"{100 * pb['p']:.0f} %" in page.inner_text("#val-p-balance")
            assert "P(beats the median random" in page.inner_text("#val-p-random")
            assert "in sample" in page.inner_text("#val-percentile")
            assert "Expected gain over balancing alone" in page.inner_text("#why-gain")
            assert page.locator("#why-top tbody tr").count() == 5
            near = data["why"]["nearest_pattern"]["name"]
            assert near in page.inner_text("#why-pattern")
            method = page.inner_text("#seq-method")
            assert ("Proven optimal" in method) == bool(data["optimal"]), method
            page.screenshot(path=str(tmp_path / "sequence_why.png"), full_page=True)
            browser.close()
        assert not errors, errors
    finally:
        srv.stop()
