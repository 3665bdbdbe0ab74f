"""Robust objectives, thesis trends, and the `patopt run` / `patopt study` commands."""

import json
import sqlite3  # noqa: F401  (the default storage)

import numpy as np
import pandas as pd
import pytest
from conftest import ROOT, shipped_config_text

import objectives
import patopt
from patopt.cli import main
from patopt.config import load_config

EOS = [3, 6, 13]


@pytest.fixture(scope="module")
def fan():
    return load_config(ROOT / "configs" / "fan26.toml").model


def test_perturbed_with_zero_range_equals_nominal(fan):
    d = np.linspace(-0.2, 0.2, 26)
    nominal = objectives.Nominal().evaluate(fan, d, EOS)
    zero = objectives.Perturbed(n=5, range=0.0).evaluate(fan, d, EOS)
    np.testing.assert_allclose(zero.per_eo, nominal.per_eo, rtol=1e-12)


def test_common_random_numbers(fan):
    d = np.stack([np.linspace(-0.2, 0.2, 26), np.where(np.arange(26) % 2, 0.05, -0.05)])
    a = objectives.Perturbed(n=20, seed=3).evaluate(fan, d, EOS)
    b = objectives.Perturbed(n=20, seed=3).evaluate(fan, d, EOS)
    np.testing.assert_array_equal(a.per_eo, b.per_eo)
    alone = objectives.Perturbed(n=20, seed=3).evaluate(fan, d[1], EOS)
    np.testing.assert_allclose(alone.per_eo[0], a.per_eo[1], rtol=1e-12)  # same draws in a batch
    other = objectives.Perturbed(n=20, seed=4).evaluate(fan, d, EOS)
    assert not np.allclose(other.per_eo, a.per_eo)
    fresh = objectives.Perturbed(n=20, seed=3).fresh().evaluate(fan, d, EOS)
    assert not np.allclose(fresh.per_eo, a.per_eo)
    p1, p2 = objectives.Permuted(n=10, seed=1), objectives.Permuted(n=10, seed=1)
    np.testing.assert_array_equal(p1.draws(26), p2.draws(26))


def test_statistics_are_ordered(fan):
    d = np.linspace(-0.05, 0.05, 26)
    vals = {
        s: objectives.Perturbed(n=40, statistic=s, q=0.9).evaluate(fan, d, EOS).per_eo
        for s in ("max", "quantile", "mean")
    }
    assert np.all(vals["max"] >= vals["quantile"]) and np.all(vals["quantile"] >= vals["mean"])
    perm = {
        s: objectives.Permuted(n=40, statistic=s, q=0.9).evaluate(fan, d, EOS).per_eo
        for s in ("max", "quantile", "mean")
    }
    assert np.all(perm["max"] >= perm["quantile"]) and np.all(perm["quantile"] >= perm["mean"])


def test_perturbed_is_the_worst_of_the_draws(fan):
    d = np.linspace(-0.1, 0.1, 26)
    obj = objectives.Perturbed(n=7, range=0.005, seed=2)
    direct = patopt.forced_response(fan, d + obj.draws(26), EOS).amplification.max(axis=0)
    np.testing.assert_allclose(obj.evaluate(fan, d, EOS).per_eo[0], direct, rtol=1e-12)
    perm = objectives.Permuted(n=5, seed=2)
    direct = patopt.forced_response(fan, d[perm.draws(26)], EOS).amplification.max(axis=0)
    np.testing.assert_allclose(perm.evaluate(fan, d, EOS).per_eo[0], direct, rtol=1e-12)


def test_robustness_composite_and_counts(fan):
    d = np.linspace(-0.1, 0.1, 26)
    base = objectives.Perturbed(n=10)
    rob = objectives.Robustness(base).evaluate(fan, d, EOS)
    np.testing.assert_allclose(
        rob.per_eo, rob.components["perturbed"] / rob.components["nominal"] - 1
    )
    bt = objectives.BladeTypes().evaluate(fan, d, EOS).value
    tr = objectives.ToleranceRange().evaluate(fan, d, EOS).value
    assert bt[0] == 26 and tr[0] == pytest.approx(0.2)
    comp = objectives.Composite([(objectives.Nominal(), 1.0), (objectives.BladeTypes(), 0.01)])
    s = comp.evaluate(fan, d, EOS)
    assert s.value[0] == pytest.approx(objectives.Nominal()(fan, d, EOS)[0] + 0.26)
    mx = objectives.Composite(
        [(objectives.Nominal(), 1.0), (objectives.ToleranceRange(), 10.0)], mode="max"
    ).evaluate(fan, d, EOS)
    assert mx.value[0] == pytest.approx(2.0)


# -- thesis trends on the default model -------------------------------------------------


def test_random_mistuning_peak_exceeds_large_range_by_15_percent(fan):
    peak = max(
        patopt.forced_response(
            fan, patopt.random_deviations(400, 26, a, seed=1), 3
        ).amplification.max()
        for a in (0.005, 0.01, 0.015, 0.02)
    )
    large = patopt.forced_response(
        fan, patopt.random_deviations(400, 26, 0.4, seed=1), 3
    ).amplification.max()
    assert peak >= 1.15 * large


def test_alternate_is_less_robust_than_linear_40(fan):
    rob = objectives.Robustness(objectives.Perturbed(n=100, range=0.005, seed=614))
    lin = rob.evaluate(fan, np.linspace(-0.4, 0.4, 26), [3]).value[0]
    for a in (0.005, 0.05, 0.2, 0.4):
        alt = rob.evaluate(fan, np.where(np.arange(26) % 2 == 0, a, -a), [3]).value[0]
        assert alt > lin


# -- patopt run ---------------------------------------------------------------------------

RUN = """
[model]
type = "lumped"
n_blades = 12
blade_mass = 1.0
disc_mass = 1.0
blade_stiffness = 1.0
disc_stiffness = 1.0
coupling_stiffness = 0.02
loss_factor = 0.003

[excitation]
engine_orders = [2, 3]

[pattern]
family = "pseudo_harmonic"
[pattern.search]
amplitude = [0.005, 0.3]
harmonic = [1, 6]
levels = [1, 5]

[objective]
kind = "perturbed"
n = 8
range = 0.005

[search]
sampler = "tpe"
n_trials = 6
seed = 5
"""


def _write(tmp_path, name, text):
    out = tmp_path / name
    cfg = tmp_path / f"{name}.toml"
    cfg.write_text(text + f'\n[output]\ndirectory = "{out}"\n')
    return cfg, out


def test_run_writes_outputs_and_is_reproducible(tmp_path):
    cfg1, out1 = _write(tmp_path, "a", RUN)
    cfg2, out2 = _write(tmp_path, "b", RUN)
    assert main(["run", str(cfg1)]) == 0
    assert main(["run", str(cfg2)]) == 0
    t1, t2 = pd.read_csv(out1 / "trials.csv"), pd.read_csv(out2 / "trials.csv")
    assert len(t1) == 6
    pd.testing.assert_frame_equal(t1.drop(columns="duration_s"), t2.drop(columns="duration_s"))
    best = json.loads((out1 / "best.json").read_text())
    assert len(best["deviations"]) == 12
    assert best["objective"] == pytest.approx(t1["value"].min())
    assert set(best["nominal_amplification"]) == {"2", "3"}
    assert best["blade_types"] <= 5
    model = load_config(cfg1).model
    d = np.array(best["deviations"])
    again = objectives.Perturbed(n=8, range=0.005, seed=5).evaluate(model, d, [2, 3]).value[0]
    assert again == pytest.approx(best["objective"], rel=1e-12)
    nominal = patopt.forced_response(model, d, [2, 3]).amplification
    assert best["nominal_amplification"]["3"] == pytest.approx(nominal[1], rel=1e-12)
    assert "objective" in best["out_of_sample"]
    for name in ("history.png", "best_pattern.png", "envelope.png"):
        assert (out1 / name).stat().st_size > 0


def test_rerun_continues_the_study(tmp_path):
    cfg, out = _write(tmp_path, "r", RUN)
    assert main(["run", str(cfg)]) == 0
    first = pd.read_csv(out / "trials.csv")
    assert main(["run", str(cfg), "--n-trials", "9"]) == 0
    second = pd.read_csv(out / "trials.csv")
    assert len(second) == 9
    # the finished trials are kept, not redone (same values and timings)
    pd.testing.assert_frame_equal(second.iloc[:6].reset_index(drop=True), first)
    assert main(["run", str(cfg), "--n-trials", "9"]) == 0  # nothing left to do
    assert len(pd.read_csv(out / "trials.csv")) == 9


def test_interrupted_run_loses_no_finished_trial(tmp_path, monkeypatch):
    cfg, out = _write(tmp_path, "i", RUN.replace("n_trials = 6", "n_trials = 20"))
    import objectives as objmod

    calls = {"n": 0}
    original = objmod.Perturbed.evaluate

    def flaky(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return original(self, *a, **k)

    monkeypatch.setattr(objmod.Perturbed, "evaluate", flaky)
    assert main(["run", str(cfg)]) == 130
    done = pd.read_csv(out / "trials.csv")
    assert len(done) == 4  # written on the way out
    monkeypatch.setattr(objmod.Perturbed, "evaluate", original)
    assert main(["run", str(cfg)]) == 0
    after = pd.read_csv(out / "trials.csv")
    assert len(after) == 20
    pd.testing.assert_frame_equal(after.iloc[:4][done.columns].reset_index(drop=True), done)


def test_run_with_two_workers(tmp_path):
    cfg, out = _write(tmp_path, "w", RUN.replace("n_trials = 6", "n_trials = 8"))
    assert main(["run", str(cfg), "--workers", "2"]) == 0
    assert len(pd.read_csv(out / "trials.csv")) == 8


BAD = [
    ('[pattern]\nfamily = "spiral"', "[pattern] family: got 'spiral'"),
    ("[pattern.search]\nperiod = [2, 4]", "[pattern.search] period: unknown parameter"),
    ("[pattern.search]\namplitude = [0.3, 0.1]", "low <= high"),
    ("[pattern.search]\namplitude = [-0.1, 0.1]", "both a finite number in [0, 1)"),
    ("[pattern.search]\nlevels = [0, 3]", "[pattern.search] levels: got [0, 3]"),
    ('[pattern.search]\nlevels = "3"', "[pattern.search] levels: got '3'; allowed: [low, high]"),
    ('[search]\nn_trials = "many"', "[search] n_trials: got 'many'; allowed: an integer >= 1"),
    ("[pattern]\nresolution = 0", "[pattern] resolution: got 0; allowed: a finite number"),
    ('[search]\nsampler = "bayes"', "[search] sampler: got 'bayes'; allowed: one of"),
    ("[search]\ncolour = 2", "[search] colour: unknown key"),
    ('[objective]\nkind = "best"', "[objective] kind: got 'best'"),
    ("[objective]\nrange = -0.01", "[objective] range: got -0.01; allowed: a finite number in"),
    ("[excitation]\nengine_orders = []", "[excitation] engine_orders"),
]


def _replace_section(text, new):
    head = new.splitlines()[0]
    lines = text.splitlines()
    if head in lines:
        i = lines.index(head)
        j = i + 1
        while j < len(lines) and not lines[j].startswith("["):
            j += 1
        key = new.splitlines()[1].split("=")[0].strip()
        body = [ln for ln in lines[i + 1 : j] if ln.split("=")[0].strip() != key]
        lines[i:j] = [head, *body, *new.splitlines()[1:]]
        return "\n".join(lines)
    return text + "\n" + new


@pytest.mark.parametrize("change,match", BAD)
def test_bad_run_configs(tmp_path, capsys, change, match):
    cfg, _ = _write(tmp_path, "bad", _replace_section(RUN, change))
    assert main(["run", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("patopt: error:")
    assert match in err


def test_study_writes_csv_and_markdown(tmp_path):
    text = shipped_config_text("thesis_table6_14.toml")
    text = text.replace("n = 100", "n = 5").replace(
        'directory = "results/thesis_table6_14"', f'directory = "{tmp_path / "st"}"'
    )
    cfg = tmp_path / "st.toml"
    cfg.write_text(text)
    assert main(["study", str(cfg)]) == 0
    table = pd.read_csv(tmp_path / "st" / "study.csv")
    assert len(table) == 7 + 5 + 9 + 6 + 9
    assert {"3EO nominal", "3EO perturbed", "3EO % diff", "13EO permuted"} <= set(table.columns)
    row = table[table.pattern == "linear amplitude=0.4"].iloc[0]
    model = load_config(cfg).model
    d = np.linspace(-0.4, 0.4, 26)
    assert row["6EO nominal"] == pytest.approx(patopt.forced_response(model, d, 6).amplification)
    assert row["3EO % diff"] == pytest.approx(100 * (row["3EO perturbed"] / row["3EO nominal"] - 1))
    assert (tmp_path / "st" / "study.md").read_text().count("\n") == len(table) + 2


@pytest.mark.parametrize("sampler", ["random", "grid"])
def test_other_samplers_run(tmp_path, sampler):
    text = RUN.replace('sampler = "tpe"', f'sampler = "{sampler}"\ngrid_points = 2')
    text = text.replace("n_trials = 6", "n_trials = 4")
    cfg, out = _write(tmp_path, sampler, text)
    assert main(["run", str(cfg)]) == 0
    trials = pd.read_csv(out / "trials.csv")
    assert len(trials) == 4
    if sampler == "grid":  # amplitude takes only the grid's two values
        assert set(trials["param_amplitude"].round(6)) <= {0.005, 0.3}


def test_cmaes_without_the_package_is_a_clear_error(tmp_path, capsys, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_cmaes(name, *args, **kwargs):
        if name == "cmaes":
            raise ImportError("no cmaes")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_cmaes)
    cfg, _ = _write(tmp_path, "c", RUN.replace('sampler = "tpe"', 'sampler = "cmaes"'))
    assert main(["run", str(cfg)]) == 2
    assert "pip install 'patopt[cmaes]'" in capsys.readouterr().err


def test_objectives_are_immutable_values():
    import dataclasses

    import objectives as obj

    a, b = obj.Perturbed(n=7, range=0.01, seed=3), obj.Perturbed(n=7, range=0.01, seed=3)
    assert a == b and hash(a) == hash(b)
    assert a.fresh() != a and a.fresh().stream == 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.n = 8
    assert obj.Robustness(a) == obj.Robustness(b)
    assert obj.Composite([(a, 1.0)]) == obj.Composite([(b, 1)])
    np.testing.assert_array_equal(a.draws(5), b.draws(5))
