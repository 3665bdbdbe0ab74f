"""The job contract (patopt.jobs) and the caller-owned checkpoint stores."""

import json

import numpy as np
import pytest
from conftest import ROOT

from patopt import jobs
from patopt.cli import main
from patopt.config import ConfigError, tomllib
from patopt.io.checkpoints import CheckpointStore, MemoryCheckpoints

FAN = ROOT / "configs" / "fan26.toml"
PATTERNS = ROOT / "configs" / "quickstart_patterns.csv"


def test_config_as_path_text_or_table_gives_the_same_result():
    text = FAN.read_text()
    opts = {"deviations": str(PATTERNS)}
    a = jobs.prepare("evaluate", FAN, options=opts).execute()
    b = jobs.prepare("evaluate", text, base_dir=FAN.parent, options=opts).execute()
    c = jobs.prepare("evaluate", tomllib.loads(text), base_dir=FAN.parent, options=opts).execute()
    assert a["patterns"] == b["patterns"] == c["patterns"]
    assert len(a["patterns"]) > 1


def test_evaluate_result_is_what_the_cli_json_writes(tmp_path):
    out = tmp_path / "x.json"
    assert main(["evaluate", str(FAN), "--deviations", str(PATTERNS), "--json", str(out)]) == 0
    cli = json.loads(out.read_text())
    job = jobs.prepare("evaluate", FAN, options={"deviations": str(PATTERNS)}).execute(
        tmp_path / "o"
    )
    assert json.loads(json.dumps(job))["patterns"] == cli["patterns"]
    assert json.loads((tmp_path / "o" / "evaluate.json").read_text())["patterns"] == cli["patterns"]


@pytest.mark.parametrize(
    "command,config,match",
    [
        ("nonsense", FAN, "command: got 'nonsense'"),
        ("evaluate", "[model]\ntype = 'lumped'\n", r"\[excitation\]: missing section"),
        ("evaluate", "this is = = not toml\n", "not valid TOML"),
        ("evaluate", 42, "config: must be"),
    ],
)
def test_prepare_rejects_bad_input_before_computing(command, config, match):
    with pytest.raises(ConfigError, match=match):
        jobs.prepare(command, config)


def test_progress_reaches_the_callback(tmp_path):
    lines = []
    cfg = ROOT / "configs" / "quickstart.toml"
    job = jobs.prepare("study", ROOT / "configs" / "thesis_table6_14.toml")
    assert job.command == "study" and cfg.exists()
    res = job.execute(tmp_path, progress=lambda f, m: lines.append(m))
    assert lines and "patterns" in res and (tmp_path / "study.csv").exists()


@pytest.mark.parametrize("store", ["disk", "memory"])
def test_checkpoint_stores_round_trip_without_pickle(tmp_path, store):
    st = CheckpointStore(tmp_path / "ck") if store == "disk" else MemoryCheckpoints()
    assert st.load_json("gen") is None and st.load_arrays("pop") is None
    st.save_json("gen", {"generation": 3, "best": [1.5, 2.0]})
    st.save_arrays("pop", x=np.arange(6.0).reshape(2, 3))
    assert st.load_json("gen") == {"generation": 3, "best": [1.5, 2.0]}
    np.testing.assert_array_equal(st.load_arrays("pop")["x"], np.arange(6.0).reshape(2, 3))
    st.clear("gen")
    assert st.load_json("gen", "none") == "none"
    if store == "disk":
        assert not list((tmp_path / "ck").glob("*.tmp"))
        with pytest.raises(ValueError, match="plain file name"):
            st.save_json("../escape", 1)


@pytest.mark.parametrize("command", ["run", "pareto"])
def test_compute_workers_is_read_by_run_and_pareto_too(command, tmp_path, monkeypatch):
    """One place for the process count: [compute] workers (a command's own key wins)."""
    import patopt.jobs.pareto as pareto_run
    import patopt.jobs.run as run

    seen = {}

    class Stop(Exception):
        pass

    def fake_runner(workers, scheduler=None):
        seen["workers"] = workers
        raise Stop

    def fake_study(**kw):
        seen["workers"] = kw["workers"]
        raise Stop

    monkeypatch.setattr(pareto_run, "make_runner", fake_runner)
    monkeypatch.setattr(run, "run_study", fake_study)
    text = (ROOT / "tests" / "data" / "service_small.toml").read_text()
    cfg = tomllib.loads(text)
    for compute, own, want in [({"workers": 3}, None, 3), ({"workers": 3}, 2, 2), ({}, None, 1)]:
        cfg["compute"] = compute
        section = "search" if command == "run" else "pareto"
        cfg[section].pop("workers", None)
        if own is not None:
            cfg[section]["workers"] = own
        seen.clear()
        with pytest.raises(Stop):
            jobs.prepare(command, cfg, base_dir=tmp_path).execute(tmp_path / command)
        assert seen["workers"] == want, (compute, own)
