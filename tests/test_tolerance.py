"""Tolerance design: the widest box whose worst case meets a target AF."""

import numpy as np
import pytest
from conftest import ROOT, SMALL_LUMPED

import objectives
import patopt
from patopt.cli import main
from patopt.search.tolerance import pattern_tolerance, random_tolerance, worst_over_ranges

FAST = dict(n=8, starts=1, budget=6, grid_points=5, rtol=0.02, seed=4)


@pytest.fixture(scope="module")
def fan():
    return patopt.load_config(ROOT / "configs" / "fan26.toml")


def test_widest_tolerance_on_the_default_fan(fan):
    model, eos = fan.model, [3]  # one of the fan's engine orders, to keep it fast
    d = patopt.make_pattern("pseudo_linear", amplitude=0.2, levels=6).deviations(26)
    target = 1.3
    res = pattern_tolerance(model, d, eos, target, max_range=0.05, **FAST)
    assert not res.holds_to_max and 0 < res.tolerance < res.exceeded_at
    assert res.exceeded_at <= res.tolerance * 1.02 + 1e-12
    assert np.all(np.diff(res.worst) >= 0) and np.all(res.worst >= res.searched - 1e-15)
    # independently, with the same nested draws: t meets the target, 5 % wider does not
    unit = objectives.Perturbed(n=8, range=1.0, seed=4).draws(26)
    _, at_t = worst_over_ranges(model, d, eos, [res.tolerance], unit, 1, 6)
    _, wider = worst_over_ranges(model, d, eos, [1.05 * res.tolerance], unit, 1, 6)
    assert at_t.max() <= target < wider.max()


def test_target_that_holds_everywhere(fan):
    d = np.linspace(-0.3, 0.3, 26)
    res = pattern_tolerance(fan.model, d, [6], 3.5, max_range=0.01, **FAST)
    assert res.holds_to_max and res.exceeded_at is None and res.tolerance == 0.01


def test_random_mistuning_intervals():
    from conftest import lumped

    model = lumped(n=9, kc=0.02)
    res = random_tolerance(model, [2], 1.3, allowed=0.05, n_samples=60, seed=1)
    assert res.meets[0]  # the smallest range: AF close to 1
    assert res.intervals and res.intervals[0][0] == res.ranges[0]
    for lo, hi in res.intervals:
        inside = (res.ranges >= lo) & (res.ranges <= hi)
        assert np.all(res.exceedance[inside] <= 0.05)
    # the AF peaks at small ranges: some range in between fails
    assert not res.meets.all()


CONFIG = (
    SMALL_LUMPED
    + """[objective]
kind = "worst_case"
n = 6
starts = 1
budget = 4
[mc]
n_samples = 20
[output]
directory = "{out}"
"""
)

PATTERN = """
[pattern]
family = "linear"
fixed = { amplitude = 0.2 }
"""


def _cfg(tmp_path, pattern=True):
    text = CONFIG.format(out=tmp_path / "out") + (PATTERN if pattern else "")
    path = tmp_path / ("p.toml" if pattern else "r.toml")
    path.write_text(text)
    return str(path)


def test_cli_pattern_and_random(tmp_path, capsys):
    import json

    assert main(["tolerance", _cfg(tmp_path), "--target", "1.5", "--max-range", "0.01"]) == 0
    data = json.loads((tmp_path / "out" / "tolerance" / "tolerance.json").read_text())
    assert data["mode"] == "pattern" and data["draws"] == 6
    assert (tmp_path / "out" / "tolerance" / "tolerance.png").exists()
    out = tmp_path / "rnd"
    assert main(["tolerance", _cfg(tmp_path, False), "--target", "1.3", "--output", str(out)]) == 0
    assert json.loads((out / "tolerance.json").read_text())["mode"] == "random"
    assert "random mistuning" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, pattern, match",
    [
        (["--target", "1.5", "--max-range", "-0.1"], True, "--max-range"),
        (["--target", "0.9"], False, "below 1"),
        (["--target", "0.5"], True, "own AF"),
        (["--target", "1.5", "--deviations", "BAD"], True, "expected 7 deviations"),
    ],
)
def test_cli_bad_input_one_line(tmp_path, capsys, args, pattern, match):
    bad = tmp_path / "bad.csv"
    bad.write_text("0.1, 0.2, 0.3\n")
    args = [str(bad) if a == "BAD" else a for a in args]
    assert main(["tolerance", _cfg(tmp_path, pattern), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err, err


def test_cli_uses_the_family_best_from_a_run(tmp_path, capsys):
    import json

    text = CONFIG.format(out=tmp_path / "out") + (
        '\n[pattern]\nfamily = "linear"\n[pattern.search]\namplitude = [0.05, 0.3]\n'
    )
    cfg = tmp_path / "best.toml"
    cfg.write_text(text)
    assert main(["tolerance", str(cfg), "--target", "1.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "best.json" in err[0]
    (tmp_path / "out").mkdir()
    d = np.linspace(-0.2, 0.2, 7).tolist()
    best = {"family": "linear", "deviations": d}
    (tmp_path / "out" / "best.json").write_text(json.dumps(best))
    args = ["tolerance", str(cfg), "--target", "1.5", "--max-range", "0.01"]
    assert main(args) == 0
    data = json.loads((tmp_path / "out" / "tolerance" / "tolerance.json").read_text())
    assert data["deviations"] == pytest.approx(d) and "best linear" in data["pattern"]
