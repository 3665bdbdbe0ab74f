"""Free-form polish of a pattern: every deviation bounded, smooth max, exact gradients."""

import json

import numpy as np
import pytest
from conftest import SMALL_LUMPED, lumped

import patopt
from patopt.cli import main
from patopt.search.polish import polish_free, smooth_max


def test_smooth_max_bounds_the_max():
    rng = np.random.default_rng(np.random.SeedSequence(8))
    v = 1 + rng.random((3, 5, 2))
    for beta in (10.0, 100.0, 1000.0):
        f, w = smooth_max(v, beta)
        assert v.max() <= f <= v.max() + np.log(v.size) / beta
        assert w.sum() == pytest.approx(1.0) and w.argmax() == v.argmax()


def test_polish_lowers_the_nominal_max_within_bounds():
    model = lumped(n=7, kc=0.05)
    start = np.linspace(-0.1, 0.1, 7)
    eos = [1, 2, 3]
    res = polish_free(model, start, eos, 0.1, betas=(50.0, 300.0), maxiter=8)
    assert np.all(np.abs(res.deviations) <= 0.1 + 1e-12)
    af = patopt.forced_response(model, res.deviations, eos).amplification.max()
    assert res.value == pytest.approx(af, rel=1e-12)
    start_af = patopt.forced_response(model, start, eos).amplification.max()
    assert res.start_value == pytest.approx(start_af) and res.value < start_af
    assert res.gain > 0


CONFIG = (
    SMALL_LUMPED
    + """[pattern]
family = "free"
bound = 0.1
draws = 1
maxiter = 4
start = {{ family = "linear", amplitude = 0.1 }}
[objective]
kind = "perturbed"
n = 5
range = 0.005
[output]
directory = "{out}"
"""
)


def test_run_with_family_free(tmp_path, capsys):
    cfg = tmp_path / "free.toml"
    cfg.write_text(CONFIG.format(out=tmp_path / "out"))
    assert main(["run", str(cfg)]) == 0
    best = json.loads((tmp_path / "out" / "best.json").read_text())
    assert best["family"] == "free" and best["objective"] <= best["start_objective"]
    assert max(abs(v) for v in best["deviations"]) <= 0.1 + 1e-12
    capsys.readouterr()
    bad = cfg.read_text().replace("bound = 0.1", "bound = -0.1")
    cfg.write_text(bad)
    assert main(["run", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[pattern] bound" in err[0]


def test_polish_keeping_the_blade_types():
    model = lumped(n=7, kc=0.05)
    start = patopt.make_pattern("pseudo_linear", amplitude=0.1, levels=3).deviations(7)
    res = polish_free(model, start, [2], 0.1, betas=(100.0,), maxiter=6, keep_types=True)
    assert len(np.unique(res.deviations)) <= 3 and res.value <= res.start_value
    # slots that shared a type still share one
    for v in np.unique(start):
        assert len(np.unique(res.deviations[start == v])) == 1
