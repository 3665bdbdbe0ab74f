"""The sparse exact reference at scale (issue 22, item 5): the window-of-modes reference
against the former golden-section one and the dense exact path, mesh convergence on the
refined beam (the 5,009-DOF discrepancy: an ill-conditioned disc, now refused), and CMM
against it on a 5,000-DOF sector."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.linalg
import threadpoolctl
from test_fe_sparse import MES

import patopt
from patopt import testing
from patopt.models.sparse_sector import SparseSector
from patopt.testing import disc_order, sparse_disc, sparse_reference

KEYS = ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs")


def _cmm(kind="mass", n_blades=8, **over):
    s = MES.example_sector(sparse=True, n_blades=n_blades, **over)
    return patopt.CMMModel(
        sector_stiffness=s["stiffness"],
        sector_mass=s["mass"],
        n_blades=n_blades,
        loss_factor=0.003,
        mistuning=kind,
        blade_mass_matrix=s["blade_mass"],
        blade_stiffness_matrix=s["blade_stiffness"],
        **{k: s[k] for k in KEYS},
    )


@pytest.mark.parametrize("kind", ["mass", "stiffness"])
def test_modes_reference_equals_the_golden_reference_and_the_dense_path(kind):
    """The closed form (disc modes + series from one LU) against a fresh sparse LU per
    frequency with golden sections, and the dense exact CyclicModel, on a small sector."""
    cmm = _cmm(kind, blade_elements=3)
    s = MES.example_sector(n_blades=8, blade_elements=3)
    exact = patopt.CyclicModel.from_sector(
        s["stiffness"],
        s["mass"],
        n_blades=8,
        loss_factor=0.003,
        mistuning=kind,
        blade_mass_matrix=s["blade_mass"],
        blade_stiffness_matrix=s["blade_stiffness"],
        **{k: s[k] for k in KEYS},
    )
    d = np.random.default_rng(np.random.SeedSequence(9)).uniform(-0.05, 0.05, 8)
    for eo in (1, 3):
        new = sparse_reference(cmm, d, eo, details=True)
        old = sparse_reference(cmm, d, eo, method="golden")
        assert abs(new["amplification"] / old - 1) < 1e-8, (eo, new["amplification"], old)
        assert new["confirm_error"] < 1e-9
        dense = patopt.forced_response(exact, d, eo)
        np.testing.assert_allclose(new["amplification"], dense.amplification, rtol=1e-7)
        np.testing.assert_allclose(new["blade_peaks"], np.ravel(dense.blade_peaks), rtol=1e-7)
    band = (0.9 * cmm.tuned_family_frequencies().min(), 1.1 * cmm.tuned_family_frequencies().max())
    a = sparse_reference(cmm, d, 2, band=band)
    b = patopt.forced_response(exact, d, 2, band=band).amplification
    assert abs(a / b - 1) < 1e-7
    with pytest.raises(ValueError, match="method must be"):
        sparse_reference(cmm, d, 2, method="lu")


def _scaled_shifted(model, d, eta=0.0):
    """The equilibrated ``K (1 + i eta) - sigma M`` of the whole mistuned disc, sigma in
    the middle of the family-0 range (indefinite: the shift lies among the modes)."""
    k, m, _ = sparse_disc(model, d)
    scale = testing._equilibration(k)
    f0 = np.asarray(model.tuned_family_frequencies()).ravel()
    sigma = (0.5 * (f0.min() + f0.max())) ** 2
    return testing._scaled(k, scale) * (1 + 1j * eta if eta else 1) - sigma * testing._scaled(
        m, scale
    )


def test_disc_order_factors_the_disc_like_a_dense_solve():
    """The sector-by-sector order (interiors, then the cyclic faces; no pivoting) is a
    permutation with every low face last, and its LU solves the indefinite, real and
    complex disc as numpy's dense solve does, on the beam sector and on a 3-D mesh
    sector (Cartesian faces, 72 face DOFs); with fewer factor entries than COLAMD on a
    grillage blade."""
    beam = _cmm(n_blades=8, blade_elements=20, blade_strips=3)
    models = [beam]
    if importlib.util.find_spec("skfem") and importlib.util.find_spec("meshio"):
        models.append(testing.plate_sector(12, 4, 1, families=[0]))
    for model in models:
        sector = model._ops["sector"]
        n, nb = sector.n_dofs, model.n_blades
        order = disc_order(sector)
        assert np.array_equal(np.sort(order), np.arange(n * nb))
        n_low = nb * len(sector.low_dofs)
        assert np.array_equal(
            np.sort(order[-n_low:] % n), np.sort(np.tile(sector._cache["pos"], nb))
        )
        d = np.random.default_rng(np.random.SeedSequence(4)).uniform(-0.05, 0.05, nb)
        b = np.random.default_rng(np.random.SeedSequence(5)).standard_normal((n * nb, 2))
        for eta in (0.0, 0.003):
            a = _scaled_shifted(model, d, eta)
            lu = testing._LU(a, order)
            assert lu.order is not None  # the ordered factor passed its probe
            x = lu.solve(b.astype(a.dtype))
            with threadpoolctl.threadpool_limits(1, "blas"):  # (a loaded machine)
                exact = np.linalg.solve(a.toarray(), b)
            assert np.abs(x - exact).max() <= 1e-8 * np.abs(exact).max()
    a = scipy.sparse.csc_array(_scaled_shifted(beam, np.zeros(8)))
    ordered = testing._LU(a, disc_order(beam._ops["sector"])).lu
    colamd = scipy.sparse.linalg.splu(a, permc_spec="COLAMD")
    assert ordered.L.nnz + ordered.U.nnz < colamd.L.nnz + colamd.U.nnz


def test_disc_lu_falls_back_to_pivoting_on_a_tiny_diagonal():
    """A symmetric matrix whose first diagonal entry in the given order is tiny: the
    diagonal-pivot factor takes it (growth 1e13) and fails its probe; the COLAMD factor
    with partial pivoting then solves the system as numpy's dense solve does."""
    rng = np.random.default_rng(np.random.SeedSequence(6))
    a = rng.standard_normal((30, 30))
    a = a + a.T + 10 * np.eye(30)
    a[0, 0] = 1e-13
    lu = testing._LU(scipy.sparse.csc_array(a), np.arange(30))
    assert lu.order is None
    b = rng.standard_normal(30)
    np.testing.assert_allclose(lu.solve(b), np.linalg.solve(a, b), rtol=1e-10, atol=1e-12)
    ordered = scipy.sparse.linalg.splu(scipy.sparse.csc_array(a), **testing.DISC_LU)
    assert testing._backward_error(scipy.sparse.csc_array(a), ordered) > testing.LU_BACKWARD_ERROR


@pytest.fixture(scope="module")
def beams():
    """The beam blade at 7 and 600 elements (23 and 1,209 DOFs), 12 sectors."""
    return {ne: _cmm(n_blades=12, blade_elements=ne) for ne in (7, 600)}


def test_refined_beam_reference_is_mesh_converged(beams):
    """The reference on the 600-element blade gives the 7-element blade's AF (the
    physics converged long before): at 1,209 DOFs the disc is still well enough
    conditioned for double precision once equilibrated."""
    d = np.random.default_rng(np.random.SeedSequence(1)).uniform(-0.05, 0.05, 12)
    coarse = sparse_reference(beams[7], d, 3)
    fine = sparse_reference(beams[600], d, 3, details=True)
    assert fine["confirm_error"] < 1e-4
    assert abs(fine["amplification"] / coarse - 1) < 2e-4, (fine, coarse)
    af = patopt.forced_response(beams[600], d, 3).amplification.item()
    assert abs(af / fine["amplification"] - 1) < 5e-4


def _stand_in(n_blades, **over):
    """The few things the reference reads of a model, without building the CMM basis."""
    s = MES.example_sector(sparse=True, n_blades=n_blades, **over)
    sector = SparseSector(s["stiffness"], s["mass"], s["low_dofs"], s["high_dofs"], n_blades)
    dofs = {k: sector.kept(k, s[k]) for k in ("force_dofs", "response_dofs")}
    ops = {"sector": sector, "blade_matrix": scipy.sparse.csr_array(s["blade_mass"]), "dofs": dofs}
    model = _StandIn()
    model.__dict__.update(
        n_blades=n_blades, loss_factor=0.003, mistuning="mass", target=np.array([0]), _ops=ops
    )
    return model


class _StandIn:
    """A weak-referenceable attribute holder (the reference caches per model)."""


def test_reference_refuses_an_ill_conditioned_disc():
    """The 5,009-DOF discrepancy (reference AF 2.52, CMM 1.135): the beam refined to
    2,500 elements (0.08 mm) is too ill-conditioned for double precision (a sparse LU at
    a resonance is 80 % off a long-double-refined solve). The reference now refuses it
    with a clear message instead of returning a wrong AF."""
    model = _stand_in(12, blade_elements=2500)
    assert model._ops["sector"].n_full == 5009
    d = np.random.default_rng(np.random.SeedSequence(1)).uniform(-0.05, 0.05, 12)
    with pytest.raises(AssertionError, match="ill-conditioned"):
        sparse_reference(model, d, 3, band=(350.0, 530.0))


@pytest.fixture(scope="module")
def grillage_5000():
    """The grillage blade (25 strips x 100 elements): a 5,009-DOF sector, 12 sectors (a
    60,108-DOF disc), well conditioned (2 mm elements)."""
    return _cmm(n_blades=12, blade_elements=100, blade_strips=25)


def test_cmm_against_the_sparse_reference_at_5000_dofs(grillage_5000):
    """The issue's "Show": CMM against the sparse exact reference on a 5,000-DOF sector
    (12 sectors: a 60,108-DOF disc), AF and every blade's peak within 0.5 % at +-5 %, two
    patterns x engine orders 3 and 5. The reference factors the disc sector by sector on
    one BLAS thread: this test took 15.2 s wall (10.2 s CPU) at load 16; one pattern at
    one EO took 12.6 s (6.7 s CPU) at load 14, against 35.6 s (19.4 s CPU) for the former
    reference at the same load (86 s at load 20)."""
    cmm = grillage_5000
    assert cmm.sector.n_full == 5009
    rng = np.random.default_rng(np.random.SeedSequence(50))
    for d in rng.uniform(-0.05, 0.05, (2, 12)):
        for eo in (3, 5):
            ref = sparse_reference(cmm, d, eo, details=True)
            assert ref["confirm_error"] < 1e-6
            res = patopt.forced_response(cmm, d, eo)
            af = res.amplification.item()
            assert abs(af / ref["amplification"] - 1) <= 5e-3, (eo, af, ref["amplification"])
            peaks = np.ravel(res.blade_peaks)
            assert np.abs(peaks / ref["blade_peaks"] - 1).max() <= 5e-3, eo


def test_refined_beam_targets_its_nd0_mode(beams):
    """The Ritz value of the ND-0 mode (residual vectors included) lies below the
    Lanczos family value by 2e-6 on the refined beam; the targeted modes matched them to
    1e-9, dropped it, and the EO-0 band ([412, 512] rad/s) missed that resonance."""
    cmm = beams[600]
    f0 = cmm.family_table()[0, 0]
    res = patopt.forced_response(cmm, np.zeros(12), 0)
    assert res.band[0] < f0 < res.band[1]
    assert abs(res.tuned_peak_frequency / f0 - 1) < 1e-4
    # and the AF at EO 0 is the coarse blade's (whose reference is well conditioned)
    d = np.random.default_rng(np.random.SeedSequence(2)).uniform(-0.05, 0.05, 12)
    coarse = sparse_reference(beams[7], d, 0)
    assert abs(patopt.forced_response(cmm, d, 0).amplification / coarse - 1) < 5e-4
