"""The incremental evaluator of arrangement moves (patopt.sequencing.incremental).

References are independent of the low-rank updates: the model's own dense direct solve
of the assembled system (``model.direct_response``) and the exact engine
(``patopt.forced_response``).
"""

from __future__ import annotations

import numpy as np
import pytest

import patopt
from patopt.config import load_config
from patopt.sequencing.incremental import SwapEvaluator, supports

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
EOS = [3, 6, 13]


def _fan():
    return load_config(ROOT / "configs" / "sequence_example.toml").model


def _untuned():
    # a disc nobody tuned the evaluator on: other N, masses, coupling and damping
    return patopt.LumpedDisc(
        n_blades=17,
        blade_mass=0.7,
        disc_mass=2.3,
        blade_stiffness=1.9,
        disc_stiffness=0.6,
        coupling_stiffness=0.11,
        loss_factor=0.006,
    )


def _random_move(order, rng):
    o = order.copy()
    n = len(o)
    if rng.random() < 0.5:
        a, b = rng.choice(n, 2, replace=False)
        o[[a, b]] = o[[b, a]]
    else:
        a, b = sorted(rng.choice(n, 2, replace=False))
        b = min(b, a + 5)  # a reversal of up to 6 slots: rank <= 6
        o[a : b + 1] = o[a : b + 1][::-1]
    return o


@pytest.mark.parametrize("make,eos", [(_fan, EOS), (_untuned, [2, 5])])
def test_thousand_moves_match_direct_solve_and_engine(make, eos):
    model = make()
    n = model.n_blades
    rng = np.random.default_rng(np.random.SeedSequence([21, n]))
    dev = rng.uniform(-0.03, 0.03, n)
    draws = rng.uniform(-0.005, 0.005, (3, n))  # three draws that follow the blades
    ev = SwapEvaluator(model, eos)
    order = rng.permutation(n)

    def patterns(o):
        return dev[o][None, :] + draws[:, o]

    st = ev.state(patterns(order))
    z0 = st["z"].copy()
    for k in range(1000):
        new = _random_move(order, rng)
        s = np.flatnonzero(new != order)
        if len(s):
            st = ev.update(st, s, patterns(new)[:, s])
        order = new
        if (k + 1) % 250 == 0:
            # the updated inverses at the (fixed) anchors against a fresh dense solve
            x = ev.response(z0, patterns(order))
            assert np.allclose(st["x"], x, rtol=0, atol=1e-10 * np.abs(x).max())
    # the refined peak from the old anchors against the engine, and the bound below it
    exact = patopt.forced_response(model, patterns(order), eos).amplification
    fresh = ev.state(patterns(order))
    af, _ = ev.refine(fresh["z"], patterns(order))
    assert np.allclose(af, exact, rtol=1e-8, atol=0)
    # the model's own dense solve on a fine grid around the refined peak: not above it
    w = np.sqrt(fresh["z"][0, 0, 0]) * (1 + np.linspace(-2e-3, 2e-3, 801))
    grid = np.abs(model.direct_response(patterns(order)[0], eos[0], w)).max() / ev.tuned[0]
    assert grid <= af[0, 0] * (1 + 1e-10)


@pytest.mark.parametrize("make,eos", [(_fan, EOS), (_untuned, [2, 5])])
def test_bounds_never_above_the_exact_response(make, eos):
    model = make()
    n = model.n_blades
    rng = np.random.default_rng(np.random.SeedSequence([7, n]))
    d = rng.uniform(-0.03, 0.03, (2, n))
    ev = SwapEvaluator(model, eos)
    st = ev.state(d)
    pairs = np.array([(a, b) for a in range(n) for b in range(a + 1, n)])[::3]
    new = d[:, pairs].transpose(1, 0, 2)[:, :, ::-1]  # the swapped values
    lb = ev.bounds(st, pairs, new)
    moved = np.repeat(d[None], len(pairs), axis=0)
    for c, (a, b) in enumerate(pairs):
        moved[c][:, [a, b]] = moved[c][:, [b, a]]
    exact = patopt.forced_response(model, moved.reshape(-1, n), eos).amplification
    exact = exact.reshape(len(pairs), 2, len(eos))
    assert np.all(lb <= exact * (1 + 1e-8))  # the engine's own peak accuracy
    assert np.median(lb / exact) > 0.95  # and close: a useful bound


@pytest.mark.parametrize("make,eos,tol", [(_fan, EOS, 0.2), (_untuned, [2, 5], 0.05)])
def test_estimates_against_the_engine(make, eos, tol):
    """The second-order estimates of swapped patterns: never below the anchor bound,
    and close to the engine (most to 1e-6; the fan's closely spaced modes let a peak
    leave its anchor's resonance more often, hence its looser tail)."""
    model = make()
    n = model.n_blades
    rng = np.random.default_rng(np.random.SeedSequence([9, n]))
    d = rng.uniform(-0.03, 0.03, n)[None, :] + rng.uniform(-0.005, 0.005, (4, n))
    ev = SwapEvaluator(model, eos)
    st = ev.state(d)
    pairs = np.array([(a, b) for a in range(n) for b in range(a + 1, n)])[::2]
    new = d[:, pairs].transpose(1, 0, 2)[:, :, ::-1]
    est = ev.estimate(st, pairs, new)
    lb = ev.bounds(st, pairs, new)
    moved = np.repeat(d[None], len(pairs), axis=0)
    for c, (a, b) in enumerate(pairs):
        moved[c][:, [a, b]] = moved[c][:, [b, a]]
    exact = patopt.forced_response(model, moved.reshape(-1, n), eos).amplification
    exact = exact.reshape(est.shape)
    assert np.all(est >= lb * (1 - 1e-12))
    err = np.abs(est / exact - 1)
    assert np.median(err) < 1e-5 and np.percentile(err, 75) < tol
    # a rank-3 move (a reversal of three slots) through the general branch
    slots = np.array([[2, 3, 4]])
    rev = d[:, [4, 3, 2]][None]
    moved3 = d.copy()
    moved3[:, [2, 3, 4]] = d[:, [4, 3, 2]]
    ex3 = patopt.forced_response(model, moved3, eos).amplification
    assert np.all(ev.estimate(st, slots, rev)[0] >= ev.bounds(st, slots, rev)[0] * (1 - 1e-12))
    assert np.median(np.abs(ev.estimate(st, slots, rev)[0] / ex3 - 1)) < tol


def test_search_on_estimates_reports_engine_values(monkeypatch):
    """With the estimates driving the annealing (switched on and trusted by force), every figure
    of the result is the engine's own value of the reported order."""
    import objectives
    from patopt.sequencing import blade_set
    from patopt.sequencing import search as s

    monkeypatch.setattr(s, "USE_ESTIMATES", True)
    monkeypatch.setattr(s, "TRUST_TOL", np.inf)
    monkeypatch.setattr(s, "ESTIMATE_MIN_BLADES", 0)
    model = _untuned()
    n = model.n_blades
    rng = np.random.default_rng(np.random.SeedSequence([12, n]))
    dev, w = rng.uniform(-0.03, 0.03, n), rng.normal(1000.0, 20.0, n)
    rows = [
        (
            i + 2,
            {"serial": f"S{i:02d}", "deviation": repr(float(x)), "moment_weight": repr(float(y))},
        )
        for i, (x, y) in enumerate(zip(dev, w))
    ]
    blades = blade_set(rows, n)
    obj = objectives.Perturbed(n=4, range=0.005, seed=3, statistic="mean")
    res = patopt.sequence(
        model, blades, [2, 5], objective=obj, effort=0.3, n_random=10, exact=False, seed=1
    )
    assert res.exact["estimates"] > 0 and res.exact["estimate_error"] is not None
    fig = res.searched or {"order": res.order, "objective": res.objective}
    o = np.array([blades.serials.index(x) for x in fig["order"]])
    delta = obj.draws(n)
    af = patopt.forced_response(model, dev[o][None, :] + delta[:, o], [2, 5]).amplification
    assert fig["objective"] == pytest.approx(af.mean(axis=0).max(), rel=1e-9)  # max EO of mean
    bal = res.baselines["balance_only"]
    assert fig["objective"] <= bal["objective"] + 1e-12


def test_unsupported_models_are_named():
    fam = patopt.LumpedDisc(
        n_blades=8,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=0.05,
        loss_factor=0.01,
        mistuning="stiffness",
    )
    assert not supports(fam)
    with pytest.raises(ValueError, match="mass mistuning"):
        SwapEvaluator(fam, [1])


def test_balanced_moves_are_single_swaps_within_the_limit():
    """The annealing's proposals: each one swap of two movable slots of the current
    order, within the limit by a plain sum over the slots (not the closed form)."""
    import objectives
    from patopt.sequencing import blade_set
    from patopt.sequencing import search as s

    n = 14
    rng = np.random.default_rng(np.random.SeedSequence([3, n]))
    dev, w = rng.uniform(-0.03, 0.03, n), rng.normal(1000.0, 20.0, n)
    rows = [
        (
            i + 2,
            {"serial": f"S{i:02d}", "deviation": repr(float(a)), "moment_weight": repr(float(b))},
        )
        for i, (a, b) in enumerate(zip(dev, w))
    ]
    blades = blade_set(rows, n)
    model = patopt.LumpedDisc(
        n_blades=n, blade_mass=1.0, disc_mass=1.0, blade_stiffness=1.0, disc_stiffness=1.0,
        coupling_stiffness=0.05, loss_factor=0.01,
    )  # fmt: skip
    p, bal, _ = s._balanced_problem(
        model, blades, [2], objectives.Nominal(), None, 15.0, 0j, 0.0, 0, "g*mm"
    )
    z = np.exp(2j * np.pi * np.arange(n) / n)
    for _ in range(20):
        moves = s._balanced_moves(p, bal, rng, 16, False)
        assert len(moves) == 16
        for o in moves:
            assert sorted(o) == list(range(n)) and np.count_nonzero(o != bal) == 2
            assert abs(np.sum(w[o] * z)) <= 15.0 + 1e-9
        bal = moves[0]


@pytest.mark.parametrize("make,eos", [(_fan, EOS), (_untuned, [2, 5])])
def test_compiled_swap_bounds_equal_the_woodbury_responses(make, eos):
    """The compiled rank-2 bounds (``_swap_peaks``) against ``max |x'|`` of the moved
    responses of :meth:`SwapEvaluator._moved` (numpy, the general-rank path), with a
    padded (repeated-slot) candidate that moves nothing."""
    model = make()
    n = model.n_blades
    rng = np.random.default_rng(np.random.SeedSequence([8, n]))
    d = rng.uniform(-0.03, 0.03, (3, n))
    ev = SwapEvaluator(model, eos)
    st = ev.state(d)
    pairs = np.array([(a, b) for a in range(n) for b in range(a + 1, n)])[::2]
    pairs = np.vstack([pairs, [[4, 4]]])
    new = d[:, pairs].transpose(1, 0, 2)[:, :, ::-1]
    lb = ev.bounds(st, pairs, new)
    ref = np.abs(ev._moved(st, pairs, new)).max(axis=(-1, -2)) / ev.tuned[None, None, :]
    assert np.allclose(lb, ref, rtol=1e-13, atol=0)
    assert np.allclose(lb[-1], st["af"], rtol=1e-8)  # nothing moved: the engine's AF
