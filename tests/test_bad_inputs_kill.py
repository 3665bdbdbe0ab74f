"""A real Ctrl-C (SIGINT to the process group) of ``patopt sensitivity`` and ``patopt
tolerance``: exit 130, one line saying what was saved, the set on disk consistent."""

from __future__ import annotations

import json

import numpy as np
from conftest import SMALL_LUMPED, interrupt_after, interrupted_line, start_patopt


def test_ctrl_c_of_sensitivity(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(SMALL_LUMPED)
    rng = np.random.default_rng(np.random.SeedSequence(191))
    patterns = tmp_path / "many.csv"
    np.savetxt(patterns, rng.uniform(-0.05, 0.05, (3000, 7)), delimiter=",")
    out = tmp_path / "out"
    p = start_patopt("sensitivity", cfg, "--deviations", patterns, "--output", out)
    rc, err = interrupt_after(p, "pattern 2/3000")
    assert rc == 130, err
    line = interrupted_line(err)
    manifest = json.loads((out / "sensitivity.manifest.json").read_text())
    assert manifest["complete"] is False and "complete false" in line
    assert sorted(manifest["files"]) == ["sensitivity.csv", "sensitivity.png"]
    assert not any(n.name.startswith(".sensitivity.staging") for n in out.iterdir())


def test_ctrl_c_of_random_tolerance_keeps_a_complete_set(tmp_path):
    cfg = tmp_path / "c.toml"
    out = tmp_path / "out"
    cfg.write_text(SMALL_LUMPED + "[mc]\nn_samples = 10\nseed = 2\n")
    from patopt.cli import main

    assert main(["tolerance", str(cfg), "--target", "1.5", "--output", str(out)]) == 0
    before = (out / "tolerance.json").read_bytes()
    cfg.write_text(SMALL_LUMPED + "[mc]\nn_samples = 4000\nseed = 2\n")  # slower, other set
    p = start_patopt("tolerance", cfg, "--target", "1.5", "--output", out)
    rc, err = interrupt_after(p, "range 1/")
    assert rc == 130, err
    assert "saved nothing" in interrupted_line(err)
    assert (out / "tolerance.json").read_bytes() == before
    assert json.loads((out / "tolerance.manifest.json").read_text())["complete"] is True
