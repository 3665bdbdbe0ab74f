"""WorstCase: the searched worst over a tolerance box, against samples and a fine grid."""

import numpy as np
import pytest
from conftest import SMALL_LUMPED, lumped, shipped_config_text

import objectives
import patopt
from patopt.config import ConfigError
from patopt.config.space import parse_objective


def test_never_below_ten_thousand_draws():
    model = lumped(n=7, kc=0.02)
    rng = np.random.default_rng(np.random.SeedSequence(1402))
    d = np.vstack([np.zeros(7), rng.uniform(-0.02, 0.02, 7)])
    wc = objectives.WorstCase(range=0.005, starts=4, budget=60, n=100, seed=1)
    res = wc.search(model, d, [2])
    many = objectives.Perturbed(n=10_000, range=0.005, seed=7).evaluate(model, d, [2]).per_eo
    assert np.all(res.worst >= many), (res.worst, many)
    assert np.all(res.worst >= res.sampled)
    assert np.all(np.abs(res.perturbation) <= 0.005 + 1e-15)
    # the perturbation found attains the reported worst case
    again = patopt.forced_response(model, d + res.perturbation[:, 0], 2).amplification
    np.testing.assert_allclose(again, res.worst[:, 0], rtol=1e-12)


def test_sampled_worst_is_perturbed():
    model = lumped(n=7, kc=0.05)
    d = np.linspace(-0.05, 0.05, 7)
    wc = objectives.WorstCase(range=0.01, starts=2, budget=10, n=30, seed=3)
    per = objectives.Perturbed(n=30, range=0.01, seed=3).evaluate(model, d, [1, 3]).per_eo
    score = wc.evaluate(model, d, [1, 3])
    np.testing.assert_allclose(score.components["sampled_worst"], per, rtol=1e-12)
    assert score.value[0] == pytest.approx(score.per_eo.max())
    assert wc.fresh().draws(7).tolist() != wc.draws(7).tolist()


def test_finds_the_exhaustive_grid_maximum_of_a_three_blade_disc():
    model = lumped(n=3, kc=0.05)
    center = np.array([0.0, 0.004, -0.003])
    g = np.linspace(-0.01, 0.01, 25)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    best_grid = patopt.forced_response(model, center + grid, 1).amplification.max()
    wc = objectives.WorstCase(range=0.01, starts=4, budget=100, n=30, seed=1)
    found = wc.search(model, center, [1]).worst[0, 0]
    assert found >= best_grid - 1e-9, (found, best_grid)


def test_config_kind_and_bad_values():
    obj = parse_objective({"kind": "worst_case", "range": 0.01, "starts": 2, "budget": 30})
    assert isinstance(obj, objectives.WorstCase) and obj.budget == 30 and obj.range == 0.01
    for bad, key in (
        ({"range": -0.01}, "range"),
        ({"starts": 0}, "starts"),
        ({"budget": -1}, "budget"),
        ({"n": 3, "starts": 4}, "starts"),
        ({"statistic": "mean"}, "statistic"),
    ):
        with pytest.raises(ConfigError, match=key):
            parse_objective({"kind": "worst_case", **bad})
    with pytest.raises(ValueError, match="range"):
        objectives.WorstCase(range=-1)


def test_study_reports_searched_and_sampled(tmp_path):
    import pandas as pd

    from patopt.cli import main

    text = shipped_config_text("thesis_table6_14.toml")
    start = text.index("[[study.patterns]]")
    text = text[:start] + (
        '[[study.patterns]]\nname = "linear"\nfamily = "linear"\n'
        "sweep = { amplitude = [0.005, 0.4] }\n"
        f'[output]\ndirectory = "{tmp_path / "st"}"\n'
    )
    text = text.replace("n = 100", "n = 8\nstarts = 2\nbudget = 10\npermutation_budget = 40")
    cfg = tmp_path / "st.toml"
    cfg.write_text(text)
    assert main(["study", str(cfg)]) == 0
    table = pd.read_csv(tmp_path / "st" / "study.csv")
    for e in (3, 6, 13):
        assert (table[f"{e}EO searched worst"] >= table[f"{e}EO perturbed"] - 1e-12).all()
        ratio = table[f"{e}EO searched worst"] / table[f"{e}EO perturbed"]
        np.testing.assert_allclose(table[f"{e}EO searched/sampled"], ratio)
        # and the searched worst rearrangement against the sampled permutations
        assert (table[f"{e}EO permuted searched"] >= table[f"{e}EO permuted"] - 1e-12).all()
        ratio_p = table[f"{e}EO permuted searched"] / table[f"{e}EO permuted"]
        np.testing.assert_allclose(table[f"{e}EO permuted searched/sampled"], ratio_p)
    cfg.write_text(text.replace("budget = 10", 'budget = 10\nworst_case = "yes"'))
    assert main(["study", str(cfg)]) == 2


def test_run_with_a_worst_case_objective(tmp_path):
    import json

    from patopt.cli import main

    cfg = tmp_path / "wc.toml"
    cfg.write_text(
        SMALL_LUMPED
        + """
[pattern]
family = "linear"
[pattern.search]
amplitude = [0.05, 0.3]
[objective]
kind = "worst_case"
n = 4
starts = 1
budget = 4
[search]
sampler = "random"
n_trials = 2
seed = 3
"""
        + f'[output]\ndirectory = "{tmp_path / "out"}"\n'
    )
    assert main(["run", str(cfg)]) == 0
    best = json.loads((tmp_path / "out" / "best.json").read_text())
    comps = best["breakdown"]
    assert comps["worst_case"]["2"] >= comps["sampled_worst"]["2"]
    assert best["objective"] == comps["worst_case"]["2"]


def test_worst_arrangement_is_the_exhaustive_worst_order():
    """N = 8: every order (slot 0 fixed, by rotation) against the worst found, on several
    blade sets (at N = 8 the 2,520 distinct orders are enumerated: a 20 N search found
    this worst in only 9 of 18 seeded cases)."""
    import itertools

    from patopt.sequencing.search import worst_arrangement

    model = lumped(n=8, kc=0.02)
    perms = np.array([(0, *p) for p in itertools.permutations(range(1, 8))])
    for s in (3, 4, 5):
        d = np.random.default_rng(s).uniform(-0.05, 0.05, 8)
        worst, sampled, order = worst_arrangement(model, d, 2, n=20, seed=1)
        exhaustive = patopt.forced_response(model, d[perms], 2).amplification.max()
        assert sampled <= worst
        assert worst == pytest.approx(exhaustive, rel=1e-9)
        af = patopt.forced_response(model, d[order], 2).amplification
        assert af == pytest.approx(worst)
    # never below the worst of the same draws objectives.Permuted uses
    draws = objectives.Permuted(n=20, seed=1).draws(8)
    assert sampled == pytest.approx(patopt.forced_response(model, d[draws], 2).amplification.max())
