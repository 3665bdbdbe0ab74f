"""FE sectors: matrix files, cyclic boundaries, the exact fast path and the reduced model."""

from __future__ import annotations

import dataclasses
import importlib.util
import io
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.sparse
from conftest import three_dof_sector
from reference import dense_peaks, refined_peaks

import patopt
from patopt.config import ConfigError, load_config, read_matrix, read_tuned_frequencies

ROOT = Path(__file__).resolve().parents[1]
EOS = [1, 2, 3]


def _example_module():
    spec = importlib.util.spec_from_file_location(
        "make_example_sector", ROOT / "studies/make_example_sector.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MES = _example_module()
SMALL = MES.example_sector(n_blades=8, blade_elements=3)  # 12 DOFs per sector


def small_model(kind="mass", **kw):
    s = SMALL
    dofs = {k: s[k] for k in ("low_dofs", "high_dofs", "blade_dofs", "force_dofs")}
    return patopt.CyclicModel.from_sector(
        s["stiffness"],
        s["mass"],
        n_blades=s["n_blades"],
        response_dofs=[s["force_dofs"][0], s["force_dofs"][0] - 2],
        loss_factor=0.004,
        mistuning=kind,
        blade_stiffness_matrix=s["blade_stiffness"],
        blade_mass_matrix=s["blade_mass"],
        **dofs,
        **kw,
    )


def example_model(kind="mass"):
    """The shipped 26 x 20 example sector (520 DOFs, eigenvalues spanning 1.2e7)."""
    return MES.example_model(kind)


# -- matrix files ---------------------------------------------------------------------
def _spd(n=6, seed=0):
    a = np.random.default_rng(seed).normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


def test_matrix_files_round_trip(tmp_path):
    a = _spd()
    np.save(tmp_path / "a.npy", a)
    np.savez(tmp_path / "one.npz", a)
    np.savez(tmp_path / "two.npz", K=a, M=2 * a)
    scipy.sparse.save_npz(tmp_path / "sp.npz", scipy.sparse.csr_array(a))
    scipy.io.mmwrite(tmp_path / "a.mtx", scipy.sparse.coo_array(a), symmetry="symmetric")
    with open(tmp_path / "dense.mm", "wb") as fh:
        scipy.io.mmwrite(fh, a)
    scipy.io.hb_write(tmp_path / "a.rua", scipy.sparse.csc_array(a))
    # a symmetric Harwell-Boeing file (RSA, as ANSYS HBMAT writes): one triangle stored
    buf = io.StringIO()
    scipy.io.hb_write(buf, scipy.sparse.csc_array(np.tril(a)))
    lines = buf.getvalue().splitlines(keepends=True)
    lines[2] = "RSA" + lines[2][3:]
    (tmp_path / "a.rsa").write_text("".join(lines))
    for name in ("a.npy", "one.npz", "two.npz#K", "sp.npz", "a.mtx", "dense.mm", "a.rua", "a.rsa"):
        got = read_matrix(name, tmp_path, "[model] sector_stiffness")
        got = got.toarray() if scipy.sparse.issparse(got) else got
        np.testing.assert_allclose(got, a, rtol=1e-12, err_msg=name)
    np.testing.assert_allclose(read_matrix("two.npz#M", tmp_path, "x"), 2 * a)


@pytest.mark.parametrize(
    "name, match",
    [
        ("two.npz", "holds 2 arrays"),
        ("two.npz#X", "has no array 'X'"),
        ("missing.mtx", "does not exist"),
        ("a.txt", "must end in one of"),
        ("bad.mtx", "cannot read"),
        ("a.full", "#K"),
    ],
)
def test_matrix_file_errors_name_the_key(tmp_path, name, match):
    np.savez(tmp_path / "two.npz", K=np.eye(2), M=np.eye(2))
    (tmp_path / "a.txt").write_text("1")
    (tmp_path / "bad.mtx").write_text("not a matrix market file\n")
    (tmp_path / "a.full").write_bytes(b"\0")
    with pytest.raises(ConfigError, match=match) as err:
        read_matrix(name, tmp_path, "[model] sector_mass")
    assert str(err.value).startswith("[model] sector_mass:")
    assert "\n" not in str(err.value)


def test_ansys_full_file():
    reader = pytest.importorskip(
        "ansys.mapdl.reader", reason="ansys-mapdl-reader (the fe extra) is not installed"
    )
    path = Path(reader.__file__).parent / "examples" / "file.full"
    if not path.exists():
        pytest.skip("ansys-mapdl-reader ships no examples/file.full")
    k = read_matrix(f"{path}#K", None, "k")
    m = read_matrix(f"{path}#M", None, "m")
    assert scipy.sparse.issparse(k) and scipy.sparse.issparse(m)  # sparse from the file on
    k, m = k.toarray(), m.toarray()
    assert k.shape == m.shape and k.shape[0] > 0
    np.testing.assert_allclose(k, k.T, atol=1e-9 * np.abs(k).max())
    assert np.linalg.eigvalsh(m).min() > -1e-9 * np.abs(m).max()


def test_tuned_frequency_csv(tmp_path):
    table = read_tuned_frequencies(ROOT / "configs/sectors/example_tuned.csv")
    assert table.shape == (14, 4)
    # the CSV (written by the generator's own cyclic formula) matches the model
    model = load_config(ROOT / "configs/fe_sector.toml").model
    np.testing.assert_allclose(model.tuned_family_frequencies() / (2 * np.pi), table[:, 0], 1e-7)
    # a FamilyModel takes one family of the table
    cfg = tmp_path / "f.toml"
    csv = (ROOT / "configs/sectors/example_tuned.csv").as_posix()
    cfg.write_text(
        f'[model]\ntype = "family"\nn_blades = 26\ntuned_frequencies = "{csv}"\n'
        "family = 1\nloss_factor = 0.003\n[excitation]\nengine_orders = [3]\n"
    )
    fam = load_config(cfg).model
    np.testing.assert_allclose(fam.tuned_family_frequencies(), table[:, 1])
    bad = tmp_path / "bad.csv"
    bad.write_text("nodal_diameter,family,frequency\n0,0,1.0\n1,0,2.0\n1,0,2.5\n")
    with pytest.raises(ConfigError, match="nodal diameter 1, family 0 given twice"):
        read_tuned_frequencies(bad)
    bad.write_text("nodal_diameter,family,frequency\n0,0,1.0\n0,1,2.0\n1,1,2.5\n")
    with pytest.raises(ConfigError, match="nodal diameter 1, family 0 missing"):
        read_tuned_frequencies(bad)


# -- cyclic boundaries ----------------------------------------------------------------
def test_low_high_elimination_equals_known_k0_k1():
    """A lumped disc written as a full sector (blade, disc, next disc) with consistent
    coupling mass: K0/K1 and M0/M1 are known by hand."""
    kb, kd, kc, mb, md, mc = 1.0, 1.0, 0.05, 1.0, 1.0, 0.3
    full_k = np.array([[kb, -kb, 0], [-kb, kb + kd + kc, -kc], [0, -kc, kc]])
    cm = mc / 6 * np.array([[2.0, 1.0], [1.0, 2.0]])  # consistent mass of the coupling
    full_m = np.diag([mb, md, 0.0])
    full_m[1:, 1:] += cm
    common = dict(n_blades=9, blade_dofs=[0], force_dofs=[0], response_dofs=[0])
    common.update(loss_factor=0.003, blade_mass_matrix=np.diag([mb, 0, 0]))
    fe = patopt.CyclicModel.from_sector(full_k, full_m, [1], [2], **common)
    common["blade_mass_matrix"] = np.diag([mb, 0])
    direct = patopt.CyclicModel(
        sector_stiffness=np.array([[kb, -kb], [-kb, kb + kd + 2 * kc]]),
        sector_coupling=np.array([[0, 0], [0, -kc]]),
        sector_mass=np.diag([mb, md + 4 * mc / 6]),
        sector_mass_coupling=np.array([[0, 0], [0, mc / 6]]),
        **common,
    )
    for name in ("sector_stiffness", "sector_coupling", "sector_mass", "sector_mass_coupling"):
        np.testing.assert_allclose(getattr(fe, name), getattr(direct, name), atol=1e-15)
    np.testing.assert_allclose(fe.tuned_family_frequencies(), direct.tuned_family_frequencies())
    d = np.random.default_rng(3).uniform(-0.1, 0.1, (5, 9))
    a = patopt.forced_response(fe, d, EOS).amplification
    b = patopt.forced_response(direct, d, EOS).amplification
    np.testing.assert_allclose(a, b, rtol=1e-10)
    # with mc = 0 it is the LumpedDisc
    disc = patopt.LumpedDisc(
        n_blades=9,
        blade_mass=mb,
        disc_mass=md,
        blade_stiffness=kb,
        disc_stiffness=kd,
        coupling_stiffness=kc,
        loss_factor=0.003,
    )
    full_m = np.diag([mb, md, 0.0])
    common["blade_mass_matrix"] = np.diag([mb, 0, 0])
    fe0 = patopt.CyclicModel.from_sector(full_k, full_m + np.diag([0, 0, 0.0]), [1], [2], **common)
    np.testing.assert_allclose(
        patopt.forced_response(fe0, d, EOS).amplification,
        patopt.forced_response(disc, d, EOS).amplification,
        rtol=1e-9,
    )


def test_example_sector_matches_an_independent_cyclic_formula():
    """The generator substitutes high = e^{i theta} low itself (no patopt code)."""
    model = small_model()
    ref = MES.tuned_frequencies(SMALL, 3)
    ev = model._nodal_diameter_eigenvalues()[:, :3]
    np.testing.assert_allclose(np.sqrt(ev) / (2 * np.pi), ref, rtol=1e-9)
    assert model.n_sector_dofs == SMALL["stiffness"].shape[0] - 3
    assert np.any(model.sector_mass_coupling)  # consistent mass couples the sectors


def _bad(**change):
    s = SMALL
    kw = dict(
        n_blades=8,
        sector_stiffness=s["stiffness"],
        sector_mass=s["mass"],
        low_dofs=s["low_dofs"],
        high_dofs=s["high_dofs"],
        blade_dofs=s["blade_dofs"],
        force_dofs=s["force_dofs"],
        response_dofs=s["force_dofs"],
        loss_factor=0.003,
        blade_mass_matrix=s["blade_mass"],
        blade_stiffness_matrix=s["blade_stiffness"],
    )
    kw.update(change)
    return patopt.CyclicModel(**kw)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"high_dofs": [6, 7]}, "low_dofs and high_dofs must pair up"),
        ({"high_dofs": [2, 7, 8]}, "high_dofs must not also be low_dofs"),
        ({"high_dofs": [6, 7, 99]}, "high_dofs must be sector DOF indices"),
        ({"force_dofs": [7]}, "force_dofs must not hold high_dofs"),
        ({"sector_coupling": np.zeros((15, 15))}, "sector_coupling: omit it"),
        ({"sector_stiffness": np.triu(SMALL["stiffness"])}, "sector_stiffness must be symmetric"),
        ({"sector_mass": SMALL["mass"][:-1, :-1]}, "sector_stiffness must have shape"),
        ({"sector_mass": -SMALL["mass"]}, "positive definite"),
        ({"low_dofs": None}, "low_dofs and high_dofs must be given together"),
    ],
)
def test_sector_validation(change, match):
    with pytest.raises(ValueError, match=match) as err:
        _bad(**change)
    assert "\n" not in str(err.value)


def test_config_errors_name_the_key(tmp_path):
    text = (ROOT / "configs/fe_sector.toml").read_text()
    sectors = (ROOT / "configs/sectors").as_posix()
    text = text.replace('"sectors/', f'"{sectors}/')
    cfg = tmp_path / "c.toml"
    cfg.write_text(text.replace("high_dofs = [6, 7, 8]", "high_dofs = [6, 7]"))
    with pytest.raises(ConfigError, match=r"^\[model\] low_dofs: and high_dofs must pair"):
        load_config(cfg)
    cfg.write_text(text.replace("example_M.mtx", "example_Kb.mtx"))
    with pytest.raises(ConfigError, match=r"^\[model\] sector_mass: must be positive definite"):
        load_config(cfg)
    red = tmp_path / "r.toml"
    red.write_text(
        f'[model]\ntype = "reduced"\nsource = "{(ROOT / "configs/fe_sector.toml").as_posix()}"\n'
        "families = [0, 40]\n[excitation]\nengine_orders = [3]\n"
    )
    with pytest.raises(ConfigError, match=r"^\[model\] families: must be in 0..19"):
        load_config(red)


# -- exact fast path ------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["mass", "stiffness"])
@pytest.mark.parametrize("sector", ["three_dof", "fe"])
def test_fast_path_equals_direct_path(kind, sector):
    """Same AF to 1e-10 where both paths are accurate to that.

    Both are rounding-limited differently: an eigenvalue error of eps * lambda_max /
    lambda moves an AF by about that over eta. For the FE beam sector
    (lambda_max / lambda_min = 7e4, eta = 0.004) that is 2e-9, the tolerance used there.
    """
    fast = three_dof_sector(8, kind) if sector == "three_dof" else small_model(kind)
    rtol = 1e-10 if sector == "three_dof" else 2e-9
    slow = dataclasses.replace(fast, fast_path=False)
    assert fast._uses_fast_path() and not slow._uses_fast_path()
    d = np.random.default_rng(5).uniform(-0.3, 0.3, (40, 8))
    a = patopt.forced_response(fast, d, EOS)
    b = patopt.forced_response(slow, d, EOS)
    np.testing.assert_allclose(a.amplification, b.amplification, rtol=rtol)
    np.testing.assert_allclose(a.blade_peaks, b.blade_peaks, rtol=rtol)
    np.testing.assert_allclose(a.peak_frequency, b.peak_frequency, rtol=rtol)
    # the fast modal system (vectors formed only at the force/response/blade DOFs)
    ms = fast.modal_system(d[:4], np.array(EOS), blade_vectors=True)
    lam, modes = slow._eig(d[:4])
    force = slow._force(np.array(EOS))
    mf = np.swapaxes(modes, 1, 2) @ force
    np.testing.assert_allclose(ms.poles.real, lam, rtol=1e-10)
    coef = ms.response[:, :, None, :] * np.swapaxes(ms.modal_force, 1, 2)[:, None]
    ref = slow._response(modes)[:, :, None, :] * np.swapaxes(mf, 1, 2)[:, None]
    np.testing.assert_allclose(coef, ref, atol=1e-9 * np.abs(ref).max())
    rows = slow._dof_rows(slow.blade_dofs)
    np.testing.assert_allclose(
        np.abs(ms.blade_right), np.abs(modes[:, rows, :]), atol=1e-8 * np.abs(modes).max()
    )


def test_fast_path_matches_a_dense_direct_solve():
    """(Stiffness mistuning: the fast path equals the direct one, tested above.)"""
    model = small_model("mass")
    d = np.random.default_rng(6).uniform(-0.2, 0.2, 8)
    eo = 2
    res = patopt.forced_response(model, d, eo)
    tuned = patopt.forced_response(model, np.zeros(8), eo)
    k, m = (a[0] for a in model.matrices(d[None]))
    kt, mt = (a[0] for a in model.matrices(np.zeros((1, 8))))
    f = model._force(np.array([eo]))[:, 0]
    rows = model._dof_rows(model.response_dofs)
    out = np.eye(k.shape[0])[rows]
    grid = dict(n_grid=1500, n_refine=40)
    tuned_ref = dense_peaks(kt, mt, 0.004, f, out, tuned.band, **grid).max()
    ref = dense_peaks(k, m, 0.004, f, out, res.band, **grid).reshape(8, 2).max(axis=1)
    ref = ref / tuned_ref
    np.testing.assert_allclose(res.blade_peaks, ref, rtol=1e-6)


@pytest.mark.parametrize("kind", ["mass", "stiffness"])
def test_fast_path_is_exact_to_1e10_on_the_big_sector(kind):
    """26 x 20 DOFs, eigenvalues spanning 1.2e7: AF against a refined dense solve.

    The reference solves ``(K (1 + i eta) - w^2 M) x = f`` by LU with iterative
    refinement in extended precision at three frequencies around each peak (no eigen-
    decomposition). The fast path is within 2e-11: its tuned modes come from the sector
    at every nodal diameter, the low ones from the inverse problem, and stiffness
    mistuning refines the targeted family by Rayleigh-Ritz. Measured without each
    step: one dense ``eigh`` of the assembled matrices 1.1e-8 (mass) and 2.1e-8
    (stiffness), without the refinement 2.5e-8, without the inverse problem 4e-10; the
    direct path 1.3e-8.
    """
    model = example_model(kind)
    assert model._uses_fast_path()
    d = np.random.default_rng(11).uniform(-0.05, 0.05, (3, 26))
    d = np.vstack([np.zeros(26), d])
    eos = [3, 6, 13]
    res = patopt.forced_response(model, d, eos)
    ref = refined_peaks(model, d, eos, res)
    np.testing.assert_allclose(res.tuned_peak, ref[0], rtol=1e-10)
    np.testing.assert_allclose(res.amplification[1:], ref[1:] / ref[0], rtol=1e-10)


# -- reduced model --------------------------------------------------------------------
def _example_reduced(kind):
    return patopt.ReducedModel.from_cyclic(example_model(kind), families=[0, 1], accurate_range=1)


@pytest.mark.parametrize("kind", ["mass", "stiffness"])
@pytest.mark.parametrize("spread", [0.05, 0.6])
@pytest.mark.parametrize("sector", ["small", "example"])
def test_residual_corrected_updates_match_a_direct_formation(kind, spread, sector):
    """The series over per-blade tables (the 26 x 20 example sector, small deviations)
    and the direct per-direction products (large deviations, or a sector whose tables
    would save nothing) give the reduced matrix."""
    from patopt.models import _fastpath

    if sector == "small":
        red = patopt.ReducedModel.from_cyclic(small_model(kind), families=[0, 1], accurate_range=1)
    else:
        red = _example_reduced(kind)
    basis = red._ops["basis"]
    assert basis.flex is not None
    n_b = red.n_blades
    d = np.random.default_rng(4).uniform(-spread, spread, (5, n_b))
    values = red._values(d)
    series = _fastpath._flex_series(basis, values)
    if sector == "example":
        assert (series is not None) == (spread < 0.5)
    v = values[:, :, None] / (1.0 + values[:, :, None] * basis.flex[None, None, :])
    w = (v * basis.sign).reshape(len(d), -1)
    a = np.swapaxes(basis.factor[None] * w[:, :, None], 1, 2) @ basis.factor
    n = basis.lam.size
    a[:, np.arange(n), np.arange(n)] += 1.0 / basis.lam if kind == "mass" else basis.lam
    mu = np.linalg.eigvalsh(a)
    lam = 1.0 / mu[:, ::-1] if kind == "mass" else mu
    got, _ = _fastpath.eig_coordinates(basis, values)
    np.testing.assert_allclose(got, lam, rtol=1e-11)
    if series is not None:  # and the direct path agrees with the series
        direct = _fastpath.TunedBasis(
            basis.kind, basis.lam, basis.factor, basis.sign, basis.shapes, basis.flex
        )
        direct._cache["flex_tables"] = None
        np.testing.assert_allclose(_fastpath.eig_coordinates(direct, values)[0], got, rtol=1e-11)


@pytest.mark.parametrize("kind", ["mass", "stiffness"])
def test_reduced_model_error_bounds(kind):
    exact = small_model(kind)
    d = np.random.default_rng(7).uniform(-0.05, 0.05, (60, 8))
    ref = patopt.forced_response(exact, d, EOS).amplification
    red = patopt.ReducedModel.from_cyclic(exact, families=[0, 1])
    plain = patopt.ReducedModel.from_cyclic(exact, families=[0], residual=False)
    err = np.abs(patopt.forced_response(red, d, EOS).amplification / ref - 1)
    err_plain = np.abs(patopt.forced_response(plain, d, EOS).amplification / ref - 1)
    assert err.max() < 0.006 and err.mean() < 0.002
    assert err.max() < err_plain.max()
    # tuned: the kept families' frequencies are exact, the reduced AF of the tuned disc is 1
    np.testing.assert_allclose(red.tuned_family_frequencies(), exact.tuned_family_frequencies())
    np.testing.assert_allclose(patopt.forced_response(red, np.zeros(8), EOS).amplification, 1)
    # the reduced modal sum equals the reduced model's own dense solve
    w = np.linspace(*patopt.forced_response(red, d[0], 2).band, 7)
    ms = red.modal_system(d[:1], np.array([2]))
    x = (ms.coefficients()[0] / (ms.poles[0][None, None, :] - w[:, None, None] ** 2)).sum(-1)
    np.testing.assert_allclose(x, red.direct_response(d[0], 2, w), rtol=1e-8)


def test_reduced_model_band_and_range_warning():
    exact = small_model()
    w = exact._nodal_diameter_eigenvalues() ** 0.5
    lo, hi = w[:, 1].min() * 0.99, w[:, 1].max()
    red = patopt.ReducedModel.from_cyclic(exact, band=(lo, hi))
    inside = [f for f in range(w.shape[1]) if np.any((w[:, f] >= lo) & (w[:, f] <= hi))]
    assert 1 in inside and red.families.tolist() == inside == red.target.tolist()
    np.testing.assert_allclose(red.tuned_family_frequencies(), w[:, inside].squeeze())
    # a band over several families: the engine targets all their modes
    d = np.random.default_rng(8).uniform(-0.05, 0.05, (4, 8))
    exact1 = dataclasses.replace(exact, family=1)
    ref = patopt.forced_response(exact1, d, EOS, band=(lo, hi)).amplification
    got = patopt.forced_response(red, d, EOS, band=(lo, hi)).amplification
    np.testing.assert_allclose(got, ref, rtol=0.01)
    red = patopt.ReducedModel.from_cyclic(exact, families=[0, 1], accurate_range=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        patopt.forced_response(red, np.full(8, 0.04), 1)
    with pytest.warns(patopt.models.reduced.ReducedRangeWarning, match="beyond its accurate"):
        patopt.forced_response(red, np.full(8, 0.2), 1)
    with pytest.raises(ValueError, match="families and band"):
        patopt.ReducedModel.from_cyclic(exact, families=[0], band=(1.0, 2.0))


def test_reduced_config_loads_and_checks_the_tuned_frequencies(tmp_path):
    cfg = load_config(ROOT / "configs/fe_reduced.toml")
    assert isinstance(cfg.model, patopt.ReducedModel)
    assert cfg.model.n_reduced == 3 * 26
    table = read_tuned_frequencies(ROOT / "configs/sectors/example_tuned.csv")
    table[3, 1] *= 1.01
    np.save(tmp_path / "t.npy", table)
    text = (ROOT / "configs/fe_reduced.toml").read_text()
    text = text.replace('"sectors/example_tuned.csv"', '"t.npy"')
    text = text.replace('"fe_sector.toml"', f'"{(ROOT / "configs/fe_sector.toml").as_posix()}"')
    (tmp_path / "r.toml").write_text(text)
    with pytest.raises(
        ConfigError,
        match=r"^\[model\] tuned_frequencies: do not match .*"
        r"family 1, nodal diameter 3",
    ):
        load_config(tmp_path / "r.toml")


def test_cli_warns_beyond_the_accurate_range(tmp_path):
    import os
    import subprocess
    import sys

    MES.write(tmp_path / "sectors", SMALL)  # the 8 x 12 DOF sector as Matrix Market files
    text = (ROOT / "configs/fe_sector.toml").read_text()
    s = SMALL
    for key in ("high_dofs", "blade_dofs", "force_dofs", "response_dofs"):
        text = re.sub(rf"(?m)^{key} = \[.*?\]", f"{key} = {s[key]}", text)
    text = text.replace("n_blades = 26", "n_blades = 8").replace(
        "engine_orders = [3, 6, 13]", "engine_orders = [1, 2]"
    )
    (tmp_path / "fe_sector.toml").write_text(text)
    red = (ROOT / "configs/fe_reduced.toml").read_text().replace("[3, 6, 13]", "[1, 2]")
    (tmp_path / "fe_reduced.toml").write_text(red)
    csv = tmp_path / "p.csv"
    big = np.where(np.arange(8) % 2, 0.45, -0.45)
    csv.write_text("alternate," + ",".join(f"{v:.2f}" for v in big) + "\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cfg = str(tmp_path / "fe_reduced.toml")
    out = subprocess.run(
        [sys.executable, "-m", "patopt", "evaluate", cfg, "--deviations", str(csv)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    lines = [x for x in out.stderr.splitlines() if "warning" in x]
    assert len(lines) == 1 and "beyond its accurate range +-40%" in lines[0]
    assert lines[0].startswith("patopt: warning: reduced model used at deviations up to 45.0%")


@pytest.mark.parametrize("kind", ["mass", "stiffness"])
def test_reduced_model_keeping_every_family_is_exact(kind):
    """A lumped disc has two families: keeping both leaves nothing out (no residual)."""
    disc = patopt.LumpedDisc(
        n_blades=13,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=0.05,
        loss_factor=0.003,
        mistuning=kind,
    )
    red = patopt.ReducedModel.from_cyclic(disc, families=[0, 1])
    assert red.n_reduced == 26
    d = np.random.default_rng(9).uniform(-0.3, 0.3, (10, 13))
    a = patopt.forced_response(disc, d, EOS).amplification
    b = patopt.forced_response(red, d, EOS).amplification
    np.testing.assert_allclose(b, a, rtol=1e-9)
