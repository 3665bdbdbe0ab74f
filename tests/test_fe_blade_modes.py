"""Several blade-mode deviations per blade (issue 22, item 4: "a blade measured in two
modes"): CMMModel(deviation_modes=m) takes deviations (B, N, m); the sparse reference
applies the same physical mistuning mode by mode."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse.linalg
from conftest import lumped
from test_fe_sparse import MES

import patopt
from patopt.testing import sparse_disc, sparse_reference

KEYS = ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs")


@pytest.fixture(scope="module", params=["mass", "stiffness"])
def models(request):
    """(deviation_modes 1, deviation_modes 2) on a grillage blade (3 strips: bending and
    chordwise modes), 8 sectors."""
    s = MES.example_sector(sparse=True, n_blades=8, blade_elements=7, blade_strips=3)
    kw = dict(
        sector_stiffness=s["stiffness"],
        sector_mass=s["mass"],
        n_blades=8,
        loss_factor=0.003,
        mistuning=request.param,
        blade_mass_matrix=s["blade_mass"],
        blade_stiffness_matrix=s["blade_stiffness"],
        **{k: s[k] for k in KEYS},
    )
    return patopt.CMMModel(**kw), patopt.CMMModel(deviation_modes=2, **kw)


def test_equal_mode_deviations_are_the_blade_deviation(models):
    """(B, N, m) with equal columns, and (B, N), mean every blade mode shifts alike."""
    one, two = models
    d = np.random.default_rng(np.random.SeedSequence(4)).uniform(-0.05, 0.05, (3, 8))
    a = patopt.forced_response(one, d, [1, 3]).amplification
    b = patopt.forced_response(two, np.repeat(d[:, :, None], 2, axis=2), [1, 3]).amplification
    c = patopt.forced_response(two, d, [1, 3]).amplification
    np.testing.assert_allclose(b, a, rtol=1e-10)
    np.testing.assert_allclose(c, a, rtol=1e-10)


def test_reference_mistuning_shifts_each_cantilevered_blade_mode(models):
    """The reference's blade j, clamped at its root: mode k's frequency moves by exactly
    ``1 + d[j, k]``, the modes above by the last column's (the definition, checked on
    the assembled disc without the reduced model)."""
    _, two = models
    d = np.array([[0.03, -0.04]] + [[0.0, 0.0]] * 7)
    k0, m0, sector = sparse_disc(two, np.zeros(8))
    k1, m1, _ = sparse_disc(two, d)
    blade = sector.kept("blade_dofs", MES.example_sector(blade_strips=3)["blade_dofs"])
    sub = np.ix_(blade, blade)
    lam0 = scipy.linalg.eigh(k0[sub].toarray(), m0[sub].toarray(), eigvals_only=True)[:4]
    lam1 = scipy.linalg.eigh(k1[sub].toarray(), m1[sub].toarray(), eigvals_only=True)[:4]
    np.testing.assert_allclose(np.sqrt(lam1 / lam0), [1.03, 0.96, 0.96, 0.96], rtol=1e-9)


def test_cmm_blade_mode_deviations_against_the_sparse_reference(models):
    """Blades measured in two modes (independent +-5 % deviations per mode): CMM
    against the sparse exact reference, AF within 0.05 %."""
    _, two = models
    d = np.random.default_rng(np.random.SeedSequence(8)).uniform(-0.05, 0.05, (8, 2))
    for eo in (1, 3):
        ref = sparse_reference(two, d, eo, details=True)
        af = patopt.forced_response(two, d, eo).amplification.item()
        assert abs(af / ref["amplification"] - 1) < 5e-4, (eo, af, ref["amplification"])
    # both families' mistuned frequencies (the second blade mode drives family 1)
    # against the whole disc's, and unlike those of the first column alone
    k, m, _ = sparse_disc(two, d)
    exact = np.sqrt(np.sort(scipy.sparse.linalg.eigsh(k, 16, m, sigma=0.0)[0]))
    mine = np.sqrt(np.sort(two.modal_system(d[None], [1]).poles[0].real)[:16])
    first = np.sqrt(np.sort(two.modal_system(d[None, :, 0], [1]).poles[0].real)[:16])
    # (family 0: the 8 lowest; family 1 to 1,346 rad/s, the next family crosses above)
    np.testing.assert_allclose(mine[:8], exact[:8], rtol=1e-6)
    err = np.abs(mine[:13] / exact[:13] - 1).max()
    assert err < 1e-4, err
    assert np.abs(first[8:13] / exact[8:13] - 1).max() > 5 * err


def test_blade_mode_deviation_shapes_are_checked(models):
    one, two = models
    with pytest.raises(ValueError, match=r"\(N, 2\) or \(B, N, 2\)"):
        patopt.forced_response(two, np.zeros((2, 8, 3)), 1)
    with pytest.raises(ValueError, match=r"shape \(N,\) or \(B, N\) with N = 8"):
        patopt.forced_response(one, np.zeros((2, 8, 2)), 1)
    with pytest.raises(ValueError, match="deviation_modes must be"):
        patopt.CMMModel(**{**_kw(one), "deviation_modes": 0})
    disc = lumped(8)
    with pytest.raises(ValueError, match="8 values per pattern"):
        patopt.forced_response(disc, np.zeros((8, 2)), 1)
    with pytest.raises(ValueError, match=r"shape \(N,\) or \(B, N\) with N = 8"):
        patopt.forced_response(disc, np.zeros((1, 8, 2)), 1)


def _kw(model):
    names = (
        "n_blades sector_stiffness sector_mass low_dofs high_dofs blade_dofs force_dofs "
        "response_dofs loss_factor mistuning blade_mass_matrix blade_stiffness_matrix"
    )
    return {k: getattr(model, k) for k in names.split()}


def test_evaluate_reads_mode_deviations_blade_by_blade(tmp_path):
    """``patopt evaluate`` with ``deviation_modes = 2``: a file of rows of N x 2 values
    (blade by blade) holds (N, 2) patterns; rows of N values still mean every mode
    alike; any other row length is refused (exit 2) naming both."""
    import json

    import scipy.io
    import scipy.sparse

    from patopt.cli import main
    from patopt.config import load_config

    s = MES.example_sector(n_blades=8, blade_elements=7, blade_strips=3)
    for name, key in (("K", "stiffness"), ("M", "mass"), ("Mb", "blade_mass")):
        scipy.io.mmwrite(tmp_path / f"{name}.mtx", scipy.sparse.coo_array(s[key]))
    dofs = "\n".join(f"{k} = {s[k]}" for k in KEYS)
    (tmp_path / "c.toml").write_text(
        f'[model]\ntype = "cmm"\nn_blades = 8\nsector_stiffness = "K.mtx"\n'
        f'sector_mass = "M.mtx"\nblade_mass_matrix = "Mb.mtx"\n{dofs}\n'
        "loss_factor = 0.003\ndeviation_modes = 2\n[excitation]\nengine_orders = [1, 3]\n"
    )
    d = np.random.default_rng(np.random.SeedSequence(12)).uniform(-0.05, 0.05, (8, 2))
    d = np.round(d, 6)
    model = load_config(tmp_path / "c.toml").model
    for label, dev in (("two", d), ("one", d[:, 0])):
        csv = tmp_path / f"{label}.csv"
        csv.write_text(label + "," + ",".join(f"{v:.6f}" for v in dev.ravel()) + "\n")
        out = tmp_path / f"{label}.json"
        argv = ["evaluate", str(tmp_path / "c.toml"), "--deviations", str(csv), "--json"]
        assert main([*argv, str(out)]) == 0
        row = json.loads(out.read_text())["patterns"][0]
        want = patopt.forced_response(model, dev, [1, 3]).amplification
        np.testing.assert_allclose([row["amplification"][k] for k in ("1", "3")], want, rtol=1e-10)
    csv.write_text(",".join(["0.01"] * 12) + "\n")
    assert main(["evaluate", str(tmp_path / "c.toml"), "--deviations", str(csv)]) == 2


def test_run_and_mc_apply_each_blade_value_to_every_blade_mode(tmp_path):
    """``patopt run`` and ``patopt mc`` on a ``deviation_modes = 2`` model: patterns and
    random draws are one value per blade, applied to every blade mode alike (the
    ``(B, N)`` meaning), so they give the ``deviation_modes = 1`` model's numbers."""
    import shutil
    from pathlib import Path

    from patopt.cli import main

    root = Path(__file__).resolve().parents[1]
    shutil.copytree(root / "configs" / "sectors", tmp_path / "sectors")
    text = (root / "configs" / "fe_cmm.toml").read_text()
    extra = (
        '\n[pattern]\nfamily = "pseudo_linear"\n[pattern.search]\namplitude = [0.005, 0.1]\n'
        'levels = [2, 6]\n[objective]\nkind = "nominal"\n[search]\nsampler = "tpe"\n'
        "n_trials = 2\nseed = 1\n[mc]\nn_samples = 10\nseed = 3\nranges = [0.05]\n"
    )
    out = {}
    for m in (1, 2):
        cfg = tmp_path / f"c{m}.toml"
        cfg.write_text(
            text.replace("families = [0, 1]", f"deviation_modes = {m}\nfamilies = [0, 1]") + extra
        )
        assert main(["run", str(cfg), "--output", str(tmp_path / f"run{m}")]) == 0
        assert main(["mc", str(cfg), "--output", str(tmp_path / f"mc{m}")]) == 0
        best = json.loads((tmp_path / f"run{m}" / "best.json").read_text())
        samples = np.genfromtxt(tmp_path / f"mc{m}" / "samples.csv", delimiter=",", names=True)
        out[m] = (best["objective"], best["deviations"], samples["max"])
    assert out[2][0] == pytest.approx(out[1][0], rel=1e-9)
    np.testing.assert_allclose(out[2][1], out[1][1], rtol=0, atol=0)
    np.testing.assert_allclose(out[2][2], out[1][2], rtol=1e-9)
