"""FE sectors from a mesh (issue 22, item 6): scikit-fem assembly, cyclic faces matched by
rotation, against Leissa's clamped-free annular plate; the shipped mesh config."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("skfem", reason='the mesh path needs the "mesh" extra (scikit-fem)')
pytest.importorskip("meshio", reason='the mesh path needs the "mesh" extra (meshio)')

import json  # noqa: E402
from pathlib import Path  # noqa: E402

import scipy.optimize  # noqa: E402
import scipy.sparse.linalg  # noqa: E402
from scipy.special import iv, ivp, jv, jvp, kv, kvp, yv, yvp  # noqa: E402

from patopt.config import ConfigError, load_config  # noqa: E402
from patopt.io.mesh import read_mesh, write_mesh  # noqa: E402
from patopt.models.mesh import annular_sector_mesh, mesh_sector  # noqa: E402
from patopt.testing import sparse_disc  # noqa: E402

E, NU, RHO = 200e9, 0.3, 7800.0
A, B_OVER_A, H = 1.0, 0.1, 0.02
#: Leissa, Vibration of Plates (NASA SP-160, 1969), annular plate clamped at the inner
#: radius b and free at the outer radius a, b/a = 0.1, nu = 0.3: the lowest frequency
#: parameter lambda^2 = omega a^2 sqrt(rho h / D) for n = 0, 1, 2, 3 nodal diameters.
#: These are the roots of Leissa's frequency equation (his Eq. 1.17 solution
#: W = A J_n + B Y_n + C I_n + D K_n with W = W' = 0 at r = b, and the bending moment
#: and Kelvin-Kirchhoff edge shear of his Eqs. 1.11-1.13 zero at r = a), recomputed by
#: :func:`_leissa_root` below (Leissa's own tables were not at hand here: the values are
#: his equation's, to 4 decimals).
LEISSA = {0: 4.2374, 1: 3.4781, 2: 5.6227, 3: 12.4505}


def _frequency_det(lam2, n, beta, nu=NU):
    """Leissa's 4x4 frequency determinant (outer radius 1, inner beta)."""
    k = np.sqrt(lam2)
    cols = []
    for f, fp in ((jv, jvp), (yv, yvp), (iv, ivp), (kv, kvp)):
        w_b, dw_b = f(n, k * beta), k * fp(n, k * beta, 1)
        w, w1, w2, w3 = f(n, k), k * fp(n, k, 1), k**2 * fp(n, k, 2), k**3 * fp(n, k, 3)
        moment = w2 + nu * (w1 - n * n * w)
        shear = w3 + w2 - w1 - n * n * w1 + 2 * n * n * w - (1 - nu) * n * n * (w1 - w)
        col = np.array([w_b, dw_b, moment, shear])
        cols.append(col / np.abs(col).max())
    return np.linalg.det(np.array(cols).T)


def _leissa_root(n, beta=B_OVER_A):
    """The lowest root of the frequency equation (scan, then Brent)."""
    grid = np.linspace(1.0, 20.0, 400)
    vals = [_frequency_det(x, n, beta) for x in grid]
    i = next(i for i in range(len(grid) - 1) if np.sign(vals[i]) != np.sign(vals[i + 1]))
    return scipy.optimize.brentq(_frequency_det, grid[i], grid[i + 1], args=(n, beta))


def test_leissa_values_are_the_roots_of_the_frequency_equation():
    """The table above against the frequency equation itself (independent of the FE)."""
    for n, value in LEISSA.items():
        assert _leissa_root(n) == pytest.approx(value, abs=1e-4)


@pytest.fixture(scope="module")
def plate_file(tmp_path_factory):
    """The coarsest mesh found to reach 2 %: 12 x 3 x 1 bricks (graded 3:1 towards the
    hub), 10-node tetrahedra, one layer through the thickness, written as gmsh .msh."""
    mesh = annular_sector_mesh(A * B_OVER_A, A, H, 24, 12, 3, 1, grading=3.0)
    path = tmp_path_factory.mktemp("mesh") / "plate.msh"
    write_mesh(path, mesh)
    return path


def _sector(path, **kw):
    args = dict(
        n_blades=24,
        young_modulus=E,
        poisson_ratio=NU,
        density=RHO,
        low_group="low",
        high_group="high",
        clamped_group="hub",
    )
    return mesh_sector(read_mesh(path), **{**args, **kw})


def test_annular_plate_against_leissa(plate_file):
    """ND 0-3 lowest (bending) frequencies of the 3-D solid sector within 2 % of Leissa."""
    s = _sector(plate_file)
    sector = s.sparse_sector()
    d = E * H**3 / (12 * (1 - NU**2))
    for n, ref in LEISSA.items():
        lam, _ = sector.modes(n, 2)
        lam2 = np.sqrt(lam[0]) * A**2 * np.sqrt(RHO * H / d)
        assert abs(lam2 / ref - 1) < 0.02, (n, lam2, ref)


def test_faces_named_either_way_and_rigid_body_invariants(plate_file):
    """Swapping the cyclic faces gives the same sector; the unclamped K annihilates rigid
    motions (P1 and P2) and the mass of a translation is rho times the cell volume."""
    a = _sector(plate_file).sparse_sector().modes(2, 1)[0]
    b = _sector(plate_file, low_group="high", high_group="low").sparse_sector().modes(2, 1)[0]
    assert b == pytest.approx(a, rel=1e-8)
    mesh = read_mesh(plate_file)
    p, t = mesh.points, mesh.cells[:, :4]
    e1, e2, e3 = (p[t[:, i]] - p[t[:, 0]] for i in (1, 2, 3))
    vol = np.abs(np.einsum("ij,ij->i", np.cross(e1, e2), e3)).sum() / 6.0
    for order in (1, 2):
        s = mesh_sector(
            mesh,
            n_blades=24,
            young_modulus=E,
            poisson_ratio=NU,
            density=RHO,
            low_group="low",
            high_group="high",
            element_order=order,
        )
        x, y = s.dof_points[:, 0], s.dof_points[:, 1]
        rigid = [(s.dof_axes == ax).astype(float) for ax in range(3)]
        rigid.append(np.where(s.dof_axes == 0, -y, 0.0) + np.where(s.dof_axes == 1, x, 0.0))
        for u in rigid:
            assert np.abs(s.stiffness @ u).max() < 1e-6 * E * H
        u = rigid[2]
        assert u @ (s.mass @ u) == pytest.approx(RHO * vol, rel=1e-10)


def test_mesh_errors_name_the_group(plate_file):
    with pytest.raises(ValueError, match=r"clamped_group 'root' is not a group.*hub"):
        _sector(plate_file, clamped_group="root")
    with pytest.raises(ValueError, match="must match by a rotation of 360/20 degrees"):
        _sector(plate_file, n_blades=20)
    with pytest.raises(ValueError, match="poisson_ratio must be in"):
        _sector(plate_file, poisson_ratio=0.5)
    with pytest.raises(ValueError, match="element_order must be 1 or 2"):
        _sector(plate_file, element_order=3)


ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def shipped():
    """configs/fe_mesh.toml: the shipped mesh -> sector -> CMM model (built once)."""
    return load_config(ROOT / "configs" / "fe_mesh.toml").model


def test_shipped_mesh_cmm_against_the_sparse_exact_disc(shipped):
    """The CMM model of the shipped mesh (an unseen sector: nothing was tuned on it)
    against the whole mistuned disc solved sparse: the mistuned family-0 frequencies
    (shift-invert Lanczos on the sparse disc). The response check against
    :func:`patopt.testing.sparse_reference` (about 12 s of CPU per pattern on this mesh,
    AF error 7.5e-4 at EO 3) is left to ``benchmarks/bench_fe.py --mesh``."""
    model = shipped
    d = np.random.default_rng(np.random.SeedSequence(22)).uniform(-0.05, 0.05, 24)
    k, m, _ = sparse_disc(model, d)
    fam0 = np.asarray(model.tuned_family_frequencies()).ravel()
    lam = scipy.sparse.linalg.eigsh(
        k, 16, m, sigma=(0.9 * fam0.min()) ** 2, return_eigenvectors=False
    )
    # the 12 lowest mistuned disc modes (families 0 and 1 up to ND 5; a family the
    # model does not keep enters above them, at 3008 rad/s)
    exact = np.sort(np.sqrt(lam))[:12]
    ms = model.modal_system(d, [3])
    cmm = np.sort(np.sqrt(ms.poles[0].real))[:12]
    np.testing.assert_allclose(cmm, exact, rtol=2e-4)


def test_shipped_mesh_config_runs(tmp_path):
    """patopt run on configs/fe_mesh.toml (2 trials) writes its best pattern."""
    from patopt.cli import main

    cfg = str(ROOT / "configs" / "fe_mesh.toml")
    assert main(["run", cfg, "--output", str(tmp_path), "--n-trials", "2"]) == 0
    best = json.loads((tmp_path / "best.json").read_text())
    assert len(best["deviations"]) == 24


def test_mesh_config_errors(tmp_path):
    text = (ROOT / "configs" / "fe_mesh.toml").read_text()
    (tmp_path / "mesh").mkdir()
    (tmp_path / "mesh" / "plate24.msh").write_bytes(
        (ROOT / "configs/mesh/plate24.msh").read_bytes()
    )
    for old, new, match in [
        ('"mesh/plate24.msh"', '"mesh/plate24.stl"', r"mesh: file .* must end in one of"),
        ('"mesh/plate24.msh"', '"mesh/none.msh"', r"\[model\] mesh:"),
        ('clamped_group = "hub"', 'clamped_group = "root"', r"\[model\] clamped_group: 'root'"),
        ('blade_group = "blade"', "", r"\[model\] blade_group: must be given, or blade_radius"),
        ("young_modulus = 200e9", "young_modulus = -1.0", r"\[model\] young_modulus: must be > 0"),
    ]:
        (tmp_path / "c.toml").write_text(text.replace(old, new))
        with pytest.raises(ConfigError, match=match):
            load_config(tmp_path / "c.toml")


def test_ansys_archive_as_a_mesh_source():
    """ANSYS .cdb archives through ansys-mapdl-reader's Archive: the tetrahedral beam its
    wheel ships (TetBeam.cdb, 4-node tets, 10 x 1 x 1) assembled with quadratic
    tetrahedra and clamped at x = 0 has the Euler-Bernoulli first bending frequency
    1.8751^2 sqrt(EI / (rho A L^4)) within 3 % (shear and rotary inertia lower it by
    about 1 % at L/h = 10). The wheel's brick archives: tests/test_fe_mesh_bricks.py."""
    reader = pytest.importorskip("ansys.mapdl.reader", reason='needs the "fe" extra')
    import dataclasses
    import os

    folder = os.path.dirname(reader.examples.__file__)
    mesh = read_mesh(os.path.join(folder, "TetBeam.cdb"))
    root = np.flatnonzero(np.abs(mesh.points[:, 0]) < 1e-9)
    mesh = dataclasses.replace(mesh, node_groups={**mesh.node_groups, "root": root})
    s = mesh_sector(
        mesh,
        n_blades=3,
        young_modulus=1.0,
        poisson_ratio=0.3,
        density=1.0,
        low_group=None,
        high_group=None,
        clamped_group="root",
        element_order=2,
    )
    lam = scipy.sparse.linalg.eigsh(s.stiffness, 2, s.mass, sigma=0.0, return_eigenvectors=False)
    beam = 1.8751**2 * np.sqrt((1.0 / 12.0) / 10.0**4)
    assert abs(np.sqrt(lam.min()) / beam - 1) < 0.03


def test_blade_by_group_or_by_radius():
    """The blade as a volume group or as the cells beyond a radius: the same element
    matrices; they touch both cyclic faces, and the blade DOFs hold no high-face DOF."""
    mesh = annular_sector_mesh(0.1, 1.0, 0.05, 24, 6, 2, 1, quadratic=False, blade_radius=0.7)
    kw = dict(
        n_blades=24,
        young_modulus=E,
        poisson_ratio=NU,
        density=RHO,
        low_group="low",
        high_group="high",
        clamped_group="hub",
    )
    a = mesh_sector(mesh, blade_group="blade", **kw)
    b = mesh_sector(mesh, blade_radius=0.7, **kw)
    assert abs(a.blade_stiffness - b.blade_stiffness).max() == 0
    assert a.blade_mass[a.high_dofs].count_nonzero() and a.blade_mass[a.low_dofs].count_nonzero()
    assert not np.intersect1d(a.blade_dofs, a.high_dofs).size
    assert np.all(np.hypot(*a.dof_points[a.blade_dofs, :2].T) >= 0.7 - 1e-9)
    with pytest.raises(ValueError, match="give one of them"):
        mesh_sector(mesh, blade_group="blade", blade_radius=0.7, **kw)
    with pytest.raises(ValueError, match="holds no cells"):
        mesh_sector(mesh, blade_radius=2.0, **kw)
