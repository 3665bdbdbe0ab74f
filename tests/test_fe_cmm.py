"""Component-mode mistuning (issue 22): CMMModel against the exact models, the sparse
exact reference against the dense exact path, configs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io
import scipy.sparse
from test_fe_sparse import MES

import patopt
from patopt.config import load_config
from patopt.testing import check_model, sparse_exact_response, sparse_reference

KEYS = ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs")


def _pair(kind, loss_factor=0.003, cmm_kw=None, **over):
    """(CMMModel, dense exact CyclicModel) of one example sector, same mistuning."""
    s = MES.example_sector(**over)
    kw = dict(
        n_blades=s["n_blades"],
        loss_factor=loss_factor,
        mistuning=kind,
        blade_mass_matrix=s["blade_mass"],
        blade_stiffness_matrix=s["blade_stiffness"],
        **{k: s[k] for k in KEYS},
    )
    cmm = patopt.CMMModel(
        sector_stiffness=scipy.sparse.csr_array(s["stiffness"]),
        sector_mass=scipy.sparse.csr_array(s["mass"]),
        **kw,
        **(cmm_kw or {}),
    )
    return cmm, patopt.CyclicModel.from_sector(s["stiffness"], s["mass"], **kw)


@pytest.mark.parametrize("kind", ["mass", "stiffness"])
def test_sparse_reference_equals_the_dense_exact_path(kind):
    cmm, exact = _pair(kind, loss_factor=0.004, n_blades=8, blade_elements=3)
    d = np.random.default_rng(np.random.SeedSequence(7)).uniform(-0.05, 0.05, 8)
    w = np.linspace(1500.0, 3200.0, 5)
    np.testing.assert_allclose(
        np.abs(sparse_exact_response(cmm, d, 2, w)),
        np.abs(exact.direct_response(d, 2, w)),
        rtol=1e-9,
    )
    for eo in (1, 3):
        ref = sparse_reference(cmm, d, eo)
        af = patopt.forced_response(exact, d, eo).amplification
        assert abs(ref / af - 1) < 1e-7, (eo, ref, af)


def _errors(cmm, exact, d, eos, band=None):
    a = patopt.forced_response(cmm, d, eos, band=band).amplification
    b = patopt.forced_response(exact, d, eos, band=band).amplification
    return np.abs(a / b - 1)


# the shipped example sector, and two sectors the model was not tuned for: a soft disc
# web (families 0 and 1 overlap in frequency at low ND: two close families) and a thin
# rim (a disc-dominated first family)
SECTORS = {
    "example": dict(),
    "close families": dict(web_stiffness=4.0e5),
    "thin rim": dict(ring_section=(0.030, 0.006)),
}


@pytest.mark.parametrize("name", list(SECTORS))
@pytest.mark.parametrize("kind", ["mass", "stiffness"])
def test_cmm_accuracy_at_5_percent(kind, name):
    """Worst AF error <= 0.5 %, mean <= 0.1 % at +-5 % against the exact model."""
    over = SECTORS[name]
    target = [0, 1] if name == "close families" else None
    cmm, exact = _pair(kind, cmm_kw={"target": target}, **over)
    d = np.random.default_rng(np.random.SeedSequence([3, len(name)])).uniform(-0.05, 0.05, (12, 26))
    band = None
    if target:  # overlapping families: one explicit band over both
        f = cmm.tuned_family_frequencies()
        band = (0.9 * f.min(), 1.1 * f.max())
    err = _errors(cmm, exact, d, [3, 6, 13], band)
    assert err.max() <= 5e-3 and err.mean() <= 1e-3, (err.max(), err.mean())


def test_cmm_conforms():
    cmm, exact = _pair("mass", loss_factor=0.004, n_blades=8, blade_elements=3)
    assert cmm.symmetries() == exact.symmetries()
    report = check_model(cmm, engine_orders=(1, 2, 3), rtol=1e-6)
    assert all(v == "passed" for k, v in report.items() if k != "reversal"), report
    assert (report["reversal"] == "passed") == ("reflection" in cmm.symmetries())


def test_cmm_cost_does_not_grow_with_the_mesh():
    """The reduced size and the blade factor rank stay put when the blade mesh is 6x
    finer (the per-pattern cost is O(N m^2) in the reduced size m)."""
    sizes = []
    for elements in (7, 42):
        cmm, _ = _pair("mass", blade_elements=elements)
        sizes.append((cmm.n_reduced, cmm._ops["basis"].factor.shape))
    assert sizes[0] == sizes[1]


def test_cmm_config_from_matrix_market_files(tmp_path):
    s = MES.example_sector(n_blades=8, blade_elements=3)
    for name, key in (("K", "stiffness"), ("M", "mass")):
        scipy.io.mmwrite(
            tmp_path / f"{name}.mtx", scipy.sparse.coo_array(s[key]), symmetry="symmetric"
        )
    dofs = "\n".join(f"{k} = {s[k]}" for k in KEYS)
    (tmp_path / "c.toml").write_text(
        f'[model]\ntype = "cmm"\nn_blades = 8\nsector_stiffness = "K.mtx"\n'
        f'sector_mass = "M.mtx"\n{dofs}\nloss_factor = 0.004\nfamilies = [0, 1]\n'
        "[excitation]\nengine_orders = [1, 2]\n"
    )
    model = load_config(tmp_path / "c.toml").model
    assert isinstance(model, patopt.CMMModel)
    assert scipy.sparse.issparse(model.sector_stiffness)
    cmm = patopt.CMMModel(
        sector_stiffness=s["stiffness"],
        sector_mass=s["mass"],
        n_blades=8,
        loss_factor=0.004,
        **{k: s[k] for k in KEYS},
    )
    d = np.linspace(-0.05, 0.05, 8)
    a = patopt.forced_response(model, d, [1, 2]).amplification
    np.testing.assert_allclose(a, patopt.forced_response(cmm, d, [1, 2]).amplification)
    with pytest.raises(patopt.config.ConfigError, match="families"):
        (tmp_path / "bad.toml").write_text(
            (tmp_path / "c.toml").read_text().replace("[0, 1]", "[0, 0]")
        )
        load_config(tmp_path / "bad.toml")


def test_shipped_cmm_config_through_the_cli(tmp_path):
    """configs/fe_cmm.toml evaluated by the CLI equals the exact fe_sector.toml to 0.5 %."""
    import json
    from pathlib import Path

    from patopt.cli import main

    root = Path(__file__).resolve().parents[1]
    d = np.random.default_rng(np.random.SeedSequence(11)).uniform(-0.05, 0.05, 26)
    csv = tmp_path / "p.csv"
    csv.write_text("p," + ",".join(f"{v:.6f}" for v in d) + "\n")
    af = []
    for name in ("fe_cmm.toml", "fe_sector.toml"):
        dest = tmp_path / f"{name}.json"
        cfg = str(root / "configs" / name)
        assert main(["evaluate", cfg, "--deviations", str(csv), "--json", str(dest)]) == 0
        amp = json.loads(dest.read_text())["patterns"][0]["amplification"]
        af.append(np.array(list(amp.values()) if isinstance(amp, dict) else amp, dtype=float))
    assert np.abs(af[0] / af[1] - 1).max() < 5e-3


def test_stiffness_mistuning_of_a_blade_region_touching_both_cyclic_faces():
    """A blade region that includes rim elements at both cyclic faces (as real blade
    roots and shrouds do): the dense model refuses it, CMM splits it between the
    neighbouring sectors as the assembly of K does, and matches the sparse exact
    reference (which assembles sector j's share at its high DOFs onto sector j+1)."""
    s = MES.example_sector(n_blades=8, blade_elements=3)
    n_ring = 9  # ring nodes 0, 1, 2 (w, slope, twist); node 2 is the high face
    region = np.zeros_like(s["stiffness"])
    region[:n_ring, :n_ring] = s["stiffness"][:n_ring, :n_ring] * 0.5  # half the rim
    kb = s["blade_stiffness"] + region
    assert np.any(kb[s["high_dofs"]]) and np.any(kb[s["low_dofs"]])
    kw = dict(n_blades=8, loss_factor=0.004, mistuning="stiffness", **{k: s[k] for k in KEYS})
    with pytest.raises(ValueError, match="zero at the high_dofs"):
        patopt.CyclicModel.from_sector(s["stiffness"], s["mass"], blade_stiffness_matrix=kb, **kw)
    cmm = patopt.CMMModel(
        sector_stiffness=s["stiffness"],
        sector_mass=s["mass"],
        blade_stiffness_matrix=scipy.sparse.csr_array(kb),
        **kw,
    )
    d = np.random.default_rng(np.random.SeedSequence(5)).uniform(-0.05, 0.05, 8)
    for eo in (1,):
        af = patopt.forced_response(cmm, d, eo).amplification
        ref = sparse_reference(cmm, d, eo)
        # (dropping the high-face share of the region moves this AF by 3 %)
        assert abs(af / ref - 1) < 2e-3, (eo, af, ref)


def test_default_band_is_the_targeted_family_range_where_families_overlap():
    """Soft web: family 1 (60 Hz at ND 0) lies inside family 0's range (27-81 Hz). The
    dense model refuses its default band; CMM's default band spans family 0's own tuned
    range, and its AFs equal the exact model's with that band given explicitly."""
    cmm, exact = _pair("mass", web_stiffness=4.0e5)
    f0 = cmm.tuned_family_frequencies()
    with pytest.raises(ValueError, match="overlaps family 1"):
        patopt.forced_response(exact, np.zeros(26), 3)
    d = np.random.default_rng(np.random.SeedSequence(21)).uniform(-0.05, 0.05, (6, 26))
    res = patopt.forced_response(cmm, d, [3, 6])
    band = res.band
    assert np.all(band[:, 0] < f0.min()) and np.all(band[:, 1] > f0.max())
    assert np.all(band[:, 0] > 0.95 * f0.min()) and np.all(band[:, 1] < 1.05 * f0.max())
    for i in range(2):
        ref = patopt.forced_response(exact, d[i], [3, 6], band=tuple(band[i])).amplification
        np.testing.assert_allclose(res.amplification[i], ref, rtol=5e-3)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"shift": -1.0}, "shift must be a number >= 0"),
        ({"families": [0, 40]}, "families must be in"),
        ({"target": [2]}, "target must be among families"),
        ({"mistuning": "both"}, "mistuning"),
        ({"boundary_frame": "polar"}, "boundary_frame must be one of"),
        ({"high_dofs": [6, 7]}, "pair up one to one"),
        ({"force_dofs": [7]}, "force_dofs must not hold high_dofs"),
    ],
)
def test_cmm_bad_inputs_name_the_field(change, match):
    s = MES.example_sector(n_blades=8, blade_elements=3)
    kw = dict(
        n_blades=8,
        sector_stiffness=s["stiffness"],
        sector_mass=s["mass"],
        loss_factor=0.004,
        families=[0, 1],
        **{k: s[k] for k in KEYS},
    )
    kw.update(change)
    with pytest.raises(ValueError, match=match):
        patopt.CMMModel(**kw)


def test_cmm_against_the_sparse_reference_on_a_finer_sector():
    """A 609-DOF sector (300 blade elements, 12 sectors: a 7,308-DOF disc) against the
    sparse exact reference at +-5 %, and the same AF as the 7-element blade's (the blade
    mesh converged: the reduced model's answer does not move with the mesh). The beam
    refined to 2,500 elements (5,009 DOFs) is too ill-conditioned for double precision
    (the reference refuses it, tests/test_fe_reference.py); the 5,000-DOF check runs on
    the grillage sector there."""
    d = np.random.default_rng(np.random.SeedSequence(1)).uniform(-0.05, 0.05, 12)
    afs = []
    for elements in (7, 300):
        s = MES.example_sector(sparse=True, n_blades=12, blade_elements=elements)
        cmm = patopt.CMMModel(
            sector_stiffness=s["stiffness"],
            sector_mass=s["mass"],
            n_blades=12,
            loss_factor=0.003,
            mistuning="mass",
            blade_mass_matrix=s["blade_mass"],
            **{k: s[k] for k in KEYS},
        )
        afs.append(patopt.forced_response(cmm, d, 3).amplification)
    assert cmm.sector.n_full == 609
    ref = sparse_reference(cmm, d, 3)
    assert abs(afs[1] / ref - 1) < 5e-3, (afs[1], ref)
    assert abs(afs[1] / afs[0] - 1) < 5e-3, afs
