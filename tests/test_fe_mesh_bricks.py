"""Brick elements in the mesh path (issue 22): 8- and 20-node hexahedra from meshio files
and ANSYS archives, against Leissa's plate, the beam formula and the whole disc."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

pytest.importorskip("skfem", reason='the mesh path needs the "mesh" extra (scikit-fem)')
pytest.importorskip("meshio", reason='the mesh path needs the "mesh" extra (meshio)')

import meshio  # noqa: E402
import scipy.sparse.linalg  # noqa: E402
import scipy.spatial  # noqa: E402
from test_fe_mesh import B_OVER_A, LEISSA, NU, RHO, A, E, H  # noqa: E402

from patopt.config import ConfigError  # noqa: E402
from patopt.io.mesh import _ansys_cell, read_mesh, write_mesh  # noqa: E402
from patopt.models.mesh import MeshArrays, annular_sector_mesh, mesh_sector  # noqa: E402

PLATE = dict(n_blades=24, young_modulus=E, poisson_ratio=NU, density=RHO)
FACES = dict(low_group="low", high_group="high", clamped_group="hub")


def _lowest(sector, n):
    """Leissa's frequency parameter lambda^2 of the lowest mode at ND n."""
    d = E * H**3 / (12 * (1 - NU**2))
    lam, _ = sector.modes(n, 2)
    return np.sqrt(lam[0]) * A**2 * np.sqrt(RHO * H / d)


@pytest.fixture(scope="module")
def hex_plate(tmp_path_factory):
    """12 x 3 x 1 graded bricks of the annular plate, 20-node, through a gmsh file."""
    mesh = annular_sector_mesh(A * B_OVER_A, A, H, 24, 12, 3, 1, grading=3.0, bricks=True)
    path = tmp_path_factory.mktemp("hex") / "plate.msh"
    write_mesh(path, mesh)
    return path


def test_20_node_bricks_against_leissa_and_against_tetrahedra(hex_plate):
    """ND 0-3 within 2 % of Leissa (measured: +0.54, +0.75, +0.13, +0.02 %) and within
    0.5 % of the same plate in 10-node tetrahedra (an independent discretisation)."""
    mesh = read_mesh(hex_plate)
    assert mesh.cells.shape[1] == 20 and mesh.order == 2
    bricks = mesh_sector(mesh, **PLATE, **FACES).sparse_sector()
    tets = mesh_sector(
        annular_sector_mesh(A * B_OVER_A, A, H, 24, 12, 3, 1, grading=3.0), **PLATE, **FACES
    ).sparse_sector()
    for n, ref in LEISSA.items():
        hexed, tet = _lowest(bricks, n), _lowest(tets, n)
        assert abs(hexed / ref - 1) < 0.02, (n, hexed, ref)
        assert abs(hexed / tet - 1) < 0.005, (n, hexed, tet)


def test_8_node_bricks_linear_lock_and_quadratic_equal_the_20_node_file(hex_plate):
    """An 8-node file assembled with ``element_order = 2`` is the 20-node file's sector
    (same straight-edged geometry); the fully integrated trilinear brick locks in thin
    plate bending (more than 30 % stiff here), as documented."""
    lin = annular_sector_mesh(A * B_OVER_A, A, H, 24, 12, 3, 1, 3.0, quadratic=False, bricks=True)
    quad = mesh_sector(lin, **PLATE, **FACES, element_order=2).sparse_sector()
    twenty = mesh_sector(read_mesh(hex_plate), **PLATE, **FACES).sparse_sector()
    for n in (0, 2):
        assert _lowest(quad, n) == pytest.approx(_lowest(twenty, n), rel=1e-7)
    assert _lowest(mesh_sector(lin, **PLATE, **FACES).sparse_sector(), 0) > 1.3 * LEISSA[0]


def test_brick_volume_and_mirrored_cells():
    """The consistent mass is the brick's volume times rho (straight edges: the chords'
    polygon area); cells given mirrored (top face first) assemble the same matrices."""
    mesh = annular_sector_mesh(0.1, 1.0, 0.05, 12, 3, 2, 2, quadratic=False, bricks=True)
    free = dict(n_blades=12, young_modulus=E, poisson_ratio=NU, density=RHO)
    s = mesh_sector(mesh, **free, low_group=None, high_group=None)
    x = (s.dof_axes == 0).astype(float)
    chord = 2 * 0.5 * np.sin(2 * np.pi / 12 / 2) * (1.0**2 - 0.1**2)  # 2 straight 15-degree slivers
    assert x @ (s.mass @ x) == pytest.approx(RHO * chord * 0.05, rel=1e-12)
    flipped = mesh.cells[:, [4, 5, 6, 7, 0, 1, 2, 3]]
    f = mesh_sector(
        dataclasses.replace(mesh, cells=flipped), **free, low_group=None, high_group=None
    )
    assert abs(f.stiffness - s.stiffness).max() <= 1e-9 * abs(s.stiffness).max()


def _archive(name):
    reader = pytest.importorskip("ansys.mapdl.reader", reason='needs the "fe" extra')
    return os.path.join(os.path.dirname(reader.examples.__file__), name)


def test_ansys_20_node_bricks_cantilever():
    """The wheel's HexBeam.cdb (40 SOLID186 bricks, 1 x 1 x 5, clamped at z = 0): mass
    exact, first bending frequency within 3 % below Euler-Bernoulli (shear and rotary
    inertia at L/h = 5; measured 1.65 % below), the two bending modes equal."""
    mesh = read_mesh(_archive("HexBeam.cdb"))
    assert mesh.cells.shape == (40, 20)
    root = np.flatnonzero(np.abs(mesh.points[:, 2]) < 1e-9)
    mesh = dataclasses.replace(mesh, node_groups={"root": root})
    unit = dict(n_blades=3, young_modulus=1.0, poisson_ratio=0.3, density=1.0)
    s = mesh_sector(mesh, **unit, low_group=None, high_group=None, clamped_group="root")
    lam = scipy.sparse.linalg.eigsh(s.stiffness, 2, s.mass, sigma=0.0, return_eigenvectors=False)
    beam = 1.8751**2 * np.sqrt((1.0 / 12.0) / 5.0**4)
    w = np.sort(np.sqrt(lam)) / beam
    assert 0.97 < w[0] < 1.0 and w[1] == pytest.approx(w[0], rel=1e-8)
    free = mesh_sector(mesh, **unit, low_group=None, high_group=None)
    x = (free.dof_axes == 0).astype(float)
    assert x @ (free.mass @ x) == pytest.approx(5.0, rel=1e-12)


def _rot(a):
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1]])


def test_ansys_sector_cdb_cyclic_frequencies_equal_the_whole_disc():
    """The wheel's sector.cdb (105 SOLID185 bricks, 4 of them in the prism form; 15
    sectors; no components for its faces, found here by rotation; clamped at its bore):
    the tuned ND 0-7 frequencies of the cyclic sector equal the 16 lowest of the whole
    disc assembled as one part from 15 rotated copies (measured 5e-13)."""
    mesh = read_mesh(_archive("sector.cdb"))
    assert mesh.cells.shape == (105, 8)
    p, nb = mesh.points, 15
    scale = float(np.ptp(p, axis=0).max())
    dist, idx = scipy.spatial.cKDTree(p).query(p @ _rot(2 * np.pi / nb).T)
    low = np.flatnonzero(dist < 1e-6 * scale)
    hub = np.flatnonzero(np.hypot(p[:, 0], p[:, 1]) <= 0.6096 * (1 + 1e-4))
    assert len(low) == 87
    mesh = dataclasses.replace(mesh, node_groups={"low": low, "high": idx[low], "hub": hub})
    steel = dict(n_blades=nb, young_modulus=200e9, poisson_ratio=0.3, density=7800.0)
    sector = mesh_sector(mesh, **steel, **FACES).sparse_sector()
    per_nd = [np.sqrt(sector.modes(n, 3)[0]) for n in range(nb // 2 + 1)]
    cyclic = np.sort(np.concatenate([per_nd[0]] + [np.repeat(w, 2) for w in per_nd[1:]]))[:16]
    # the whole disc: 15 rotated copies, coincident nodes merged
    pts = np.vstack([p @ _rot(2 * np.pi * j / nb).T for j in range(nb)])
    merged, inverse = np.unique(
        np.round(pts / (1e-7 * scale)).astype(np.int64), axis=0, return_inverse=True
    )
    inverse = inverse.ravel()
    cells = np.vstack([inverse[mesh.cells + j * len(p)] for j in range(nb)])
    first = np.zeros(len(merged), dtype=np.int64)
    first[inverse] = np.arange(len(pts))
    clamp = np.unique(inverse[np.concatenate([hub + j * len(p) for j in range(nb)])])
    disc = MeshArrays(pts[first], cells, {"hub": clamp}, {})
    whole = mesh_sector(disc, **steel, low_group=None, high_group=None, clamped_group="hub")
    assert whole.n_full == nb * sector.n_dofs
    lam = scipy.sparse.linalg.eigsh(
        whole.stiffness, 16, whole.mass, sigma=0.0, return_eigenvectors=False
    )
    np.testing.assert_allclose(np.sort(np.sqrt(lam)), cyclic, rtol=1e-9)
    with pytest.raises(ValueError, match="element_order = 2 needs bricks with 8 distinct"):
        mesh_sector(mesh, **steel, **FACES, element_order=2)


def test_other_solid_cells_are_refused_by_name(tmp_path):
    """Wedges and pyramids (meshio files), mixed bricks and tetrahedra, and the ANSYS
    brick forms patopt does not assemble: a ConfigError naming the cell type."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1.0]])
    meshio.write(tmp_path / "w.vtu", meshio.Mesh(pts, [("wedge", np.array([[0, 1, 2, 3, 4, 5]]))]))
    with pytest.raises(ConfigError, match=r"cells \['wedge'\].*allowed solid cells: tetra"):
        read_mesh(tmp_path / "w.vtu")
    mixed = meshio.Mesh(
        np.vstack([pts, [[1, 1, 0], [1, 1, 1]]]),
        [("tetra", np.array([[0, 1, 2, 3]])), ("hexahedron", np.array([[0, 1, 6, 2, 3, 4, 7, 5]]))],
    )
    meshio.write(tmp_path / "m.vtu", mixed)
    with pytest.raises(ConfigError, match=r"mixes \['hexahedron', 'tetra'\]"):
        read_mesh(tmp_path / "m.vtu")
    assert _ansys_cell([0, 1, 2, 2, 4, 5, 6, 6])[0] is not None  # SOLID185 prism form
    for nodes, shape in (
        ([0, 1, 2, 2, 4, 4, 4, 4], "degenerated 8-node brick"),  # SOLID185 tetrahedron form
        ([0, 1, 2, 3, 4, 4, 4, 4], "degenerated 8-node brick"),  # pyramid
        ([0, 1, 2, 2, 4, 5, 6, 6, *range(8, 20)], "20-node brick (prism"),
    ):
        cell, name = _ansys_cell(nodes)
        assert cell is None and shape in name
