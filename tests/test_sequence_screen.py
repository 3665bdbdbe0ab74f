"""The reduced evaluator that screens the sequencing search (patopt.sequencing.screen).

References are independent of the reduced solve: the exact engine
(:func:`patopt.engine.response.amplification`, one full eigen-solve per pattern) on the
same patterns, and the objective recomputed here from the engine's AF of every draw.
None of these discs or blade sets was used to build or tune the evaluator.
"""

from __future__ import annotations

import numpy as np
import pytest

import objectives
import patopt
from patopt.config import load_config
from patopt.engine.response import amplification
from patopt.sequencing import search
from patopt.sequencing.blades import blade_set
from patopt.sequencing.screen import ReducedEvaluator, ScreenedObjective

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent


def _untuned(n=17, mistuning="mass"):
    # other N, masses, coupling and damping than the discs the evaluator was built on
    return patopt.LumpedDisc(
        n_blades=n, blade_mass=0.7, disc_mass=2.3, blade_stiffness=1.9, disc_stiffness=0.6,
        coupling_stiffness=0.11, loss_factor=0.006, mistuning=mistuning,
    )  # fmt: skip


def _patterns(n, rng, k=6, p=20, spread=0.03):
    nom = rng.uniform(-spread, spread, (k, n))
    return nom, nom[:, None, :] + rng.uniform(-0.005, 0.005, (1, p, n))


@pytest.mark.parametrize(
    "make,eos,tol",
    [
        (lambda: load_config(ROOT / "configs" / "sequence_example.toml").model, [3, 6, 13], 1e-5),
        (_untuned, [2, 5], 1e-3),
    ],
)
def test_reduced_af_matches_the_exact_engine(make, eos, tol):
    """Within the stated tolerance (AF, absolute) on every pattern and EO; the fan's
    measured worst is 1e-7, the lumped discs' 3e-4 (docs/guides/sequencing.md)."""
    model = make()
    n = model.n_blades
    rng = np.random.default_rng(np.random.SeedSequence([4242, n]))
    nom, pats = _patterns(n, rng)
    red = ReducedEvaluator(model, eos).amplification(nom, pats)
    ex = amplification(model, pats.reshape(-1, n), eos).reshape(red.shape)
    assert np.abs(red - ex).max() <= tol
    # the tuned-reference variant (family-mode reduction) is the coarser one
    tun = ReducedEvaluator(model, eos, reference="tuned").amplification(nom, pats)
    assert np.abs(tun - ex).max() <= 20 * tol


def _blades(n, rng):
    rows = [
        (
            i + 2,
            {"serial": f"S{i:02d}", "deviation": repr(float(d)), "moment_weight": repr(float(w))},
        )
        for i, (d, w) in enumerate(zip(rng.uniform(-0.03, 0.03, n), rng.normal(1e3, 20.0, n)))
    ]
    return blade_set(rows, n)


def _exact_objective(model, dev, order, obj, eos):
    """Mean over the objective's draws of the engine's AF, max over EOs (recomputed)."""
    n = len(dev)
    delta = obj.draws(n)  # draw k's error of blade b follows blade b
    pats = dev[order][None, :] + delta[:, order]
    af = patopt.forced_response(model, pats, eos).amplification.reshape(len(delta), -1)
    return float(af.mean(axis=0).max())


def test_search_with_the_screen_returns_the_exact_engines_values():
    model = _untuned(16)
    rng = np.random.default_rng(np.random.SeedSequence([77, 16]))
    blades = _blades(16, rng)
    obj = objectives.Perturbed(n=6, range=0.005, seed=5, statistic="mean")
    res = patopt.sequence(
        model, blades, [2, 5], objective=obj, seed=5, effort=0.3, n_random=0, exact=False,
        worst=True,
    )  # fmt: skip
    assert res.exact["reduced"] > 0  # the screen engaged
    pos = {s: i for i, s in enumerate(blades.serials)}
    for fig in (res.searched or {"order": res.order, "objective": res.objective}, res.worst):
        order = np.array([pos[s] for s in fig["order"]])
        want = _exact_objective(model, blades.deviations, order, obj, [2, 5])
        assert fig["objective"] == pytest.approx(want, rel=1e-12, abs=0)


def test_screen_values_never_enter_the_exact_cache():
    model = _untuned(12)
    rng = np.random.default_rng(3)
    dev = rng.uniform(-0.03, 0.03, 12)
    obj = objectives.Perturbed(n=4, range=0.005, seed=1, statistic="mean")
    f = search.ArrangementObjective(model, dev, [2, 5], obj, symmetries={"rotation"})
    s = ScreenedObjective(f, search.canonical)
    orders = np.array([rng.permutation(12) for _ in range(5)])
    red = s(orders)
    assert not f.cache and s.n_pending == 5 and f.n_evaluations == 0
    exact = s.confirm(orders[:2])
    assert s.n_pending == 3 and f.n_evaluations == 2
    want = [_exact_objective(model, dev, o, obj, [2, 5]) for o in orders[:2]]
    assert exact == pytest.approx(want, rel=1e-12, abs=0)
    assert s(orders[:2]) == pytest.approx(want, rel=1e-12, abs=0)  # the exact value now
    assert red[:2] == pytest.approx(want, abs=1e-3)


def test_screen_is_off_where_the_model_does_not_allow_it():
    rng = np.random.default_rng(8)
    blades = _blades(16, rng)
    pert = objectives.Perturbed(n=4, range=0.005, seed=1, statistic="mean")

    def problem(model, obj, band=None):
        b, eos, obj = search._check_inputs(model, blades, [2, 3], obj, 1.0, 0)
        sym = search.exploited_symmetries(model, eos)
        return search._Problem(model, b, eos, obj, band, None, 0j, 0.0, sym)

    assert problem(_untuned(16), pert).screen is not None
    assert problem(_untuned(16, "stiffness"), pert).screen is None  # stiffness mistuning
    assert problem(_untuned(16), objectives.Nominal()).screen is None  # no draws to share
    assert problem(_untuned(16), pert, band=(0.3, 2.0)).screen is None  # an explicit band
    small = _blades(9, rng)  # below SCREEN_MIN_BLADES: the screen saves nothing there
    b9, eos9, obj9 = search._check_inputs(_untuned(9), small, [2, 3], pert, 1.0, 0)
    p9 = search._Problem(_untuned(9), b9, eos9, obj9, None, None, 0j, 0.0, frozenset())
    assert p9.screen is None
    with pytest.raises(ValueError, match="mass mistuning"):
        ReducedEvaluator(_untuned(16, "stiffness"), [2])
    res = patopt.sequence(
        _untuned(16, "stiffness"), blades, [2, 3], objective=pert, seed=0, effort=0.1,
        n_random=0, exact=False,
    )  # fmt: skip
    assert res.exact["reduced"] == 0


def test_the_searchs_own_values_and_exact_cache_are_the_engines():
    """What the search itself returns and caches as exact (not only the figures, which
    are recomputed), against the objective recomputed here."""
    model = _untuned(16)
    rng = np.random.default_rng(np.random.SeedSequence([91, 16]))
    blades = _blades(16, rng)
    obj = objectives.Perturbed(n=5, range=0.005, seed=2, statistic="mean")
    b, eos, obj = search._check_inputs(model, blades, [2, 5], obj, 1.0, 2)
    p = search._Problem(model, b, eos, obj, None, None, 0j, 0.0, frozenset())
    start = p.random_order(np.random.default_rng(0))
    ch = search._anneal(p, [start] * 2, 150, np.random.default_rng(1), 1.0, None, search._noop)
    for o, v in zip(ch.cur + [ch.best], ch.cur_v + [ch.best_v]):  # the chains' own values
        assert v == pytest.approx(_exact_objective(model, b.deviations, o, obj, eos), rel=1e-12)
    best, best_v, _ = search._search_rounds(
        p, [start], 0.2, 2, search._STREAM_BEST, 1.0, search._noop, None, "best"
    )
    assert p.screen.n_reduced > p.f.n_evaluations > 0  # screened, then confirmed
    assert best_v == pytest.approx(_exact_objective(model, b.deviations, best, obj, eos), rel=1e-12)
    for key in list(p.f.cache)[:: max(1, len(p.f.cache) // 5)]:
        order = np.frombuffer(key, dtype=best.dtype)
        want = _exact_objective(model, b.deviations, order, obj, eos)
        assert p.f.cache[key] == pytest.approx(want, rel=1e-12, abs=0)
