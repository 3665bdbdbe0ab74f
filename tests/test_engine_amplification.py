"""The AF-only engine path (``patopt.engine.response.amplification``) against the full
engine (bit for bit) and a dense direct solve (independent), and the sequencing result
before and after the scoring path moved to it."""

import numpy as np
import pytest
from conftest import ROOT, family, lumped, three_dof_sector
from scipy.optimize import minimize_scalar

import objectives
import patopt
from patopt.config import load_config
from patopt.engine import response
from patopt.engine.response import amplification, forced_response
from patopt.sequencing import blade_set, read_blades
from patopt.sequencing import search as search_mod
from patopt.sequencing import validation as validation_mod


def _fan():
    return load_config(ROOT / "configs" / "sequence_example.toml").model


CASES = {
    # name: (model, deviation spread, engine orders, band)
    "fan26": (_fan, 0.03, [3, 6, 13], None),
    "lumped17": (lambda: lumped(17, kc=0.07, eta=0.004), 0.04, [2, 5, 8], None),
    "three_dof": (lambda: three_dof_sector(9), 0.05, [1, 3], None),
    "family": (lambda: family(14), 0.02, [3, 4], None),
    "lumped_band": (lambda: lumped(11, kc=0.05), 0.03, [3], (0.6, 0.67)),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_amplification_is_the_engines_bit_for_bit(name):
    make, spread, eos, band = CASES[name]
    model = make()
    rng = np.random.default_rng(len(name) * 7919)
    d = rng.uniform(-spread, spread, (700, model.n_blades))
    full = forced_response(model, d, eos, band=band).amplification
    fast = amplification(model, d, eos, band=band)
    assert fast.shape == full.shape
    assert np.array_equal(fast, full)
    # one pattern and one EO drop their axes like ForcedResponse
    one = amplification(model, d[0], eos[0], band=band)
    assert np.ndim(one) == 0
    assert one == forced_response(model, d[0], eos[0], band=band).amplification


def test_rows_refined_are_a_minority():
    """The saving is real: most rows are not refined on the fan (about a third kept)."""
    model = _fan()
    d = np.random.default_rng(3).uniform(-0.03, 0.03, (200, 26))
    eos = np.array([3, 6, 13])
    with response._single_threaded_blas():  # threaded BLAS is slow on these sizes
        ms = model.modal_system(d, eos)
        _, _, pts = response._band_and_seeds(ms, None)
        best = response.kernels.row_best(response._sampled_response(ms, pts, None))
    best = best.reshape(200, -1, 3)
    kept = best >= np.float32(1 - response.ROW_MARGIN) * best.max(axis=1)[:, None, :]
    assert 0.05 < kept.mean() < 0.6


def _dense_af(model, d, eo, band_w, tuned):
    """Max over blades and band of the dense direct solve, refined by bounded Brent."""
    grid = np.linspace(band_w[0], band_w[1], 3001)
    amp = np.abs(model.direct_response(d, eo, grid))  # (F, N)
    best = 0.0
    for r in np.argsort(-amp.max(axis=0))[:3]:
        k = int(amp[:, r].argmax())
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        res = minimize_scalar(
            lambda w, r=r: -abs(model.direct_response(d, eo, [w])[0, r]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-12},
        )
        best = max(best, -res.fun, amp[k, r])
    return best / tuned


def test_amplification_matches_a_dense_direct_solve():
    """An untuned lumped disc (13 blades, coupling 0.06, eta 0.005), 2 EOs: the AF
    against the dense dynamic-stiffness solve of the full mistuned system."""
    model = lumped(13, kc=0.06, eta=0.005)
    rng = np.random.default_rng(2027)
    d = rng.uniform(-0.03, 0.03, (4, 13))
    for eo in (2, 5):
        ref_full = forced_response(model, d, eo)
        fast = amplification(model, d, eo)
        zero = np.zeros(13)
        tuned = _dense_af(model, zero, eo, ref_full.band[0], 1.0)
        for i in range(len(d)):
            dense = _dense_af(model, d[i], eo, ref_full.band[i], tuned)
            assert abs(fast[i] - dense) <= 1e-9 * dense


def _lumped_blades(n=15):
    rng = np.random.default_rng(77)
    dev, w = rng.uniform(-0.03, 0.03, n), rng.normal(1000.0, 20.0, n)
    rows = [
        (i + 2, {"serial": f"L{i:02d}", "deviation": repr(float(dev[i])),
                 "moment_weight": repr(float(w[i]))})
        for i in range(n)
    ]  # fmt: skip
    return blade_set(rows, n)


def _run_lumped():
    obj = objectives.Perturbed(n=5, range=0.005, seed=9, statistic="mean")
    return patopt.sequence(
        lumped(15, kc=0.03), _lumped_blades(), [2, 5], objective=obj, balance_limit=40.0,
        seed=4, effort=0.1, n_random=30, exact=False,
    )  # fmt: skip


def _run_fan():
    cfg = load_config(ROOT / "configs" / "sequence_example.toml")
    blades = read_blades(ROOT / "configs" / "sequence_blades.csv", 26)
    obj = objectives.Perturbed(n=4, range=0.005, seed=2026, statistic="mean")
    return patopt.sequence(
        cfg.model, blades, [3, 6, 13], objective=obj, balance_limit=50.0, seed=2026,
        effort=0.05, n_random=20,
    )  # fmt: skip


#: Computed by MAIN's code (commit 9b70dc7, before the AF-only scoring path) with
#: /tmp/seqspeed_main/before.py: the same calls as _run_lumped and _run_fan. If the
#: search strategy changes (its trajectory, not its scoring), re-record them from the
#: code before and after; the same-process check below does not depend on them.
MAIN_LUMPED = (
    ["L00", "L03", "L12", "L07", "L02", "L04", "L05", "L10", "L01", "L08", "L13", "L11",
     "L06", "L14", "L09"],
    0.9644206171877651, 1.340532712387013, 0.991470486775261,
)  # fmt: skip
MAIN_FAN_OBJECTIVE = (1.3911837399513347, 1.5057013898952403, 1.3584347815391538)


def _figures(res):
    return (res.objective, res.baselines["random"]["p50"], res.validation["recommended"]["mean"])


def test_sequence_unchanged_by_the_scoring_path(monkeypatch):
    """The lumped case and the shipped fan's blades (4 draws, effort 0.05): the same
    recommendation and figures as main's code, and as the full engine in this process."""
    lump, fan = _run_lumped(), _run_fan()
    assert lump.order == MAIN_LUMPED[0]
    assert _figures(lump) == MAIN_LUMPED[1:]
    assert _figures(fan) == MAIN_FAN_OBJECTIVE

    def old(model, d, eos, band=None):
        return forced_response(model, d, eos, band=band).amplification

    monkeypatch.setattr(search_mod, "amplification", old)
    monkeypatch.setattr(validation_mod, "amplification", old)
    again = _run_lumped()
    assert again.order == lump.order and _figures(again) == _figures(lump)
