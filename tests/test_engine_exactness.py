"""The AF-only engine path at the sequencing's batch shapes (issue 21, item 5).

Against an independent reference (the complex eigen-decomposition of the full damped
mistuned system by ``scipy.linalg.eig``, with its left vectors, and a grid + bounded
refinement of the peak: neither the engine's real ``eigh`` nor its seeds or Newton), on
two models nobody tuned the engine on; and bit for bit against :func:`forced_response`
on 3,000 patterns over three models, whatever the batch size, order, chunking and
thread split (the search scores 20-40 patterns per call, validation 512).
"""

import numpy as np
import pytest
import scipy.linalg
from conftest import ROOT, lumped
from scipy.optimize import minimize_scalar

import patopt
from patopt.config import load_config
from patopt.engine import response
from patopt.engine.response import amplification, forced_response
from patopt.models.fan import disc_stiffness_curve


def _fan20_stiffness():
    """A fan with a disc curve of its own (not fan26's) and stiffness mistuning."""
    kd = disc_stiffness_curve(20, 9.0, 55.0, 2.2, 3.0)
    return patopt.FanDisc(
        n_blades=20, blade_mass=1.0, disc_mass=0.5, blade_stiffness=1.0,
        disc_stiffness=kd, loss_factor=0.004, mistuning="stiffness",
    )  # fmt: skip


def _pole_residue(model, d, eo):
    """|x| at the blades by scipy.linalg.eig of K(1 + i eta), M (a mistuned pattern).

    ``x(z) = sum_k r_k (l_k^H f) / ((z_k - z) l_k^H M r_k)`` with the right and left
    eigenvectors of the complex generalised problem (distinct eigenvalues: a tuned
    disc's double modes need :func:`_direct` instead). Force and response on sector
    DOF 0 (the blade) of every sector.
    """
    k, m = (a[0] for a in model.matrices(np.atleast_2d(d)))
    n_dof, nb = len(k), model.n_blades
    blade = np.arange(nb) * (n_dof // nb)
    f = np.zeros(n_dof, complex)
    f[blade] = np.exp(2j * np.pi * eo * np.arange(nb) / nb)
    z, vl, vr = scipy.linalg.eig(k * (1 + 1j * model.loss_factor), m, left=True, right=True)
    norm = np.einsum("ik,ij,jk->k", vl.conj(), m, vr)
    coef = vr[blade] * ((vl.conj().T @ f) / norm)[None, :]  # (N, n)

    def amp(w, rows=slice(None)):
        h = 1.0 / (z[None, :] - np.atleast_1d(w)[:, None] ** 2)  # (F, n)
        return np.abs(h @ coef[rows].T)  # (F, rows)

    return amp


def _direct(model, d, eo):
    """|x| at the blades by the model's dense dynamic-stiffness solve (any pattern)."""

    def amp(w, rows=slice(None)):
        return np.abs(model.direct_response(d, eo, np.atleast_1d(w)))[:, rows]

    return amp


def _reference_af(amp, band_w):
    """Largest |x| over ``band_w``: a 4,001-point grid in w, then a bounded scalar search
    around the five best grid maxima of the three best blades."""
    grid = np.linspace(band_w[0], band_w[1], 4001)
    a = amp(grid)
    best = a.max()
    for r in np.argsort(-a.max(axis=0))[:3]:
        col = a[:, r]
        peaks = np.flatnonzero((col[1:-1] >= col[:-2]) & (col[1:-1] >= col[2:])) + 1
        for i in peaks[np.argsort(-col[peaks])][:5]:
            res = minimize_scalar(
                lambda w, r=r: -amp(w, [r])[0, 0],
                bounds=(grid[i - 1], grid[i + 1]),
                method="bounded",
                options={"xatol": 1e-13},
            )
            best = max(best, -res.fun)
    return best


@pytest.mark.parametrize(
    "make, eos, spread",
    [
        (lambda: lumped(13, kc=0.06, eta=0.005), [2, 5], 0.03),
        (_fan20_stiffness, [3, 7], 0.02),
    ],
    ids=["lumped13", "fan20_stiffness"],
)
def test_amplification_matches_an_independent_complex_eigen_solve(make, eos, spread):
    model = make()
    rng = np.random.default_rng(np.random.SeedSequence([21, 5, model.n_blades]))
    d = rng.uniform(-spread, spread, (3, model.n_blades))
    fast = amplification(model, d, eos)
    full = forced_response(model, d, eos)
    tuned_band = forced_response(model, np.zeros(model.n_blades), eos).band
    for j, eo in enumerate(eos):
        tuned = _reference_af(_direct(model, np.zeros(model.n_blades), eo), tuned_band)
        for i in range(len(d)):
            ref = _reference_af(_pole_residue(model, d[i], eo), full.band[i]) / tuned
            assert abs(fast[i, j] - ref) <= 1e-10 * ref, (i, eo, fast[i, j], ref)


def _search_like(n, orders, rng):
    """``orders`` arrangements of +-2 % blades under 20 draws of +-0.5 % each (B, n)."""
    base = rng.uniform(-0.02, 0.02, (orders, 1, n))
    return (base + rng.uniform(-0.005, 0.005, (orders, 20, n))).reshape(-1, n)


CASES = {
    "fan26": (lambda: load_config(ROOT / "configs" / "sequence_example.toml").model, [3, 6, 13]),
    "lumped32": (lambda: lumped(32, kc=0.03, eta=0.003), [0, 5, 16]),  # real forces at 0, N/2
    "fan20_stiffness": (_fan20_stiffness, [3, 7]),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bit_for_bit_whatever_the_batching(name, monkeypatch):
    """1,000 patterns per model (50 orders x 20 draws): the AF equals forced_response's
    bit for bit; and on 400 of them each pattern's AF is the same alone, in batches of 7
    (serial), of 40 (the search's, split over two threads), shuffled, and across chunk
    boundaries."""
    make, eos = CASES[name]
    model = make()
    rng = np.random.default_rng(np.random.SeedSequence([21, 5, len(name)]))
    d = _search_like(model.n_blades, 50, rng)
    whole = amplification(model, d, eos)
    assert np.array_equal(whole, forced_response(model, d, eos).amplification)
    d, whole = d[:400], whole[:400]
    for size in (7, 40):
        parts = [amplification(model, d[i : i + size], eos) for i in range(0, len(d), size)]
        assert np.array_equal(np.concatenate(parts), whole), size
    perm = rng.permutation(len(d))
    assert np.array_equal(amplification(model, d[perm], eos), whole[perm])
    assert np.array_equal(amplification(model, d[0], eos), whole[0])
    monkeypatch.setattr(response, "CHUNK", 96)
    assert np.array_equal(amplification(model, d, eos), whole)
