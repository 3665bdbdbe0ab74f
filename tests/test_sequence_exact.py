"""Sequencing: proven optimum by enumeration, effort that buys quality, out-of-sample
validation. Every reference here is an independent brute force over the permutations."""

from __future__ import annotations

import functools
import itertools
import json

import numpy as np
import pytest
from conftest import lumped_toml, run_sequence, sequence_case

import objectives
import patopt
import patopt.sequencing.search
from patopt.cli import main
from patopt.sequencing import blade_set
from patopt.sequencing.exact import distinct_orders, n_distinct
from patopt.sequencing.explain import pattern_correlations
from patopt.sequencing.validation import FRESH_STREAM, N_SETS, wilson


def _disc(n, coupling=0.05):
    return patopt.LumpedDisc(
        n_blades=n,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=coupling,
        loss_factor=0.01,
    )


def _blades(n, seed, spread=0.03):
    rng = np.random.default_rng(seed)
    dev = rng.uniform(-spread, spread, n)
    w = rng.normal(1000.0, 20.0, n)
    rows = [
        (
            i + 2,
            {"serial": f"S{i:02d}", "deviation": repr(float(d)), "moment_weight": repr(float(x))},
        )
        for i, (d, x) in enumerate(zip(dev, w))
    ]
    return blade_set(rows, n), dev, w


@functools.lru_cache(maxsize=4)
def _brute(n, seed, eos):
    """Every order with blade 0 in slot 0 (rotations are the same disc): |U| by a plain
    sum over the slots, and the nominal AF (max over the EOs)."""
    _, dev, w = _blades(n, seed)
    perms = np.array([(0, *p) for p in itertools.permutations(range(1, n))])
    u = np.zeros(len(perms), complex)
    for j in range(n):
        u += w[perms[:, j]] * complex(np.cos(2 * np.pi * j / n), np.sin(2 * np.pi * j / n))
    af = patopt.forced_response(_disc(n), dev[perms], list(eos)).amplification
    return np.abs(u), af.reshape(len(perms), -1).max(axis=1)


@pytest.mark.parametrize(
    "n, eos, tight, effort",
    [(8, [3], False, 2.0), (8, [3], True, 1.0), (9, [2, 7], False, 6.0), (9, [2, 7], True, 1.0)],
)
def test_enumeration_proves_best_and_worst(n, eos, tight, effort):
    blades, _, _ = _blades(n, seed=n)
    u, af = _brute(n, n, tuple(eos))
    limit = float(np.quantile(u, 0.1)) if tight else None
    ok = np.ones(len(u), bool) if limit is None else u <= limit
    res = patopt.sequence(
        _disc(n),
        blades,
        eos,
        objective=objectives.Nominal(),
        balance_limit=limit,
        effort=effort,
        worst=True,
        n_random=50,
        seed=1,
    )
    reflection = "reflection" in res.symmetries
    assert reflection == (eos == [2, 7])  # 7 = -2 mod 9: the EO set is closed under negation
    assert res.optimal is True and res.exact["method"] == "enumeration"
    assert res.exact["n_feasible"] == int(ok.sum()) // (2 if reflection else 1)
    assert res.objective == pytest.approx(af[ok].min(), abs=1e-10)
    assert res.worst["objective"] == pytest.approx(af[ok].max(), abs=1e-10)
    assert res.exact["worst"] == pytest.approx(af[ok].max(), abs=1e-10)
    order = [blades.index(s) for s in res.order]
    assert limit is None or res.unbalance <= limit
    assert sorted(order) == list(range(n))


def test_enumeration_of_a_perturbed_objective_with_fixed_slots():
    """Fixed slots (no symmetry), worst of 4 draws that follow the blade, tight limit."""
    n = 8
    _, dev, w = _blades(n, seed=21)
    fixed = np.full(n, -1)
    fixed[2] = 4  # blade S02 in slot 4
    rows = [
        (
            i + 2,
            {
                "serial": f"S{i:02d}",
                "deviation": repr(float(dev[i])),
                "moment_weight": repr(float(w[i])),
                "fixed_slot": "" if fixed[i] < 0 else str(fixed[i] + 1),  # from 1
            },
        )
        for i in range(n)
    ]
    blades = blade_set(rows, n)
    obj = objectives.Perturbed(n=4, range=0.004, seed=9)
    delta = obj.draws(n)
    others = [b for b in range(n) if b != 2]
    slots = [s for s in range(n) if s != 4]
    perms = []
    for p in itertools.permutations(others):
        o = np.empty(n, int)
        o[4] = 2
        o[slots] = p
        perms.append(o)
    perms = np.array(perms)
    z = np.exp(2j * np.pi * np.arange(n) / n)
    u = np.abs((w[perms] * z).sum(axis=1))
    limit = float(np.quantile(u, 0.03))
    batch = (dev[perms][:, None, :] + delta[:, perms].transpose(1, 0, 2)).reshape(-1, n)
    af = patopt.forced_response(_disc(n), batch, [2, 3]).amplification.reshape(len(perms), 4, 2)
    val = af.max(axis=1).max(axis=1)
    ok = u <= limit
    res = patopt.sequence(
        _disc(n), blades, [2, 3], objective=obj, balance_limit=limit, worst=True, n_random=30
    )
    assert res.optimal and res.symmetries == [] and res.exact["n_feasible"] == int(ok.sum())
    assert res.objective == pytest.approx(val[ok].min(), abs=1e-10) or res.recommended != "searched"
    assert res.exact["best"] == pytest.approx(val[ok].min(), abs=1e-10)
    assert res.worst["objective"] == pytest.approx(val[ok].max(), abs=1e-10)
    assert res.order[4] == "S02"


@pytest.mark.parametrize("n, sym", [(6, {"rotation"}), (6, {"rotation", "reflection"}), (5, set())])
def test_distinct_orders_are_each_order_once(n, sym):
    """The generated orders are distinct, canonical and cover every order's class."""
    orders = np.vstack(list(distinct_orders(np.arange(n), np.arange(n), sym)))
    assert len(orders) == n_distinct(n, sym)
    assert len({tuple(o) for o in orders}) == len(orders)
    classes = set()
    for p in itertools.permutations(range(n)):
        p = np.array(p)
        variants = [p]
        if "rotation" in sym:
            variants = [np.roll(p, k) for k in range(n)]
        if "reflection" in sym:
            variants += [v[(-np.arange(n)) % n] for v in variants]
        classes.add(min(tuple(v) for v in variants))
    assert len(classes) == len(orders)


def test_exact_false_always_searches():
    blades, _, _ = _blades(8, seed=2)
    res = patopt.sequence(
        _disc(8), blades, [3], objective=objectives.Nominal(), exact=False, n_random=10
    )
    assert res.optimal is False and res.exact["method"] == "search"
    assert res.exact["reason"] == "enumeration not asked for"
    # why this order: the sensitivity of the 3EO AF to each slot's deviation
    d = np.array(res.deviations)
    h = 1e-4
    for j in (0, res.why["top_slots"][0]["slot"] - 1):  # "slot" numbered from 1
        e = np.zeros(8)
        e[j] = h
        up, down = (patopt.forced_response(_disc(8), d + s * e, 3).amplification for s in (1, -1))
        assert res.why["sensitivity"][j] == pytest.approx((up - down) / (2 * h), rel=1e-6)
    top = [abs(t["sensitivity"]) for t in res.why["top_slots"]]
    assert top == sorted(top, reverse=True) and top[0] == max(np.abs(res.why["sensitivity"]))


def test_nearest_named_pattern():
    j = np.arange(12)
    assert pattern_correlations(0.01 * np.cos(2 * np.pi * 2 * j / 12 + 0.7))[
        "harmonic 2"
    ] == pytest.approx(1.0, abs=1e-12)
    pats = pattern_correlations(0.02 * (-1.0) ** j + 0.001 * np.sin(2 * np.pi * j / 12))
    assert max(pats, key=lambda k: abs(pats[k])) == "alternate"
    assert pattern_correlations(0.5 - j / 12.0)["linear"] == pytest.approx(-1.0, abs=1e-12)


def test_large_problem_is_a_search_result():
    blades, _, _ = _blades(11, seed=2)
    res = patopt.sequence(
        _disc(11), blades, [3], objective=objectives.Nominal(), effort=0.2, n_random=20
    )
    assert res.optimal is False and res.exact["method"] == "search"
    assert (
        res.exact["n_distinct"] == 10 * 9 * 8 * 7 * 6 * 5 * 4 * 3 * 2 and res.exact["gap"] is None
    )


@pytest.mark.parametrize("fill", [False, True])
def test_effort_is_monotone_and_spends_more(monkeypatch, fill):
    """Effort k runs the rounds of effort 1 and more: never worse, about k times the work
    (rounds of floor(effort), or rounds until the budget is spent)."""
    monkeypatch.setattr(patopt.sequencing.search, "FILL_BUDGET", fill)
    n = 11
    blades, dev, w = _blades(n, seed=4)
    common = dict(
        objective=objectives.Nominal(), balance_limit=25.0, n_random=20, seed=3, exact=False
    )  # the search at both efforts (effort 3 would enumerate its 251,934 feasible orders)
    runs = {e: patopt.sequence(_disc(n, 0.02), blades, [3, 5], effort=e, **common) for e in (1, 3)}
    assert runs[1].exact["method"] == "search"
    assert runs[3].searched is None and runs[1].searched is None
    assert runs[3].objective <= runs[1].objective + 1e-12
    cost = {e: r.exact["cost"] for e, r in runs.items()}  # exact evaluations + estimates
    assert 1.8 * cost[1] <= cost[3] <= 3.5 * cost[1]
    if fill:  # the budget is spent (exact evaluations, and estimates at their cost)
        assert runs[3].exact["cost"] >= 3 * 100 * n
    again = patopt.sequence(_disc(n, 0.02), blades, [3, 5], effort=1, **common)
    assert again.order == runs[1].order and again.evaluations == runs[1].evaluations


def test_validation_reproduces_and_matches_a_direct_rescoring(tmp_path):
    n = 8
    dev = sequence_case(tmp_path, n, 0.03, 0.004)
    a, b = run_sequence(tmp_path, "a"), run_sequence(tmp_path, "b")
    assert a["validation"] == b["validation"] and a["order"] == b["order"]
    v = a["validation"]
    assert v["n_sets"] == N_SETS and v["n_draws"] == 5 and v["frequency_uncertainty"] == 0.004
    serials = [f"S{i:02d}" for i in range(n)]
    obj = objectives.Perturbed(n=5, range=0.004, seed=6)
    model = _disc(n)

    def fresh_af(order):
        """The nominal 3EO AF on each fresh true disc, shape (sets, draws)."""
        out = []
        for i in range(N_SETS):
            delta = obj.fresh(FRESH_STREAM + i).draws(n)
            out.append(patopt.forced_response(model, dev[order] + delta[:, order], 3).amplification)
        return np.array(out)

    chosen = [serials.index(s) for s in a["order"]]
    bal = [serials.index(s) for s in a["baselines"]["balance_only"]["order"]]
    rec_af, bal_af = fresh_af(chosen), fresh_af(bal)
    stat = rec_af.mean(axis=1)  # the default statistic: the mean of the draws
    assert v["recommended"]["mean"] == pytest.approx(stat.mean(), rel=1e-10)
    lo, hi = v["recommended"]["ci95"]
    assert lo < stat.mean() < hi
    assert v["balance_only"]["mean"] == pytest.approx(bal_af.mean(), rel=1e-10)
    if a["recommended"] == "searched":
        wins = np.mean(rec_af < bal_af) + 0.5 * np.mean(rec_af == bal_af)
        assert v["p_beats_balance_only"]["p"] == pytest.approx(wins, abs=1e-12)
        assert v["better_than_balance_only"] == (wins >= 0.8)
    assert v["p_beats_balance_only"]["ci95"] == pytest.approx(
        wilson(v["p_beats_balance_only"]["p"] * 50, 50)
    )
    md = (tmp_path / "a" / "sequence.md").read_text()
    assert "Out of sample" in md and "## Why this order" in md


def test_a_recommendation_lost_in_the_noise_gives_balance_only(tmp_path):
    """Blades within +-0.01 % measured with +-1 % uncertainty: the order is noise."""
    sequence_case(tmp_path, 8, 0.0001, 0.01)
    res = run_sequence(tmp_path, "a")
    v = res["validation"]
    assert v["p_beats_balance_only"]["p"] < 0.8 and not v["better_than_balance_only"]
    assert res["order"] == res["baselines"]["balance_only"]["order"]
    assert res["recommended"] == "balance_only" or res["searched"] is None
    sheet = (tmp_path / "a" / "sequence.csv").read_text().splitlines()
    assert [r.split(",")[1] for r in sheet[2:]] == res["baselines"]["balance_only"]["order"]
    assert "not better than balance-only" in (tmp_path / "a" / "sequence.md").read_text()


def test_default_objective_is_the_mean_of_20_draws():
    from patopt.jobs.sequence import SequenceSettings, sequence_objective

    obj = sequence_objective(None, SequenceSettings(frequency_uncertainty=0.003))
    assert (obj.n, obj.statistic, obj.range) == (20, "mean", 0.003)
    obj = sequence_objective({"kind": "perturbed", "statistic": "max"}, SequenceSettings())
    assert (obj.n, obj.statistic) == (20, "max")
    obj = sequence_objective({"kind": "perturbed", "n": 7}, SequenceSettings())
    assert (obj.n, obj.statistic) == (7, "mean")


def test_remove_a_named_blade_against_every_option(tmp_path):
    """N = 8 assembled, S03 out, 2 spares, 2 other blades may move: all 44 options."""
    n = 8
    _, dev, w = _blades(n, seed=41)
    fixed = np.array([3, 0, 6, 1, 7, 2, 5, 4])
    lines = ["serial,deviation,moment_weight,fixed_slot"] + [
        f"S{i:02d},{float(dev[i])!r},{float(w[i])!r},{fixed[i] + 1}" for i in range(n)
    ]
    (tmp_path / "disc.csv").write_text("\n".join(lines) + "\n")
    sp_dev, sp_w = np.array([-0.02, 0.015]), np.array([1030.0, 975.0])
    (tmp_path / "spares.csv").write_text(
        "serial,deviation,moment_weight\nP1,-0.02,1030.0\nP2,0.015,975.0\n"
    )
    d_all, w_all = np.concatenate([dev, sp_dev]), np.concatenate([w, sp_w])
    current = np.argsort(fixed)
    s0 = fixed[3]
    options = []
    for q in (8, 9):
        o = current.copy()
        o[s0] = q
        options.append((o, 0))
        for a, b in itertools.combinations([j for j in range(n) if j != s0], 2):
            c = o.copy()
            c[[a, b]] = c[[b, a]]
            options.append((c, 2))
    orders = np.array([o for o, _ in options])
    z = np.exp(2j * np.pi * np.arange(n) / n)
    u = np.abs((w_all[orders] * z).sum(axis=1))
    af = patopt.forced_response(_disc(n), d_all[orders], [3]).amplification
    limit = float(np.quantile(u, 0.3))
    ok = u <= limit
    assert not ok[[0, 22]].all()  # a plain exchange does not always meet the limit
    best = af[ok].min()
    near = [i for i in np.flatnonzero(ok) if af[i] <= best * 1.01]
    fewest = min(options[i][1] for i in near)
    toml = _write_lumped(tmp_path, n, limit, max_moves=2)
    argv = ["sequence", str(toml), "--blades", str(tmp_path / "disc.csv")]
    argv += ["--replace", str(tmp_path / "spares.csv"), "--remove", "S03"]
    assert main([*argv, "--output", str(tmp_path / "res")]) == 0
    res = json.loads((tmp_path / "res" / "sequence.json").read_text())
    rep = res["replace"]
    assert rep["n_options"] == len(options)
    chosen = rep["options"][rep["recommended"]]
    assert chosen["moved"] == fewest and chosen["objective"] <= best * 1.01 + 1e-12
    assert min(o["objective"] for o in rep["options"]) == pytest.approx(best, abs=1e-10)
    assert chosen["unbalance"] <= limit and "S03" not in res["order"]
    assert rep["moves"][0] == f"take out S03 (slot {s0 + 1})"  # slots from 1
    assert sum(m.startswith("move ") for m in rep["moves"]) == fewest
    # out of sample like the main result: the plain exchange is the comparator
    v = res["validation"]
    assert v["comparators"]["balance_only"].startswith("the best plain exchange")
    assert v["n_sets"] == 1 and v["p_beats_balance_only"]["p"] in (0.0, 0.5, 1.0)
    assert res["recommended"] in ("searched", "plain_exchange")
    if res["recommended"] == "searched":  # nominal: better than the plain exchange, P = 1
        assert v["p_beats_balance_only"]["p"] == 1.0 or chosen["moved"] == 0
    assert main([*argv[:-1], "S99", "--output", str(tmp_path / "bad")]) == 2


def _write_lumped(tmp_path, n, limit, max_moves):
    text = (
        lumped_toml(n)
        + f"""
[objective]
kind = "nominal"
[sequence]
balance_limit = {limit!r}
max_moves = {max_moves}
[output]
directory = "out"
"""
    )
    (tmp_path / "c.toml").write_text(text)
    return tmp_path / "c.toml"


@pytest.mark.parametrize("tight", [False, True])
def test_search_finds_the_enumerated_optimum_at_n9(tight):
    """The search alone (never enumerating, default effort) against the brute force at
    N = 9, free and under a tight limit (3 % of the orders feasible), three seeds."""
    n = 9
    blades, _, _ = _blades(n, seed=n)
    u, af = _brute(n, n, (2, 7))
    limit = float(np.quantile(u, 0.03)) if tight else None
    ok = np.ones(len(u), bool) if limit is None else u <= limit
    for seed in range(3):
        res = patopt.sequence(
            _disc(n),
            blades,
            [2, 7],
            objective=objectives.Nominal(),
            balance_limit=limit,
            n_random=0,
            seed=seed,
            exact=False,
        )
        assert res.exact["method"] == "search" and not res.optimal
        found = (res.searched or {"objective": res.objective})["objective"]
        assert found == pytest.approx(af[ok].min(), abs=1e-10)


def _feasible_brute(n, seed, eos, q=0.03):
    """Every order with blade 0 in slot 0 whose |U| (a plain sum over the slots) is within
    its ``q`` quantile over all of them, and their nominal AF (max over the EOs)."""
    _, dev, w = _blades(n, seed)
    perms = np.array([(0, *p) for p in itertools.permutations(range(1, n))], dtype=np.int8)
    u = np.zeros(len(perms), complex)
    for j in range(n):
        u += w[perms[:, j]] * complex(np.cos(2 * np.pi * j / n), np.sin(2 * np.pi * j / n))
    u = np.abs(u)
    limit = float(np.quantile(u, q))
    ok = perms[u <= limit].astype(int)
    af = patopt.forced_response(_disc(n), dev[ok], list(eos)).amplification
    return limit, ok, af.reshape(len(ok), -1).max(axis=1)


def test_n10_tight_is_enumerated_and_the_search_finds_the_optimum():
    """N = 10 under a tight limit (3 % of the 362,880 orders): the default path enumerates
    the feasible orders (best and worst proven); the search alone (never enumerating,
    default effort) finds the same best on two seeds."""
    n, eos = 10, (2, 3)
    blades, _, _ = _blades(n, seed=n)
    limit, ok, af = _feasible_brute(n, n, eos)
    common = dict(objective=objectives.Nominal(), balance_limit=limit, n_random=0)
    res = patopt.sequence(_disc(n), blades, list(eos), worst=True, **common)
    assert res.optimal is True and res.exact["method"] == "enumeration"
    assert res.symmetries == ["rotation"] and res.exact["n_feasible"] == len(ok)
    assert res.exact["best"] == pytest.approx(af.min(), abs=1e-10)
    assert res.worst["objective"] == pytest.approx(af.max(), abs=1e-10)
    for seed in (0, 1):
        r = patopt.sequence(_disc(n), blades, list(eos), seed=seed, exact=False, **common)
        assert r.exact["method"] == "search" and not r.optimal
        assert (r.searched or {"objective": r.objective})["objective"] == pytest.approx(
            af.min(), abs=1e-10
        )


@pytest.mark.parametrize("tight", [False, True])
def test_deep_polish_moves_are_every_3_cycle_and_insertion(tight):
    """The deep polish neighbourhood of an order: every order that differs in exactly 3
    slots (a 3-cycle) and every insertion of one blade 3 or more slots away, within the
    limit; against a brute force over all 7! orders."""
    from patopt.sequencing.search import _deep_moves, _Problem

    n = 7
    blades, dev, w = _blades(n, seed=3)
    z = np.exp(2j * np.pi * np.arange(n) / n)
    perms = np.array(list(itertools.permutations(range(n))))
    u = np.abs((w[perms] * z).sum(axis=1))
    limit = float(np.quantile(u, 0.3)) if tight else None
    sym = frozenset({"rotation"})
    p = _Problem(_disc(n), blades, [2], objectives.Nominal(), None, limit, 0j, 0.0, sym)
    rng = np.random.default_rng(0)
    order = np.array([0, 3, 6, 2, 5, 1, 4])
    got = {tuple(o) for o in _deep_moves(p, order, rng, 10**6)}
    want = set()
    for q in perms:
        if (q != order).sum() == 3:
            want.add(tuple(q))
    for a in range(n):
        for b in range(n):
            if abs(a - b) >= 3:
                rest = [x for i, x in enumerate(order) if i != a]
                want.add(tuple(rest[:b] + [order[a]] + rest[b:]))
    if tight:
        want = {q for q in want if abs((w[list(q)] * z).sum()) <= limit}
    assert got == want and len(want) > 0
    assert len(_deep_moves(p, order, rng, 5)) == min(5, len(want))  # a sample of the room


def _nominal_problem(n, blades, eos, limit):
    """The search's problem of a blade set (nominal AF), and its balance-only order."""
    s = patopt.sequencing.search
    b, e, obj = s._check_inputs(_disc(n), blades, eos, objectives.Nominal(), 1.0, 0)
    p, bal, _ = s._balanced_problem(_disc(n), b, e, obj, None, limit, 0j, 0.0, 0, "g*mm")
    return p, bal


@pytest.mark.parametrize("tight", [False, True])
def test_pruned_enumeration_equals_the_brute_force(monkeypatch, tight):
    """With the plain enumeration's budget taken away, the default path prunes: its best
    is the brute force's (N = 9, EOs 2 and 7: rotation and reflection), proven, with far
    fewer exact evaluations than feasible orders."""
    monkeypatch.setattr(patopt.sequencing.search, "EXACT_PER_BLADE", 1)
    n = 9
    blades, _, _ = _blades(n, seed=n)
    u, af = _brute(n, n, (2, 7))
    limit = float(np.quantile(u, 0.03)) if tight else None
    ok = np.ones(len(u), bool) if limit is None else u <= limit
    res = patopt.sequence(
        _disc(n), blades, [2, 7], objective=objectives.Nominal(), balance_limit=limit,
        n_random=0, seed=2,
    )  # fmt: skip
    assert res.exact["method"] == "pruned enumeration" and res.optimal is True
    assert res.symmetries == ["reflection", "rotation"]
    assert res.exact["n_feasible"] == int(ok.sum()) // 2
    found = (res.searched or {"objective": res.objective})["objective"]
    assert found == pytest.approx(af[ok].min(), abs=1e-10)
    assert res.exact["best"] == pytest.approx(af[ok].min(), abs=1e-10)
    assert res.exact["gap"] == 0.0 and res.exact["worst"] is None
    assert res.exact["n_evaluated"] <= res.exact["n_feasible"] // 4


def test_pruned_enumeration_with_a_fixed_slot_and_disc_unbalance():
    """No symmetry (a fixed slot, the disc's own unbalance): the pruned best equals the
    brute force over the 7! orders of the free blades within a tight limit."""
    from patopt.sequencing.exact import pruned_best

    n = 8
    _, dev, w = _blades(n, seed=23)
    rows = [
        (i + 2, {"serial": f"S{i:02d}", "deviation": repr(float(dev[i])),
                 "moment_weight": repr(float(w[i])), "fixed_slot": "6" if i == 3 else ""})
        for i in range(n)
    ]  # fmt: skip
    blades = blade_set(rows, n)
    disc = 40.0 + 15.0j
    others, slots = [b for b in range(n) if b != 3], [s for s in range(n) if s != 5]
    perms = np.array([np.insert(np.array(q), 5, 3) for q in itertools.permutations(others)])
    assert (perms[:, slots] >= 0).all() and (perms[:, 5] == 3).all()
    z = np.exp(2j * np.pi * np.arange(n) / n)
    u = np.abs((w[perms] * z).sum(axis=1) + disc)
    limit = float(np.quantile(u, 0.05))
    af = patopt.forced_response(_disc(n), dev[perms], [2, 3]).amplification.max(axis=1)
    s = patopt.sequencing.search
    b, e, obj = s._check_inputs(_disc(n), blades, [2, 3], objectives.Nominal(), 1.0, 0)
    p, bal, _ = s._balanced_problem(_disc(n), b, e, obj, None, limit, disc, 0.0, 0, "g*mm")
    assert p.symmetries == frozenset()
    best, best_v, n_feas, n_exact, done = pruned_best(
        p, bal, float(p.f(bal)[0]), np.random.default_rng(0)
    )
    ok = u <= limit
    assert done and n_feas == int(ok.sum())
    assert best_v == pytest.approx(af[ok].min(), abs=1e-10)
    assert abs(p.unbalance(best)) <= limit and best[5] == 3


def test_the_bound_grid_gives_lower_bounds():
    """Every order's bound (all grid frequencies, no early stop) is at most its exact AF,
    and close to it (the grid spans the peaks)."""
    from patopt.sequencing.exact import _perm_table, _scan_block, bound_grid

    n = 9
    blades, dev, _ = _blades(n, seed=5)
    p, _ = _nominal_problem(n, blades, [2, 3], None)
    grid = bound_grid(p, np.random.default_rng(1))
    table = _perm_table(8)[::37]
    nf, orders, lb, _ = _scan_block(
        np.arange(n), 0j, np.arange(1, n), np.arange(1, n), table, np.zeros(n),
        np.ones(n, complex), np.inf, False, grid, np.inf, 0,
    )  # fmt: skip
    assert nf == len(table) == len(orders)
    af = patopt.forced_response(_disc(n), dev[orders], [2, 3]).amplification.max(axis=1)
    assert (lb <= af * (1 + 1e-9)).all()
    assert np.median(lb / af) > 0.98


def test_n12_tight_default_finds_the_enumerated_truth():
    """N = 12 under the tight limit (blade set 10 of the hit-rate bench: 1,290,908 of
    39.9 M orders feasible; its best from the full enumeration committed in
    benchmarks/data/sequence_truth.json): the default path (pruned enumeration) returns
    that best, proven."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    truth = json.loads((root / "benchmarks" / "data" / "sequence_truth.json").read_text())
    t = truth["cases"]["12/10/tight"]
    rng = np.random.default_rng(np.random.SeedSequence([12, 10, 21]))
    dev, w = rng.uniform(-0.03, 0.03, 12), rng.normal(1000.0, 20.0, 12)
    rows = [
        (i + 2, {"serial": f"S{i:02d}", "deviation": repr(float(d)),
                 "moment_weight": repr(float(x))})
        for i, (d, x) in enumerate(zip(dev, w))
    ]  # fmt: skip
    res = patopt.sequence(
        _disc(12), blade_set(rows, 12), [2, 3], objective=objectives.Nominal(),
        balance_limit=t["limit"], n_random=0, seed=4,
    )  # fmt: skip
    assert res.exact["method"] == "pruned enumeration" and res.optimal
    assert res.exact["n_feasible"] == t["n_feasible"]
    assert res.exact["best"] == pytest.approx(t["best"], rel=1e-10)
    assert [int(s[1:]) for s in res.order] == t["best_order"] or res.recommended != "searched"


def test_cli_reports_a_pruned_enumeration(tmp_path, monkeypatch):
    """``patopt sequence`` on a pruned result: sequence.json says how (method, orders
    bounded and evaluated, gap 0) and sequence.md says the best was proven by bounds."""
    monkeypatch.setattr(patopt.sequencing.search, "EXACT_PER_BLADE", 1)
    n = 9
    _, dev, w = _blades(n, seed=7)
    lines = ["serial,deviation,moment_weight"] + [
        f"S{i:02d},{float(dev[i])!r},{float(w[i])!r}" for i in range(n)
    ]
    (tmp_path / "b.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "c.toml").write_text(
        lumped_toml(n, (2, 3)) + '[objective]\nkind = "nominal"\n[sequence]\nseed = 1\n'
        '[output]\ndirectory = "out"\n'
    )  # fmt: skip
    data = run_sequence(tmp_path, "o")
    ex = data["exact"]
    assert data["optimal"] is True and ex["method"] == "pruned enumeration"
    assert ex["n_feasible"] == 40320 and 0 < ex["n_evaluated"] < 40320 and ex["gap"] == 0.0
    md = (tmp_path / "o" / "sequence.md").read_text()
    assert "was bounded" in md and f"the {ex['n_evaluated']} whose bound" in md


def test_a_search_says_which_effort_would_prune(monkeypatch):
    """Where the pruned enumeration applies but exceeds its budget, the search result's
    reason says by how much (the effort that would prove it; N = 9 free: 40,320 orders)."""
    monkeypatch.setattr(patopt.sequencing.search, "EXACT_PER_BLADE", 1)
    monkeypatch.setattr(patopt.sequencing.search, "PRUNED_PER_BLADE", 1000)
    blades, _, _ = _blades(9, seed=9)
    res = patopt.sequence(
        _disc(9), blades, [2, 3], objective=objectives.Nominal(), n_random=0, effort=0.3
    )
    assert res.exact["method"] == "search" and res.exact["gap"] is None
    budget = int(0.3 * 1000 * 9)
    assert f"{40320 / budget:.2g} times what a bound-pruned" in res.exact["reason"]
    assert f"at this effort ({budget})" in res.exact["reason"]


def test_pruned_enumeration_on_a_fan(monkeypatch):
    """The pruned enumeration on the other model family it supports (a FanDisc, lightly
    damped: loss factor 0.003, so a denser bound grid): the brute force's best, N = 8."""
    monkeypatch.setattr(patopt.sequencing.search, "EXACT_PER_BLADE", 1)
    n = 8
    fan = patopt.FanDisc(
        n_blades=n, blade_mass=1.0, disc_mass=0.3, blade_stiffness=1.0,
        disc_stiffness=[0.1 + 0.3 * k for k in range(n // 2 + 1)], loss_factor=0.003,
        mistuning="mass",
    )  # fmt: skip
    rng = np.random.default_rng(3)
    dev, w = rng.uniform(-0.02, 0.02, n), rng.normal(1000, 20, n)
    rows = [
        (i + 2, {"serial": f"S{i:02d}", "deviation": repr(float(d)),
                 "moment_weight": repr(float(x))})
        for i, (d, x) in enumerate(zip(dev, w))
    ]  # fmt: skip
    perms = np.array([(0, *q) for q in itertools.permutations(range(1, n))])
    af = patopt.forced_response(fan, dev[perms], [2, 3]).amplification.max(axis=1)
    res = patopt.sequence(
        fan, blade_set(rows, n), [2, 3], objective=objectives.Nominal(), n_random=0
    )
    assert res.exact["method"] == "pruned enumeration" and res.optimal
    assert res.exact["n_feasible"] == len(perms)
    assert res.exact["best"] == pytest.approx(af.min(), abs=1e-10)


def test_pruned_enumeration_not_planned_for_a_mean_over_the_eos(monkeypatch):
    """The pruned scan's bound is the max over the EOs of each EO's bound: a lower bound
    of the max, not of the mean, so it could prune the optimum of ``aggregate = "mean"``.
    There the default path must not claim a pruned proof; with the plain enumeration's
    budget back it proves the brute force's mean optimum."""
    monkeypatch.setattr(patopt.sequencing.search, "EXACT_PER_BLADE", 1)
    n = 9
    blades, dev, _ = _blades(n, seed=n)
    perms = np.array([(0, *p) for p in itertools.permutations(range(1, n))])
    af = patopt.forced_response(_disc(n), dev[perms], [2, 7]).amplification
    mean = af.reshape(len(perms), -1).mean(axis=1)
    common = dict(objective=objectives.Nominal(aggregate="mean"), n_random=0, seed=2)
    res = patopt.sequence(_disc(n), blades, [2, 7], effort=0.2, **common)
    assert res.exact["method"] == "search" and res.optimal is False
    monkeypatch.setattr(patopt.sequencing.search, "EXACT_PER_BLADE", 12_000)
    res = patopt.sequence(_disc(n), blades, [2, 7], effort=1.0, **common)
    assert res.exact["method"] == "enumeration" and res.optimal is True
    found = (res.searched or {"objective": res.objective})["objective"]
    assert found == pytest.approx(mean.min(), abs=1e-10)
