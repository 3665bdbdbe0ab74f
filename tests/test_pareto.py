"""Multi-objective search: non-dominance, exhaustive agreement, determinism, CLI."""

import itertools

import numpy as np
import pandas as pd
import pytest
from conftest import lumped, shipped_config_text

import objectives
from patopt.cli import main
from patopt.search.pareto import ParetoSpace, design_deviations, non_dominated, pareto_search
from patopt.search.runners import DaskRunner, ProcessRunner

EOS = [2, 3]


@pytest.fixture(scope="module")
def small():
    return lumped(8, 0.02)


def _obj():
    return objectives.Perturbed(n=6, range=0.005, seed=3)


def _front_F(front):
    return {(round(a, 10), int(b)) for a, b in zip(front["objective"], front["blade_types"])}


TINY = ParetoSpace(
    families=("pseudo_linear", "n_periodic"),
    blade_types=(1, 3),
    amplitude=(0.01, 0.1, 0.3),
    amplitude_choices=True,
)


def test_tiny_space_front_equals_exhaustive_enumeration(small):
    res = pareto_search(
        small, EOS, TINY, objective=_obj(), pop_size=12, n_generations=12, seed=1, progress=False
    )
    designs = [
        {"family": f, "blade_types": k, "amplitude": a}
        for f, k, a in itertools.product(TINY.families, range(1, 4), TINY.amplitude)
    ]
    d = np.array([design_deviations(x, TINY, 8) for x in designs])
    value = _obj().evaluate(small, d, EOS).value
    from patopt.patterns import count_blade_types

    F = np.array([[v, count_blade_types(row)] for v, row in zip(value, d)])
    exhaustive = {(round(a, 10), int(b)) for a, b in F[non_dominated(F)]}
    assert _front_F(res.front) == exhaustive
    assert 1 in set(res.front["blade_types"])  # k = 1 (tuned up to a shift) is on the front


def test_front_is_non_dominated_and_reevaluates(small):
    space = ParetoSpace(
        families=("pseudo_harmonic", "pseudo_linear", "n_periodic"),
        blade_types=(1, 6),
        harmonic=(1, 4),
    )
    res = pareto_search(
        small, EOS, space, objective=_obj(), pop_size=16, n_generations=6, seed=2, progress=False
    )
    front = res.front
    F = front[["objective", "blade_types"]].to_numpy(float)
    assert len(non_dominated(F)) == len(front)
    for i in range(len(F)):  # nothing evaluated dominates a front point
        allF = res.evaluations[["objective", "blade_types"]].to_numpy(float)
        assert not np.any(np.all(allF <= F[i], axis=1) & np.any(allF < F[i], axis=1))
    d = front[[f"d_{j}" for j in range(8)]].to_numpy()
    np.testing.assert_allclose(_obj().evaluate(small, d, EOS).value, front["objective"], rtol=1e-12)
    from patopt.patterns import count_blade_types

    assert [count_blade_types(r) for r in d] == front["blade_types"].tolist()
    assert len(res.history) == 6 and res.history["hypervolume"].is_monotonic_increasing


def test_constraints_and_third_objective(small):
    space = ParetoSpace(families=("pseudo_linear", "n_periodic"), blade_types=(1, 5))
    res = pareto_search(
        small,
        EOS,
        space,
        objective=_obj(),
        pop_size=12,
        n_generations=4,
        seed=4,
        maximize_tolerance_range=True,
        max_nominal_af=1.2,
        min_tolerance_range=0.02,
        progress=False,
    )
    assert (res.front["nominal"] <= 1.2).all()
    assert (res.front["tolerance_range"] >= 0.02).all()
    F = np.c_[res.front["objective"], res.front["blade_types"], -res.front["tolerance_range"]]
    assert len(non_dominated(F)) == len(F)


def test_same_front_serial_and_in_processes(small):
    kw = dict(objective=_obj(), pop_size=10, n_generations=3, seed=7, progress=False)
    space = ParetoSpace(
        families=("pseudo_harmonic", "n_periodic"), blade_types=(1, 4), harmonic=(1, 4)
    )
    serial = pareto_search(small, EOS, space, **kw)
    runner = ProcessRunner(2)
    try:
        parallel = pareto_search(small, EOS, space, runner=runner, **kw)
    finally:
        runner.close()
    pd.testing.assert_frame_equal(serial.front, parallel.front)


def test_same_front_on_a_dask_local_cluster(small):
    pytest.importorskip("dask.distributed")
    kw = dict(objective=_obj(), pop_size=10, n_generations=2, seed=8, progress=False)
    space = ParetoSpace(families=("pseudo_linear", "n_periodic"), blade_types=(1, 4))
    serial = pareto_search(small, EOS, space, **kw)
    runner = DaskRunner("local", 2)
    try:
        dist = pareto_search(small, EOS, space, runner=runner, **kw)
    finally:
        runner.close()
    pd.testing.assert_frame_equal(serial.front, dist.front)


def _config(tmp_path, extra=""):
    text = shipped_config_text("pareto.toml")
    text = text.replace("pop_size = 40", "pop_size = 8").replace(
        "n_generations = 25", "n_generations = 2"
    )
    text = text.replace("n = 50", "n = 4").replace(
        "random_reference_samples = 200", "random_reference_samples = 10"
    )
    text = text.replace('directory = "results/pareto"', f'directory = "{tmp_path / "out"}"')
    cfg = tmp_path / "p.toml"
    cfg.write_text(text + extra)
    return cfg


def test_cli_pareto_writes_outputs(tmp_path, capsys):
    cfg = _config(tmp_path)
    assert main(["pareto", str(cfg)]) == 0
    out = tmp_path / "out"
    front = pd.read_csv(out / "pareto.csv")
    assert {"family", "blade_types", "objective", "d_0", "d_25", "random_reference"} <= set(front)
    hist = pd.read_csv(out / "history.csv")
    assert len(hist) == 2 and {"hypervolume", "front_size", "evaluations"} <= set(hist)
    assert (out / "pareto.png").stat().st_size > 0
    assert "| k | robust AF |" in capsys.readouterr().out


@pytest.mark.parametrize(
    "line,match",
    [
        ('families = ["spiral"]', "[pareto] families"),
        ("pop_size = 2", "[pareto] pop_size"),
        ("blade_types = [3, 1]", "[pareto] blade_types"),
        ("colour = 1", "[pareto] colour: unknown key"),
    ],
)
def test_cli_pareto_bad_config(tmp_path, capsys, line, match):
    cfg = _config(tmp_path)
    key = line.split("=")[0].strip()
    text = "\n".join(ln for ln in cfg.read_text().splitlines() if not ln.startswith(key + " "))
    text = text.replace("[pareto]\n", f"[pareto]\n{line}\n")
    cfg.write_text(text)
    assert main(["pareto", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1
