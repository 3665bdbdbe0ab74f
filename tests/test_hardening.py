"""Hardening beyond the bad-input table: exact engine orders, finite outputs, resource
guards, storage URLs from paths, CLI error classes, and property-based tests of the
config parser and of ``forced_response``'s inputs."""

from __future__ import annotations

import copy
import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import family, lumped, shipped_config_text, three_dof_sector

import patopt
from patopt.cli import main
from patopt.config import ConfigError

hypothesis = pytest.importorskip("hypothesis", reason="property tests need hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
#: More examples for a deeper local search: PATOPT_EXAMPLES=3000 pytest tests/test_hardening.py
EXAMPLES = int(os.environ.get("PATOPT_EXAMPLES", "150"))
BIG_ORDERS = [10**15, 2**63 - 1, 2**63, 2**64 + 3, 2**70 + 11, -(2**65) - 1, -3]


# -- engine orders: reduced modulo N exactly, labels kept ------------------------------


@pytest.mark.parametrize("make", [lumped, family, lambda: three_dof_sector(7)])
def test_large_engine_orders_equal_their_residue(make):
    """e and e mod N are the same travelling wave: the AF must agree to rounding,
    however large e is (the old float phase was off by 0.19 at e = 1e15)."""
    model = make()
    n = model.n_blades
    d = np.random.default_rng(3).uniform(-0.03, 0.03, (4, n))
    res = patopt.forced_response(model, d, BIG_ORDERS)
    ref = patopt.forced_response(model, d, [e % n for e in BIG_ORDERS])
    np.testing.assert_allclose(res.amplification, ref.amplification, rtol=1e-12, atol=0)
    np.testing.assert_allclose(res.blade_peaks, ref.blade_peaks, rtol=1e-12, atol=0)
    assert [int(e) for e in res.engine_orders] == BIG_ORDERS  # the user's labels


def test_negative_engine_order_keeps_its_label_in_json(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    text = shipped_config_text("fan26.toml")
    cfg.write_text(text.replace("engine_orders = [3, 6, 13]", f"engine_orders = [-3, {2**70}]"))
    out = tmp_path / "r.json"
    assert main(["evaluate", str(cfg), "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["engine_orders"] == [-3, 2**70]
    assert set(data["patterns"][0]["amplification"]) == {"-3", str(2**70)}
    assert "AF -3EO" in capsys.readouterr().out


def test_monte_carlo_accepts_huge_engine_orders():
    model = lumped(7, 0.05)
    a = patopt.monte_carlo(model, [0.01], [2**70 + 3], 10, seed=5)
    b = patopt.monte_carlo(model, [0.01], [(2**70 + 3) % 7], 10, seed=5)
    np.testing.assert_allclose(a.blade_af, b.blade_af, rtol=1e-12)
    assert int(a.engine_orders[0]) == 2**70 + 3


# -- non-finite results never reach an output ----------------------------------------


def test_absurd_deviation_is_an_error_naming_the_pattern():
    d = np.zeros((3, 26))
    d[2, 5] = 1e300
    with pytest.raises(ValueError, match=r"pattern 2, blade 5"):
        patopt.forced_response(lumped(), d, 3)


def test_check_finite_result_names_the_pattern():
    from patopt.engine.checks import check_finite_result

    v = np.ones((4, 26, 2))
    v[3, 0, 1] = np.nan
    with pytest.raises(ValueError, match=r"pattern 3 \('d'\)"):
        check_finite_result("response", v, ["a", "b", "c", "d"])
    check_finite_result("response", np.ones((2, 3)))


def test_json_never_holds_nan(tmp_path):
    from patopt.io.files import write_json_atomic

    with pytest.raises(ValueError, match="NaN"):
        write_json_atomic(tmp_path / "x.json", {"af": float("nan")})
    assert not list(tmp_path.iterdir())  # nothing written, no temporary file


# -- models: physical checks and resource guards ---------------------------------------


def test_zero_blade_blocks_are_errors():
    cyc = lumped().cyclic
    kw = dict(
        n_blades=26,
        sector_mass=cyc.sector_mass,
        sector_stiffness=cyc.sector_stiffness,
        sector_coupling=cyc.sector_coupling,
        blade_dofs=[0],
        force_dofs=[0],
        response_dofs=[0],
        loss_factor=0.003,
    )
    with pytest.raises(ValueError, match="blade_mass_matrix must not be all zero"):
        patopt.CyclicModel(**kw, blade_mass_matrix=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="blade_stiffness_matrix must not be all zero"):
        patopt.CyclicModel(**kw, mistuning="stiffness", blade_stiffness_matrix=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="must not exceed sector_mass"):
        patopt.CyclicModel(**kw, blade_mass_matrix=np.diag([2.0, 0.0]))


def test_tuned_frequencies_must_be_flat():
    with pytest.raises(ValueError, match=r"shape \(7, 2\)"):
        patopt.FamilyModel(n_blades=26, tuned_frequencies=np.ones((7, 2)), loss_factor=0.003)


@pytest.mark.parametrize("eta", [1e300, 1.5, 1e-12])
def test_absurd_loss_factor_names_the_allowed_range(eta):
    with pytest.raises(ValueError, match=r"loss_factor must be in \[1e-08, 1\]"):
        lumped(eta=eta)


@pytest.mark.parametrize("n", [100_000, 2**62, 2**63 - 1])
def test_huge_discs_fail_at_once_saying_how_much_memory(n):
    """No hang, no MemoryError: an estimate against the machine's memory, up front."""
    with pytest.raises(ValueError, match=r"n_blades too large .* GiB .* this machine has"):
        lumped(n)
    with pytest.raises(ValueError, match="n_blades too large"):
        patopt.FamilyModel(n_blades=n, tuned_frequencies=[1.0, 2.0], loss_factor=0.003)


def test_extreme_but_allowed_loss_factors_still_give_tuned_af_one():
    for eta in (1e-8, 1.0):
        res = patopt.forced_response(lumped(eta=eta), np.zeros(26), [3, 13])
        np.testing.assert_allclose(res.amplification, 1.0, atol=1e-9)


# -- the declarative layer -----------------------------------------------------------


def test_config_error_carries_its_parts():
    exc = ConfigError("mc", "n_samples", 5, "an integer >= 10")
    assert str(exc) == "[mc] n_samples: got 5; allowed: an integer >= 10"
    parts = (exc.section, exc.key, exc.value, exc.allowed)
    assert parts == ("mc", "n_samples", 5, "an integer >= 10")
    assert isinstance(exc, ValueError) and exc.field == "n_samples"
    assert str(ConfigError("plain message")) == "plain message"


def test_settings_rules_describe_themselves():
    from dataclasses import dataclass

    from patopt.config.settings import Rule, parse_section, setting

    @dataclass(frozen=True)
    class Demo:
        n: int = setting(3, kind="int", ge=1, le=10)
        flag: bool = setting(True, kind="bool")
        xs: list = setting([0.1], kind="list", unique=True, items=Rule("float", gt=0, lt=1))

    assert parse_section(Demo, {"n": 4}, "demo") == Demo(n=4)
    with pytest.raises(ConfigError, match=r"\[demo\] n: got 0; allowed: an integer in \[1, 10\]"):
        parse_section(Demo, {"n": 0}, "demo")
    with pytest.raises(ConfigError, match=r"\[demo\] flag: got 'no'; allowed: true or false"):
        parse_section(Demo, {"flag": "no"}, "demo")
    with pytest.raises(ConfigError, match=r"\[demo\] xs: 0.1 appears twice"):
        parse_section(Demo, {"xs": [0.1, 0.1]}, "demo")
    with pytest.raises(ConfigError, match=r"\[demo\] nn: unknown key, got 1; allowed: keys n"):
        parse_section(Demo, {"nn": 1}, "demo")


# -- storage URLs from paths ---------------------------------------------------------


@pytest.mark.parametrize("name", ["a?b", "{x}", "%41", "sp ace#1", "a&b=c"])
def test_sqlite_urls_round_trip_any_path(tmp_path, name):
    from sqlalchemy.engine import make_url

    from patopt.config.storage import sqlite_url, storage_problem

    path = tmp_path / name / "study.db"
    path.parent.mkdir()
    url = sqlite_url(path)
    assert make_url(url).database == str(path)
    assert url.format(SCHEMA_VERSION=0) == url  # optuna formats the URL as a template
    assert storage_problem(url) is None


def test_paths_with_query_characters_give_separate_studies(tmp_path):
    """``?`` once made two output directories share one database."""
    import optuna

    from patopt.config.storage import sqlite_url

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    dirs = [tmp_path / "run", tmp_path / "run?mode=x%41{x}"]
    for k, d in enumerate(dirs):
        d.mkdir()
        study = optuna.create_study(storage=sqlite_url(d / "study.db"), study_name="s")
        for _ in range(k + 1):
            study.enqueue_trial({})
            study.optimize(lambda t: 1.0, n_trials=1)
    for k, d in enumerate(dirs):
        assert (d / "study.db").is_file()
        study = optuna.load_study(storage=sqlite_url(d / "study.db"), study_name="s")
        assert len(study.trials) == k + 1


@pytest.mark.parametrize(
    "url,match",
    [
        ("foo://x/y", "unknown database dialect"),
        ("sqlite:////no/such/dir/s.db", "does not exist"),
        ("sqlite://", "in-memory"),
        ("sqlite:////tmp/{x}.db", "template"),
        ("not a url", "not a URL"),
    ],
)
def test_storage_problems_are_found_before_connecting(url, match):
    from patopt.config.storage import storage_problem

    assert match in storage_problem(url)


# -- CLI: user errors exit 2, internal errors exit 1 with --debug for the traceback ----


def _failing_job(monkeypatch, exc):
    import patopt.jobs as jobs

    real = jobs.prepare

    def prepare(*args, **kwargs):
        job = real(*args, **kwargs)

        def run(job, out_dir, progress, cancel):
            raise exc

        job._run = run
        return job

    monkeypatch.setattr(jobs, "prepare", prepare)


def test_internal_error_is_short_without_debug(monkeypatch, capsys):
    _failing_job(monkeypatch, RuntimeError("boom"))
    rc = main(["evaluate", str(ROOT / "configs" / "fan26.toml")])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    assert err.strip().splitlines() == [
        "patopt: internal error: RuntimeError: boom (rerun with --debug for the traceback)"
    ]


@pytest.mark.parametrize("where", ["before", "after"])
def test_internal_error_traceback_with_debug(monkeypatch, capsys, where):
    _failing_job(monkeypatch, RuntimeError("boom"))
    cfg = str(ROOT / "configs" / "fan26.toml")
    argv = ["--debug", "evaluate", cfg] if where == "before" else ["evaluate", cfg, "--debug"]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" in err and "RuntimeError: boom" in err


@pytest.mark.parametrize(
    "exc,match",
    [
        (PermissionError(13, "Permission denied", "/x/y"), "Permission denied: '/x/y'"),
        (IsADirectoryError(21, "Is a directory", "/x"), "Is a directory"),
        (TimeoutError("timed out"), "timed out"),
        (MemoryError(), "out of memory"),
    ],
)
def test_user_caused_errors_after_validation_exit_2(monkeypatch, capsys, exc, match):
    _failing_job(monkeypatch, exc)
    rc = main(["evaluate", str(ROOT / "configs" / "fan26.toml")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and match in lines[0]


def test_storage_errors_exit_2(monkeypatch, capsys):
    import sqlalchemy.exc

    _failing_job(
        monkeypatch,
        sqlalchemy.exc.OperationalError("SELECT 1", {}, Exception("unable to open database file")),
    )
    rc = main(["evaluate", str(ROOT / "configs" / "fan26.toml")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and lines == ["patopt: error: storage: unable to open database file"]


def test_help_still_exits_0(capsys):
    assert main(["--help"]) == 0
    assert main(["run", "--help"]) == 0
    assert "--debug" in capsys.readouterr().out


# -- property-based: the config parser raises nothing but ConfigError -----------------

scalars = st.one_of(
    st.integers(min_value=-(2**80), max_value=2**80),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=8),
    st.sampled_from(["mass", "stiffness", "lumped", "family", "cyclic", "tpe", "uniform"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)
BASE_DOCS = {
    cmd: tomllib.loads(shipped_config_text(name))
    for cmd, name in [
        ("evaluate", "fan26.toml"),
        ("run", "quickstart.toml"),
        ("study", "thesis_table6_14.toml"),
        ("pareto", "pareto.toml"),
        ("mc", "fan26.toml"),
    ]
}
_FAMILY = tomllib.loads((ROOT / "configs" / "family26.toml").read_text())["model"]
_CYCLIC = {
    "type": "cyclic",
    "n_blades": 7,
    "sector_mass": [[1.0, 0.0], [0.0, 1.0]],
    "sector_stiffness": [[1.0, -1.0], [-1.0, 2.1]],
    "sector_coupling": [[0.0, 0.0], [0.0, -0.05]],
    "blade_dofs": [0],
    "force_dofs": [0],
    "response_dofs": [0],
    "loss_factor": 0.003,
}
for _cmd, _model in [("evaluate", _FAMILY), ("mc", _CYCLIC)]:
    _doc = copy.deepcopy(BASE_DOCS[_cmd])
    _doc["model"] = copy.deepcopy(_model)
    BASE_DOCS[f"{_cmd}/{_model['type']}"] = _doc
KEYS = sorted(
    {
        (section, key)
        for doc in BASE_DOCS.values()
        for section, table in doc.items()
        for key in table
    }
)


@st.composite
def mutated_configs(draw):
    cmd = draw(st.sampled_from(sorted(BASE_DOCS)))
    doc = copy.deepcopy(BASE_DOCS[cmd])
    if cmd == "study":
        doc["study"]["patterns"] = doc["study"]["patterns"][:1]
    for _ in range(draw(st.integers(1, 3))):
        choice = draw(st.integers(0, 9))
        if choice < 7:  # replace a known key's value
            section, key = draw(st.sampled_from(KEYS))
            doc.setdefault(section, {})
            if isinstance(doc[section], dict):
                doc[section][key] = draw(values)
        elif choice < 8:  # replace a whole section
            doc[draw(st.sampled_from(sorted({s for s, _ in KEYS})))] = draw(values)
        elif choice < 9:  # delete a key
            section, key = draw(st.sampled_from(KEYS))
            if isinstance(doc.get(section), dict):
                doc[section].pop(key, None)
        else:  # add a random key
            section = draw(st.sampled_from(sorted(doc)))
            if isinstance(doc[section], dict):
                doc[section][draw(st.text(max_size=6))] = draw(values)
    return cmd, doc


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutated_configs())
def test_prepare_raises_only_config_errors(tmp_path_factory, case):
    from patopt.jobs import prepare

    cmd, doc = case
    cmd = cmd.split("/")[0]
    doc.setdefault("output", {})
    if isinstance(doc["output"], dict) and "directory" not in doc["output"]:
        doc["output"]["directory"] = str(tmp_path_factory.mktemp("out"))
    try:
        prepare(cmd, doc, base_dir=ROOT / "configs")
    except ConfigError as exc:
        assert str(exc) and "\n" not in str(exc)


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(["model", "excitation", "output", "compute", "mc", "x"]),
        values,
        max_size=4,
    )
)
def test_parse_config_of_random_documents(doc):
    from patopt.config import parse_config

    try:
        parse_config(doc)
    except ConfigError:
        pass


# -- property-based: forced_response inputs ------------------------------------------

MODEL = lumped(7, 0.05)


@settings(max_examples=max(EXAMPLES // 2, 10), deadline=None)
@given(
    st.one_of(
        st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), max_size=9),
        st.lists(st.lists(st.floats(-0.9, 5.0), min_size=7, max_size=7), min_size=1, max_size=4),
        st.lists(st.floats(-1e308, 1e308), min_size=7, max_size=7),
    ),
    st.one_of(
        st.integers(-(2**90), 2**90),
        st.lists(st.integers(-(2**90), 2**90), min_size=1, max_size=3),
        st.lists(st.one_of(st.booleans(), st.floats(), st.text(max_size=2)), max_size=2),
        st.floats(),
    ),
)
def test_forced_response_inputs(deviations, engine_order):
    """Either a ValueError, or finite AFs >= 0 equal to those of the EOs mod N."""
    try:
        res = patopt.forced_response(MODEL, deviations, engine_order)
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    af = np.atleast_2d(res.amplification)
    assert np.all(np.isfinite(af)) and np.all(af > 0)
    orders = [engine_order] if isinstance(engine_order, int) else engine_order
    ref = patopt.forced_response(MODEL, deviations, [e % 7 for e in orders])
    np.testing.assert_allclose(np.ravel(res.amplification), np.ravel(ref.amplification), rtol=1e-10)


def test_float_engine_order_is_rejected():
    with pytest.raises(ValueError, match="engine_order"):
        patopt.forced_response(MODEL, np.zeros(7), math.pi)
