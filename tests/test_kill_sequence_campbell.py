"""A real Ctrl-C (SIGINT to the process group) of ``patopt sequence`` and ``patopt
campbell``: exit 130, one line saying exactly what was saved, the set on disk consistent
with its manifest, and an interrupted rerun never replacing a complete set.

(``sensitivity`` and random-mode ``tolerance`` have theirs in test_bad_inputs_kill.py.)
"""

from __future__ import annotations

import json

import numpy as np
from conftest import ROOT, interrupt_after, interrupted_line, lumped_toml, start_patopt

from patopt.io.outputs import verify_manifest

N = 26

LUMPED = (
    lumped_toml(N)
    + """[objective]
kind = "nominal"
"""
)


def _blades(path, seed):
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    rows = [f"K{i:02d},{rng.uniform(-0.03, 0.03)!r},{rng.normal(1000.0, 20.0)!r}" for i in range(N)]
    path.write_text("serial,deviation,moment_weight\n" + "\n".join(rows) + "\n")
    return path


def _config(path, effort):
    path.write_text(LUMPED + f"[sequence]\nbalance_limit = 20.0\neffort = {effort}\n")
    return path


def test_ctrl_c_of_sequence_commits_the_best_order_so_far(tmp_path):
    cfg = _config(tmp_path / "slow.toml", 100.0)
    blades = _blades(tmp_path / "a.csv", 1)
    out = tmp_path / "out"
    p = start_patopt("sequence", cfg, "--blades", blades, "--output", out)
    rc, err = interrupt_after(p, "best balance")
    assert rc == 130, err
    line = interrupted_line(err)
    assert "complete false" in line and "sequence.manifest.json" in line, line
    manifest = json.loads((out / "sequence.manifest.json").read_text())
    names = ["sequence.csv", "sequence.json", "sequence.md", "sequence.png"]
    assert manifest["complete"] is False and sorted(manifest["files"]) == names
    for name in names:
        assert name in line
    assert verify_manifest(out, "sequence") == []
    data = json.loads((out / "sequence.json").read_text())
    assert data["complete"] is False
    assert sorted(data["order"]) == [f"K{i:02d}" for i in range(N)]  # a whole order
    assert data["unbalance"] <= 20.0  # balanced: the best order so far meets the limit
    assert [s["slot"] for s in data["slots"]] == list(range(1, N + 1))
    assert not any(f.name.startswith(".sequence.staging") for f in out.iterdir())


def test_an_interrupted_sequence_rerun_keeps_the_complete_set(tmp_path):
    from patopt.cli import main

    out = tmp_path / "out"
    fast = _config(tmp_path / "fast.toml", 0.05)
    assert main(["sequence", str(fast), "--blades", str(_blades(tmp_path / "a.csv", 1)),
                 "--output", str(out)]) == 0  # fmt: skip
    before = {f.name: f.read_bytes() for f in out.iterdir() if not f.name.startswith(".")}
    slow = _config(tmp_path / "slow.toml", 100.0)
    p = start_patopt("sequence", slow, "--blades", _blades(tmp_path / "b.csv", 2), "--output", out)
    rc, err = interrupt_after(p, "best balance")
    assert rc == 130, err
    line = interrupted_line(err)
    assert "saved nothing" in line and "is kept" in line, line
    after = {f.name: f.read_bytes() for f in out.iterdir() if not f.name.startswith(".")}
    assert after == before  # the other blades' partial sheet replaced nothing
    assert json.loads((out / "sequence.manifest.json").read_text())["complete"] is True
    assert verify_manifest(out, "sequence") == []


def test_ctrl_c_of_campbell(tmp_path):
    cfg = ROOT / "configs" / "coriolis24.toml"
    out = tmp_path / "out"
    p = start_patopt("campbell", cfg, "--n-speeds", 4000, "--output", out)
    rc, err = interrupt_after(p, "speed 3/4000")
    assert rc == 130, err
    line = interrupted_line(err)
    assert "complete false" in line and "/4000 speeds" in line, line
    manifest = json.loads((out / "campbell.manifest.json").read_text())
    assert manifest["complete"] is False
    assert sorted(manifest["files"]) == ["campbell.csv", "crossings.csv"]  # no plots
    assert verify_manifest(out, "campbell") == []
    rows = (out / "campbell.csv").read_text().splitlines()
    speeds = {r.split(",")[0] for r in rows[1:]}
    assert 3 <= len(speeds) < 4000


def test_an_interrupted_campbell_rerun_keeps_the_complete_set(tmp_path):
    from patopt.cli import main

    cfg = ROOT / "configs" / "coriolis24.toml"
    out = tmp_path / "out"
    assert main(["campbell", str(cfg), "--n-speeds", "3", "--output", str(out)]) == 0
    before = {f.name: f.read_bytes() for f in out.iterdir() if not f.name.startswith(".")}
    p = start_patopt("campbell", cfg, "--n-speeds", 4000, "--output", out)
    rc, err = interrupt_after(p, "speed 2/4000")
    assert rc == 130, err
    assert "saved nothing" in interrupted_line(err)
    after = {f.name: f.read_bytes() for f in out.iterdir() if not f.name.startswith(".")}
    assert after == before
    assert json.loads((out / "campbell.manifest.json").read_text())["complete"] is True
