"""Blade-assembly sequencing (patopt sequence): exhaustive references and invariants."""

from __future__ import annotations

import itertools
import json
import threading
from pathlib import Path

import numpy as np
import pytest

import objectives
import patopt
import patopt.sequencing.search
from patopt.cli import main
from patopt.sequencing import (
    balance_search,
    blade_set,
    canonical,
    exploited_symmetries,
    fixed_opposition,
    model_symmetries,
    read_blades,
    repair,
    swap_deltas,
)

ROOT = Path(__file__).resolve().parents[1]
N = 8
MODEL = dict(
    type="lumped",
    n_blades=N,
    blade_mass=1.0,
    disc_mass=1.0,
    blade_stiffness=1.0,
    disc_stiffness=1.0,
    coupling_stiffness=0.05,
    loss_factor=0.01,
)


def _disc():
    m = {k: v for k, v in MODEL.items() if k != "type"}
    return patopt.LumpedDisc(**m)


def _blades(seed=5):
    rng = np.random.default_rng(seed)
    dev = rng.uniform(-0.03, 0.03, N)
    w = rng.normal(1000.0, 20.0, N)
    return [f"S{i:02d}" for i in range(N)], dev, w


def _write_csv(path, serials, dev, w, fixed=None, rows=None):
    rows = range(len(serials)) if rows is None else rows
    head = "serial,deviation,moment_weight" + (",fixed_slot" if fixed is not None else "")
    lines = [head]
    for i in rows:
        cells = [serials[i], repr(float(dev[i])), repr(float(w[i]))]
        if fixed is not None:
            cells.append("" if fixed[i] < 0 else str(fixed[i] + 1))  # the file counts from 1
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def _toml_value(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _write_config(path, eos, sequence, objective=None, out="out"):
    obj = {"kind": "nominal"} if objective is None else objective
    parts = ["[model]"] + [f"{k} = {_toml_value(v)}" for k, v in MODEL.items()]
    parts += ["[excitation]", f"engine_orders = {_toml_value(eos)}"]
    parts += ["[objective]"] + [f"{k} = {_toml_value(v)}" for k, v in obj.items()]
    parts += ["[sequence]"] + [f"{k} = {_toml_value(v)}" for k, v in sequence.items()]
    parts += ["[output]", f'directory = "{out}"']
    path.write_text("\n".join(parts) + "\n")
    return path


def _unbalance(w, orders):
    """Independent reference: |sum_j w[order_j] exp(2 pi i j / N)| by a plain loop."""
    orders = np.atleast_2d(orders)
    out = []
    for o in orders:
        u = sum(
            w[b] * complex(np.cos(2 * np.pi * j / N), np.sin(2 * np.pi * j / N))
            for j, b in enumerate(o)
        )
        out.append(abs(u))
    return np.array(out)


def _run(tmp_path, argv):
    code = main(argv)
    return code, json.loads((tmp_path / "res" / "sequence.json").read_text()) if code == 0 else None


@pytest.mark.parametrize(
    "eos, symmetries", [([2, 6], ["reflection", "rotation"]), ([3], ["rotation"])]
)
def test_best_and_worst_are_the_exhaustive_ones(tmp_path, eos, symmetries):
    """N = 8: every order (blade 0 in slot 0 covers all rotations) under the balance limit."""
    serials, dev, w = _blades()
    perms = np.array([(0, *p) for p in itertools.permutations(range(1, N))])
    u = _unbalance(w, perms)
    limit = float(np.quantile(u, 0.3))
    af = patopt.forced_response(_disc(), dev[perms], eos).amplification.max(axis=1)
    ok = u <= limit
    true_best, true_worst = af[ok].min(), af[ok].max()
    assert af.min() < true_best - 1e-3  # the limit binds: the unconstrained best is lower
    csv = _write_csv(tmp_path / "b.csv", serials, dev, w)
    cfg = _write_config(
        tmp_path / "c.toml", eos, {"balance_limit": limit, "seed": 1, "effort": 1.0}
    )  # default effort (at effort 0.3 the [3] case's search missed the best by 1.7 %)
    code, res = _run(
        tmp_path,
        ["sequence", str(cfg), "--blades", str(csv), "--worst", "--output", str(tmp_path / "res")],
    )
    assert code == 0
    assert res["symmetries"] == symmetries
    assert res["objective"] == pytest.approx(true_best, abs=1e-9)
    assert res["worst"]["objective"] == pytest.approx(true_worst, abs=1e-9)
    for fig in (res, res["worst"], res["baselines"]["balance_only"]):
        o = [serials.index(s) for s in fig["order"]]
        assert sorted(o) == list(range(N))
        assert _unbalance(w, o)[0] <= limit + 1e-9
        assert fig["unbalance"] == pytest.approx(_unbalance(w, o)[0], rel=1e-9)
        ref = patopt.forced_response(_disc(), dev[o], eos).amplification
        assert [fig["nominal_amplification"][str(e)] for e in eos] == pytest.approx(ref, rel=1e-9)
    rnd = res["baselines"]["random"]
    assert rnd["n"] == patopt.sequencing.search.N_RANDOM and rnd["p5"] <= rnd["p50"] <= rnd["p95"]
    lo, hi = rnd["percentile_ci95"]
    assert 0.0 <= lo <= rnd["percentile"] <= hi <= 100.0 and hi - lo < 20.0
    assert true_best - 1e-9 <= rnd["p5"] and rnd["p95"] <= true_worst + 1e-9
    sheet = (tmp_path / "res" / "sequence.csv").read_text().splitlines()
    assert sheet[0].startswith("# slots 1..N: slot 1 at the reference mark")
    assert sheet[1] == "slot,serial,deviation,moment_weight,angle_deg"
    assert [line.split(",")[1] for line in sheet[2:]] == res["order"]
    assert [int(line.split(",")[0]) for line in sheet[2:]] == list(range(1, N + 1))
    assert [s["slot"] for s in res["slots"]] == list(range(1, N + 1))
    assert [s["serial"] for s in res["slots"]] == res["order"]
    assert res["slot_convention"]["first"] == 1
    assert res["slot_convention"]["direction"] == "clockwise from front"
    assert (tmp_path / "res" / "sequence.png").stat().st_size > 0
    assert "| slot |" in (tmp_path / "res" / "sequence.md").read_text()


def test_fixed_slots_respected_and_exhaustive(tmp_path):
    serials, dev, w = _blades(seed=11)
    fixed = np.full(N, -1)
    fixed[3], fixed[6] = 0, 5  # blade S03 in slot 0, S06 in slot 5
    free_blades = [b for b in range(N) if fixed[b] < 0]
    free_slots = [s for s in range(N) if s not in (0, 5)]
    perms = []
    for p in itertools.permutations(free_blades):
        o = np.empty(N, int)
        o[0], o[5] = 3, 6
        o[free_slots] = p
        perms.append(o)
    perms = np.array(perms)
    u = _unbalance(w, perms)
    limit = float(np.quantile(u, 0.4))
    af = patopt.forced_response(_disc(), dev[perms], [3]).amplification
    csv = _write_csv(tmp_path / "b.csv", serials, dev, w, fixed=fixed)
    cfg = _write_config(
        tmp_path / "c.toml", [3], {"balance_limit": limit, "seed": 3, "effort": 0.3}
    )
    code, res = _run(
        tmp_path, ["sequence", str(cfg), "--blades", str(csv), "--output", str(tmp_path / "res")]
    )
    assert code == 0
    assert res["symmetries"] == []
    assert res["order"][0] == "S03" and res["order"][5] == "S06"
    assert res["baselines"]["balance_only"]["order"][0] == "S03"
    assert res["objective"] == pytest.approx(af[u <= limit].min(), abs=1e-9)


def test_shuffled_rows_change_no_figure(tmp_path):
    serials, dev, w = _blades(seed=7)
    eos = [2, 6]
    obj = {"kind": "perturbed", "n": 4, "statistic": "max"}
    seq = {"balance_limit": 40.0, "seed": 4, "effort": 0.2, "frequency_uncertainty": 0.004}
    cfg = _write_config(tmp_path / "c.toml", eos, seq, objective=obj)
    results = []
    for k, rows in enumerate([range(N), [5, 2, 7, 0, 3, 1, 6, 4]]):
        csv = _write_csv(tmp_path / f"b{k}.csv", serials, dev, w, rows=rows)
        out = tmp_path / "res"
        code, res = _run(
            tmp_path, ["sequence", str(cfg), "--blades", str(csv), "--output", str(out)]
        )
        assert code == 0
        for key in ("blades", "config"):
            res.pop(key)
        res["baselines"].pop("as_listed")
        results.append(res)
    assert results[0] == results[1]


def test_balance_only_beats_fixed_opposition_on_the_example():
    b = read_blades(ROOT / "configs" / "sequence_blades.csv", 26)
    w = b.weights
    fo = fixed_opposition(w)
    # the classic method: heaviest in slot 0, next heaviest opposite
    assert fo[0] == np.argmax(w) and fo[13] == np.argsort(-w)[1]
    order, residual = balance_search(w, np.arange(26), seed=0)
    z = np.exp(2j * np.pi * np.arange(26) / 26)
    assert residual == pytest.approx(abs(np.sum(w[order] * z)), rel=1e-9, abs=1e-9)
    assert sorted(order) == list(range(26))
    assert abs(np.sum(w[fo] * z)) >= 10 * residual


def test_swap_update_and_repair_never_exceed_the_limit():
    rng = np.random.default_rng(0)
    w = rng.normal(1.6e5, 600.0, 26)
    z = np.exp(2j * np.pi * np.arange(26) / 26)
    order = rng.permutation(26)
    u0 = np.sum(w[order] * z)
    d = swap_deltas(w, order)
    for a, b in [(0, 1), (3, 17), (25, 4)]:
        o = order.copy()
        o[[a, b]] = o[[b, a]]
        assert u0 + d[a, b] == pytest.approx(np.sum(w[o] * z), rel=1e-12)
    movable = np.ones(26, bool)
    movable[[0, 7]] = False
    for _ in range(50):
        start = rng.permutation(26)
        o, ok = repair(w, start, 30.0, movable=movable, deviations=rng.normal(size=26))
        assert ok and abs(np.sum(w[o] * z)) <= 30.0
        assert o[0] == start[0] and o[7] == start[7] and sorted(o) == list(range(26))


def test_symmetries_of_the_models():
    disc = _disc()
    assert model_symmetries(disc) == {"rotation", "reflection"}
    assert exploited_symmetries(disc, [3]) == {"rotation"}
    assert exploited_symmetries(disc, [3, 5]) == {"rotation", "reflection"}  # 5 = -3 mod 8
    assert exploited_symmetries(disc, [2, 6], fixed=True) == set()
    assert exploited_symmetries(disc, [2, 6], disc=1j) == set()
    skew = patopt.CyclicModel(
        n_blades=N,
        sector_mass=np.eye(2),
        sector_stiffness=np.array([[1.0, -1.0], [-1.0, 2.3]]),
        sector_coupling=np.array([[0.0, -0.02], [-0.05, -0.05]]),
        blade_dofs=[0],
        force_dofs=[0],
        response_dofs=[0],
        loss_factor=0.01,
    )
    assert model_symmetries(skew) == {"rotation"}
    # the claim itself: reflecting an order equals negating the engine order
    _, dev, _ = _blades()
    refl = dev[(-np.arange(N)) % N]
    a = patopt.forced_response(disc, np.stack([dev, refl]), [3, -3]).amplification
    assert a[1, 0] == pytest.approx(a[0, 1], rel=1e-9)
    assert a[1, 0] != pytest.approx(a[0, 0], rel=1e-6)  # and 3EO alone is not symmetric
    perms = np.array([np.roll(np.arange(N), k) for k in range(N)])
    allc = np.vstack([perms, perms[:, (-np.arange(N)) % N]])
    assert len({tuple(c) for c in canonical(allc, {"rotation", "reflection"})}) == 1
    assert len({tuple(c) for c in canonical(allc, {"rotation"})}) == 2


def test_api_and_cancel():
    serials, dev, w = _blades()
    rows = [
        (i + 2, {"serial": s, "deviation": str(d), "moment_weight": str(x)})
        for i, (s, d, x) in enumerate(zip(serials, dev, w))
    ]
    blades = blade_set(rows, N)
    stop = threading.Event()
    stop.set()
    res = patopt.sequence(
        _disc(),
        blades,
        [3],
        objective=objectives.Nominal(),
        balance_limit=60.0,
        cancel=stop,
        n_random=10,
    )
    assert isinstance(res, patopt.SequenceResult) and res.complete is False
    assert sorted(res.order) == serials and res.unbalance <= 60.0


def _bad(tmp_path, capsys, csv_text=None, config_extra=None, objective=None, argv_extra=()):
    csv = tmp_path / "blades.csv"
    if csv_text is None:
        serials, dev, w = _blades()
        _write_csv(csv, serials, dev, w)
    else:
        csv.write_text(csv_text)
    seq = {"balance_limit": 50.0}
    seq.update(config_extra or {})
    cfg = _write_config(tmp_path / "c.toml", [3], seq, objective=objective)
    capsys.readouterr()
    code = main(
        ["sequence", str(cfg), "--blades", str(csv), "--output", str(tmp_path / "res"), *argv_extra]
    )
    err = capsys.readouterr().err.strip()
    return code, err


def _csv(rows, head="serial,deviation,moment_weight"):
    return head + "\n" + "\n".join(rows) + "\n"


GOOD = [f"S{i},0.0{i},{1000 + i}" for i in range(N)]

BAD_CSVS = [
    (_csv(GOOD, head="serial,moment_weight,extra"), "unknown column 'extra'"),
    (
        _csv([r.rsplit(",", 1)[0] for r in GOOD], head="serial,moment_weight"),
        "missing column 'frequency or deviation'",
    ),
    (
        _csv(GOOD[:-1] + ["S0,0.01,1000"]),
        "line 9, column serial: duplicate serial 'S0' (also on line 2)",
    ),
    (
        _csv(GOOD[:3] + ["S3,abc,1003"] + GOOD[4:]),
        "line 5, column deviation: 'abc' is not a number",
    ),
    (
        _csv(GOOD[:3] + ["S3,nan,1003"] + GOOD[4:]),
        "line 5, column deviation: 'nan' is not a finite number",
    ),
    (
        _csv(GOOD[:3] + ["S3,0.01,heavy"] + GOOD[4:]),
        "column moment_weight: 'heavy' is not a number",
    ),
    (
        _csv(GOOD[:3] + ["S3,0.01,1e308"] + GOOD[4:]),
        "line 5, column moment_weight: must be in [0, 1e+15]",
    ),
    (
        _csv(GOOD[:3] + ["S3,0.01,-5"] + GOOD[4:]),
        "line 5, column moment_weight: must be in [0, 1e+15]",
    ),
    (_csv(GOOD[:-1]), "7 blades, but the model has n_blades = 8"),
    (
        _csv(
            [r + ("," + ("2" if i in (1, 4) else "")) for i, r in enumerate(GOOD)],
            head="serial,deviation,moment_weight,fixed_slot",
        ),
        "line 6, column fixed_slot: slot 2 is already taken by serial 'S1' (line 3)",
    ),
    (
        _csv(
            [r + ("," + ("9" if i == 0 else "")) for i, r in enumerate(GOOD)],
            head="serial,deviation,moment_weight,fixed_slot",
        ),
        "column fixed_slot: 9 is out of range; slots are 1..8",
    ),
    (
        _csv(GOOD, head="serial,deviation,moment_weight").replace("S2,0.02,1002", "S2,0.02"),
        "line 4: 2 cells",
    ),
]


@pytest.mark.parametrize("text, message", BAD_CSVS)
def test_bad_csv_exit_2_with_one_line(tmp_path, capsys, text, message):
    code, err = _bad(tmp_path, capsys, csv_text=text)
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("patopt: error: ")
    assert message in err


BAD_CONFIGS = [
    ({"balance_limt": 5.0}, None, "[sequence] balance_limt: unknown key"),
    ({"balance_limit": -1.0}, None, "[sequence] balance_limit: must be a number >= 0"),
    ({"balance_limit": "50"}, None, "[sequence] balance_limit: must be a number >= 0"),
    ({"moment_weight_unit": "kg*m"}, None, '[sequence] moment_weight_unit: must be one of "g*mm"'),
    ({"effort": 0}, None, "[sequence] effort: must be a number in (0, 100]"),
    ({"seed": 1.5}, None, "[sequence] seed: must be an integer >= 0"),
    ({"worst": "yes"}, None, "[sequence] worst: must be true or false"),
    (
        {"disc_unbalance": [1.0]},
        None,
        "[sequence] disc_unbalance: must be [magnitude >= 0, angle_deg]",
    ),
    ({"balance_limit": 1e-6}, None, "[sequence] balance_limit: 1e-06 g*mm is unreachable"),
    ({"moment_weight_uncertainty": 0.5}, None, "is unreachable: the moment-weight uncertainty"),
    (
        {"frequency_uncertainty": 0.004},
        {"kind": "perturbed", "n": 4, "range": 0.005},
        "[objective] range: 0.005 differs from [sequence] frequency_uncertainty = 0.004",
    ),
    ({}, {"kind": "permuted"}, "[objective] kind: got 'permuted'; allowed for sequencing"),
    (
        {"frequency_uncertainty": 0.004},
        None,
        "frequency_uncertainty: 0.004 needs [objective] kind = 'perturbed'",
    ),
]


@pytest.mark.parametrize("extra, objective, message", BAD_CONFIGS)
def test_bad_config_exit_2_with_one_line(tmp_path, capsys, extra, objective, message):
    code, err = _bad(tmp_path, capsys, config_extra=extra, objective=objective)
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("patopt: error: ")
    assert message in err


def test_replace_finds_the_best_exchange(tmp_path):
    """An assembled N = 8 disc and 2 spares: every 1- and 2-blade exchange by enumeration."""
    serials, dev, w = _blades(seed=13)
    fixed = np.array([3, 0, 6, 1, 7, 2, 5, 4])  # blade i sits in slot fixed[i]
    csv = _write_csv(tmp_path / "disc.csv", serials, dev, w, fixed=fixed)
    sp_dev, sp_w = np.array([-0.025, 0.01]), np.array([1010.0, 985.0])
    _write_csv(tmp_path / "spares.csv", ["P1", "P2"], sp_dev, sp_w)
    d_all, w_all = np.concatenate([dev, sp_dev]), np.concatenate([w, sp_w])
    current = np.argsort(fixed)
    options = [((), current)]
    for s in range(N):
        for q in (8, 9):
            o = current.copy()
            o[s] = q
            options.append((((s, q),), o))
    for s1, s2 in itertools.combinations(range(N), 2):
        for q1, q2 in ((8, 9), (9, 8)):
            o = current.copy()
            o[s1], o[s2] = q1, q2
            options.append((((s1, q1), (s2, q2)), o))
    orders = np.array([o for _, o in options])
    u = np.array([abs(np.sum(w_all[o] * np.exp(2j * np.pi * np.arange(N) / N))) for o in orders])
    af = patopt.forced_response(_disc(), d_all[orders], [3]).amplification
    limit = float(np.quantile(u, 0.5))
    ok = u <= limit
    best = af[ok].min()
    near = [i for i in np.flatnonzero(ok) if af[i] <= best * 1.01]
    fewest = min(len(options[i][0]) for i in near)
    cfg = _write_config(tmp_path / "c.toml", [3], {"balance_limit": limit, "effort": 1.0})
    argv = ["sequence", str(cfg), "--blades", str(csv), "--replace", str(tmp_path / "spares.csv")]
    code, res = _run(tmp_path, [*argv, "--output", str(tmp_path / "res")])
    assert code == 0
    rep = res["replace"]
    assert rep["n_pairs_evaluated"] == int(ok[1 + 2 * N :].sum())  # every balanced pair
    assert rep["options"][0]["objective"] == pytest.approx(best, abs=1e-9)
    assert rep["current"]["objective"] == pytest.approx(af[0], abs=1e-9)
    chosen = rep["options"][rep["recommended"]]
    assert chosen["moved"] == fewest and chosen["objective"] <= best * 1.01 + 1e-12
    assert all(o["unbalance"] <= limit for o in rep["options"])
    assert res["order"] == chosen["order"]
    v = res["validation"]  # out of sample against the disc as assembled
    assert v["comparators"]["balance_only"] == "the disc as assembled"
    assert v["p_beats_balance_only"]["n"] >= 1 and 0 <= v["p_beats_balance_only"]["p"] <= 1


def test_replace_needs_an_assembled_disc(tmp_path, capsys):
    serials, dev, w = _blades()
    fixed = np.array([0, 1, 2, 3, 4, 5, 6, -1])
    csv = _write_csv(tmp_path / "disc.csv", serials, dev, w, fixed=fixed)
    _write_csv(tmp_path / "spares.csv", ["P1"], [0.01], [1000.0])
    cfg = _write_config(tmp_path / "c.toml", [3], {})
    capsys.readouterr()
    code = main(
        ["sequence", str(cfg), "--blades", str(csv), "--replace", str(tmp_path / "spares.csv")]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "must be an assembled disc" in err and "'S07'" in err


def test_study_names_best_and_worst_arrangements(tmp_path):
    serials, dev, w = _blades()
    perms = np.array([(0, *p) for p in itertools.permutations(range(1, N))])
    af = patopt.forced_response(_disc(), dev[perms], [3]).amplification
    _write_csv(tmp_path / "b.csv", serials, dev, w)
    cfg = _write_config(tmp_path / "c.toml", [3], {"seed": 2, "effort": 0.3})
    text = cfg.read_text() + "\n".join(
        [
            "[study]",
            "n = 5",
            "permutations = false",
            *[
                f'[[study.patterns]]\nfamily = "arrangement"\nblades = "b.csv"\norder = "{o}"'
                for o in ("listed", "best", "worst")
            ],
        ]
    )
    cfg.write_text(text + "\n")
    assert main(["study", str(cfg), "--output", str(tmp_path / "st")]) == 0
    import pandas as pd

    table = pd.read_csv(tmp_path / "st" / "study.csv")
    assert list(table["pattern"]) == ["arrangement listed", "arrangement best", "arrangement worst"]
    nominal = table["3EO nominal"].to_numpy()
    listed = patopt.forced_response(_disc(), dev, 3).amplification
    assert nominal == pytest.approx([listed, af.min(), af.max()], abs=1e-9)


def test_shipped_configs_and_blades(tmp_path):
    import sys

    from patopt.jobs import prepare

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from make_sequence_blades import make_blades, write_csv

    write_csv(tmp_path / "b.csv", make_blades(26, 2026))
    assert (tmp_path / "b.csv").read_text() == (ROOT / "configs/sequence_blades.csv").read_text()
    blades = str(ROOT / "configs/sequence_blades.csv")
    job = prepare(
        "sequence", str(ROOT / "configs/sequence_example.toml"), options={"blades": blades}
    )
    assert job.config.model.n_blades == 26
    prepare("study", str(ROOT / "configs/sequence_study.toml"))


def test_frequencies_become_deviations(tmp_path):
    rows = ["serial,frequency,moment_weight"] + [f"B{i},{100 + i},{1000 + i}" for i in range(N)]
    (tmp_path / "f.csv").write_text("\n".join(rows) + "\n")
    own = read_blades(tmp_path / "f.csv", N)
    assert own.deviations == pytest.approx((100 + np.arange(N)) / 103.5 - 1, rel=1e-12)
    given = read_blades(tmp_path / "f.csv", N, nominal_frequency=100.0)
    assert given.deviations == pytest.approx(np.arange(N) / 100.0, abs=1e-12)
    assert given.serials == tuple(f"B{i}" for i in range(N))
