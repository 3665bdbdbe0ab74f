"""FE sectors from a mesh: 3-D elasticity assembled with scikit-fem, cyclic faces matched.

For users without a commercial FE code. One sector's solid mesh (read by
:func:`patopt.io.mesh.read_mesh`: gmsh or any meshio file, or an ANSYS ``.cdb``
archive), a material and the names of the two cyclic boundary groups and the clamped
group give the full sector stiffness ``K`` (N/m) and mass ``M`` (kg) in global Cartesian
DOFs (three per node: x, y, z; the disc axis is z), sparse:

* linear (``element_order = 1``, 4-node) or quadratic (``element_order = 2``, 10-node)
  tetrahedra, or bricks: trilinear 8-node (``element_order = 1``) or 20-node serendipity
  (``element_order = 2``) hexahedra; isotropic linear elasticity, consistent mass
  (``skfem.ElementTetP1`` / ``ElementTetP2`` / ``ElementHex1`` / ``ElementHexS2`` on
  the mesh's straight-edged cells: the midside nodes of a 10- or 20-node file are not
  used for the geometry, only its vertices). An 8-node brick in ANSYS's prism form
  (nodes K = L and O = P) is integrated as the collapsed brick; the 8-node bricks are
  fully integrated, so they lock in bending (thin plates: use ``element_order = 2``);
* the clamped group's DOFs removed;
* every node of the low face matched to the node of the high face at its position
  rotated by the sector angle ``2 pi / N`` about z (either face may be named first);
  the pairs are (x, y, z) node triples, handed to
  :class:`~patopt.models.sparse_sector.SparseSector` with
  ``boundary_frame = "cartesian"``, which rotates the high face's 3x3 node blocks into
  the next sector's frame;
* the blade: a cell group (``blade_group``) or every cell whose vertices all lie at a
  radius >= ``blade_radius``; its element matrices (which may touch both cyclic faces)
  carry the mistuning.

:class:`MeshSectorModel` (``[model] type = "mesh_sector"``) is the component-mode
mistuning model (:class:`~patopt.models.cmm.CMMModel`) of such a sector.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse
import scipy.spatial

from patopt.engine.checks import check_int, check_positive
from patopt.models.cmm import CMMModel
from patopt.models.registry import register_model
from patopt.models.sparse_sector import SparseSector

__all__ = ["MeshArrays", "MeshSector", "MeshSectorModel", "annular_sector_mesh", "mesh_sector"]

#: Relative distance (to the mesh size) within which two boundary nodes coincide.
MATCH_TOL = 1e-6
#: Default ``accurate_range`` of :class:`MeshSectorModel`, ``|deviation|``: solid blades
#: under stiffness mistuning were measured to +-20 % (worst AF error 2.5e-3 over nine
#: plate sectors against the sparse reference, docs/guides/fe-user.md), not beyond.
SOLID_ACCURATE_RANGE = 0.20
_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True, eq=False)
class MeshArrays:
    """A sector mesh as arrays (what :func:`patopt.io.mesh.read_mesh` returns, too).

    Attributes
    ----------
    points : ndarray, shape (n_nodes, 3)
    cells : ndarray of int, shape (n_cells, 4), (n_cells, 10), (n_cells, 8) or (n_cells, 20)
        Tetrahedra or hexahedra, meshio/VTK node order (tetrahedra: vertices, then
        midpoints of edges 01, 12, 02, 03, 13, 23; hexahedra: the bottom face's 4
        vertices counter-clockwise seen from the top, the top face's, then the midpoints
        of edges 01, 12, 23, 30, 45, 56, 67, 74, 04, 15, 26, 37).
    node_groups, cell_groups : dict of str to ndarray of int
    source : str
    """

    points: np.ndarray
    cells: np.ndarray
    node_groups: dict = field(default_factory=dict)
    cell_groups: dict = field(default_factory=dict)
    source: str = "generated"


@dataclass(frozen=True, eq=False)
class MeshSector:
    """A sector assembled from a mesh: full sector matrices and DOF bookkeeping.

    Attributes
    ----------
    stiffness, mass : scipy.sparse.csr_array, shape (n_full, n_full)
        Full sector (both cyclic faces, clamped DOFs removed), N/m and kg.
    low_dofs, high_dofs : ndarray of int
        Paired cyclic-face DOFs, (x, y, z) node triples (global Cartesian).
    blade_dofs : ndarray of int
        The blade's DOFs off the high face (empty without a blade).
    blade_stiffness, blade_mass : scipy.sparse.csr_array or None
        The blade cells' element matrices in the full numbering.
    dof_points : ndarray, shape (n_full, 3)
        Position of each DOF's node.
    dof_axes : ndarray of int, shape (n_full,)
        Component of each DOF: 0, 1, 2 for x, y, z.
    n_blades : int
    """

    stiffness: object
    mass: object
    low_dofs: np.ndarray
    high_dofs: np.ndarray
    blade_dofs: np.ndarray
    blade_stiffness: object
    blade_mass: object
    dof_points: np.ndarray
    dof_axes: np.ndarray
    n_blades: int

    @property
    def n_full(self) -> int:
        return self.stiffness.shape[0]

    def sparse_sector(self) -> SparseSector:
        """The :class:`SparseSector` of these matrices (Cartesian cyclic faces)."""
        return SparseSector(
            self.stiffness, self.mass, self.low_dofs, self.high_dofs, self.n_blades, "cartesian"
        )

    def nearest_dof(self, name: str, point, axis: str = "z") -> int:
        """The DOF (component ``axis``) of the node nearest ``point`` (m), off the high face."""
        if axis not in _AXES:
            raise ValueError(f"{name} direction must be one of x, y, z, got {axis!r}")
        p = np.asarray(point, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"{name} must be a point [x, y, z] of 3 numbers, got {point!r}")
        ok = self.dof_axes == _AXES[axis]
        ok[self.high_dofs] = False
        cand = np.flatnonzero(ok)
        d = np.linalg.norm(self.dof_points[cand] - p[None, :], axis=1)
        return int(cand[np.argmin(d)])


def _check_mesh(mesh) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(getattr(mesh, "points", None), dtype=float)
    cells = np.asarray(getattr(mesh, "cells", None))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"mesh must have points of shape (n, 3), got {pts.shape}")
    if cells.ndim != 2 or cells.shape[1] not in VERTICES or not len(cells):
        raise ValueError(
            "mesh must have tetrahedra (n, 4) or (n, 10), or hexahedra (n, 8) or (n, 20), "
            f"got cells of shape {cells.shape}"
        )
    return pts, cells.astype(np.int64)


#: Nodes per cell -> vertices per cell (4- and 10-node tetrahedra, 8- and 20-node bricks).
VERTICES = {4: 4, 10: 4, 8: 8, 20: 8}


def _hex_cells(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """VTK-ordered bricks (vertices) -> skfem's ``MeshHex`` vertex order, each cell
    positively oriented (bottom and top faces swapped where the file's is mirrored)."""
    from skfem.io.meshio import INV_HEX_MAPPING

    def mean(idx):
        return p[t[:, idx]].mean(axis=1)

    a = mean([1, 2, 5, 6]) - mean([0, 3, 4, 7])
    b = mean([2, 3, 6, 7]) - mean([0, 1, 4, 5])
    c = mean([4, 5, 6, 7]) - mean([0, 1, 2, 3])
    neg = np.einsum("ij,ij->i", a, np.cross(b, c)) < 0
    t = t.copy()
    t[neg] = t[neg][:, [4, 5, 6, 7, 0, 1, 2, 3]]
    return t[:, INV_HEX_MAPPING[:8]]


def _group(mesh, name: str, key: str) -> np.ndarray:
    groups = getattr(mesh, "node_groups", {}) or {}
    if name not in groups:
        cg = getattr(mesh, "cell_groups", {}) or {}
        if name in cg:
            return np.unique(np.asarray(mesh.cells)[cg[name]].ravel())
        known = sorted(set(groups) | set(cg))
        raise ValueError(f"{key} {name!r} is not a group of the mesh; its groups: {known}")
    return np.asarray(groups[name], dtype=np.int64)


def _basis(pts: np.ndarray, cells: np.ndarray, order: int):
    """skfem mesh (vertices only, renumbered), vector basis, vertex map (old -> new)."""
    import skfem

    nv = VERTICES[cells.shape[1]]
    verts = np.unique(cells[:, :nv])
    new = np.full(len(pts), -1, dtype=np.int64)
    new[verts] = np.arange(len(verts))
    t = new[cells[:, :nv]]
    p = pts[verts]
    if nv == 8:
        collapsed = np.sort(t, axis=1)
        if order == 2 and np.any(collapsed[:, 1:] == collapsed[:, :-1]):
            raise ValueError(
                "element_order = 2 needs bricks with 8 distinct vertices; the mesh has "
                "collapsed (prism-form) bricks: use element_order = 1"
            )
        mesh = skfem.MeshHex(p.T.copy(), _hex_cells(p, t).T.copy())
        elem = skfem.ElementHexS2() if order == 2 else skfem.ElementHex1()
        return mesh, skfem.Basis(mesh, skfem.ElementVector(elem)), new
    # positive orientation (skfem integrates |det J| but keeps its facets consistent)
    a, b, c, d = (p[t[:, i]] for i in range(4))
    neg = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) < 0
    t[neg, 1], t[neg, 2] = t[neg, 2].copy(), t[neg, 1].copy()
    mesh = skfem.MeshTet(p.T.copy(), t.T.copy())
    elem = skfem.ElementTetP2() if order == 2 else skfem.ElementTetP1()
    return mesh, skfem.Basis(mesh, skfem.ElementVector(elem)), new


def _node_table(mesh, basis, order: int):
    """Per FE node (vertices, then edge midpoints for P2): its 3 DOFs and position."""
    dofs = [np.asarray(basis.nodal_dofs).T]
    xyz = [mesh.p.T]
    if order == 2:
        dofs.append(np.asarray(basis.edge_dofs).T)
        xyz.append(mesh.p[:, mesh.edges].mean(axis=1).T)
    return np.vstack(dofs), np.vstack(xyz)


def _group_nodes(mesh, vert_set: np.ndarray, order: int) -> np.ndarray:
    """FE nodes of a group: its vertices and (P2) the boundary edges between them."""
    inside = np.zeros(mesh.p.shape[1], dtype=bool)
    inside[vert_set] = True
    nodes = [np.flatnonzero(inside)]
    if order == 2:
        edges = mesh.boundary_edges()
        both = inside[mesh.edges[0, edges]] & inside[mesh.edges[1, edges]]
        nodes.append(mesh.p.shape[1] + edges[both])
    return np.concatenate(nodes)


def _assemble(basis, young: float, nu: float, rho: float, elements=None):
    import skfem
    from skfem.helpers import dot
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    if elements is not None:
        basis = skfem.Basis(basis.mesh, basis.elem, elements=elements)

    @skfem.BilinearForm
    def mass(u, v, w):
        return rho * dot(u, v)

    k = skfem.asm(linear_elasticity(*lame_parameters(young, nu)), basis)
    m = skfem.asm(mass, basis)
    return scipy.sparse.csr_array(k), scipy.sparse.csr_array(m)


def _match(xyz: np.ndarray, low: np.ndarray, high: np.ndarray, n_blades: int, scale: float):
    """Pairs (low, high) of FE nodes with high = low rotated by +2 pi / N about z."""
    if len(low) != len(high):
        raise ValueError(
            f"low_group and high_group must have as many nodes, got {len(low)} and {len(high)}"
        )
    tree = scipy.spatial.cKDTree(xyz[high])
    for sign in (1.0, -1.0):
        a = sign * 2.0 * np.pi / n_blades
        rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1]])
        dist, idx = tree.query(xyz[low] @ rot.T)
        if np.all(dist <= MATCH_TOL * scale) and len(np.unique(idx)) == len(idx):
            pairs = (low, high[idx])
            return pairs if sign > 0 else pairs[::-1]
    worst = float(dist.max()) / scale
    raise ValueError(
        f"low_group and high_group must match by a rotation of 360/{n_blades} degrees about "
        f"z (the disc axis); the worst node is off by {worst:.3g} x the sector size"
    )


def mesh_sector(
    mesh,
    *,
    n_blades: int,
    young_modulus: float,
    poisson_ratio: float,
    density: float,
    low_group: str | None,
    high_group: str | None,
    clamped_group: str | None = None,
    element_order: int | None = None,
    blade_group: str | None = None,
    blade_radius: float | None = None,
) -> MeshSector:
    """Assemble one sector's sparse K and M from a tetrahedral or brick mesh.

    Parameters
    ----------
    mesh : MeshArrays or patopt.io.mesh.MeshData
        Points (m), cells (tetrahedra or bricks, :class:`MeshArrays`) and named groups.
    n_blades : int
        Sectors N (the sector angle is 2 pi / N about z).
    young_modulus, poisson_ratio, density : float
        Isotropic material: Pa, -, kg/m^3.
    low_group, high_group : str or None
        The two cyclic faces (node, surface or volume groups); both None for a part
        without cyclic faces (its K and M only, no :meth:`MeshSector.sparse_sector`).
    clamped_group : str, optional
        Nodes fixed in all directions.
    element_order : {1, 2}, optional
        Linear or quadratic elements (default: the file's, 2 for 10- and 20-node cells):
        tetrahedra P1 / P2, bricks trilinear / 20-node serendipity.
    blade_group, blade_radius : optional
        The blade: a cell group, or the cells at radius >= blade_radius (m).

    Returns
    -------
    MeshSector
    """
    n_blades = check_int("n_blades", n_blades, minimum=3)
    young = check_positive("young_modulus", young_modulus)
    rho = check_positive("density", density)
    nu = float(poisson_ratio)
    if not -1.0 < nu < 0.5:
        raise ValueError(f"poisson_ratio must be in (-1, 0.5), got {poisson_ratio!r}")
    pts, cells = _check_mesh(mesh)
    order = (2 if cells.shape[1] in (10, 20) else 1) if element_order is None else element_order
    if order not in (1, 2):
        raise ValueError(f"element_order must be 1 or 2, got {element_order!r}")
    fe, basis, new = _basis(pts, cells, order)
    table, xyz = _node_table(fe, basis, order)
    scale = float(np.ptp(pts, axis=0).max())

    def nodes(name, key):
        v = new[_group(mesh, name, key)]
        return _group_nodes(fe, v[v >= 0], order)

    clamped = nodes(clamped_group, "clamped_group") if clamped_group else np.zeros(0, int)
    if low_group is None and high_group is None:  # no cyclic faces: a part on its own
        low = high = np.zeros(0, dtype=np.int64)
    else:
        low, high = nodes(low_group, "low_group"), nodes(high_group, "high_group")
        low, high = (np.setdiff1d(g, clamped) for g in (low, high))
        low, high = _match(xyz, low, high, n_blades, scale)
    k, m = _assemble(basis, young, nu, rho)
    keep = np.setdiff1d(np.arange(basis.N), table[clamped].ravel())
    pos = np.full(basis.N, -1, dtype=np.int64)
    pos[keep] = np.arange(len(keep))
    axes = np.empty(basis.N, dtype=np.int64)
    axes[table.ravel()] = np.tile([0, 1, 2], len(table))
    where = np.empty((basis.N, 3))
    where[table.ravel()] = np.repeat(xyz, 3, axis=0)
    high_dofs = pos[table[high]].ravel()
    blade_cells = _blade_cells(mesh, fe, cells, blade_group, blade_radius)
    kb = mb = None
    blade_dofs = np.zeros(0, dtype=np.int64)
    if blade_cells is not None:
        kb, mb = _assemble(basis, young, nu, rho, elements=blade_cells)
        kb, mb = (scipy.sparse.csr_array(a[keep][:, keep]) for a in (kb, mb))
        touched = np.flatnonzero(np.asarray(abs(mb).sum(axis=0)).ravel() > 0)
        blade_dofs = np.setdiff1d(touched, high_dofs)
    return MeshSector(
        scipy.sparse.csr_array(k[keep][:, keep]),
        scipy.sparse.csr_array(m[keep][:, keep]),
        pos[table[low]].ravel(),
        high_dofs,
        blade_dofs,
        kb,
        mb,
        where[keep],
        axes[keep],
        n_blades,
    )


def _blade_cells(mesh, fe, cells, blade_group, blade_radius):
    if blade_group is not None and blade_radius is not None:
        raise ValueError("blade_group and blade_radius: give one of them, not both")
    if blade_group is not None:
        groups = getattr(mesh, "cell_groups", {}) or {}
        if blade_group not in groups:
            raise ValueError(
                f"blade_group {blade_group!r} is not a cell (volume) group of the mesh; its "
                f"cell groups: {sorted(groups)}"
            )
        idx = np.asarray(groups[blade_group], dtype=np.int64)
    elif blade_radius is not None:
        r = check_positive("blade_radius", blade_radius)
        pts = np.asarray(mesh.points, dtype=float)
        nv = VERTICES[cells.shape[1]]
        radius = np.hypot(pts[cells[:, :nv], 0], pts[cells[:, :nv], 1])
        idx = np.flatnonzero(np.all(radius >= r * (1 - 1e-9), axis=1))
    else:
        return None
    if idx.size == 0:
        raise ValueError("the blade (blade_group or blade_radius) holds no cells of the mesh")
    return idx


def annular_sector_mesh(
    inner: float,
    outer: float,
    thickness: float,
    n_blades: int,
    n_radial: int,
    n_circ: int,
    n_thick: int = 1,
    grading: float = 1.0,
    quadratic: bool = True,
    blade_radius: float | None = None,
    bricks: bool = False,
) -> MeshArrays:
    """A flat annular plate sector meshed with tetrahedra (a structured, conforming
    Kuhn split of (r, theta, z) bricks) or with the bricks themselves; the test and
    example geometry.

    Parameters
    ----------
    inner, outer, thickness : float
        Radii b < a and plate thickness h, m; the plate spans z in [0, h].
    n_blades : int
        The sector spans theta in [0, 2 pi / N].
    n_radial, n_circ, n_thick : int
        Bricks along r, theta, z.
    grading : float
        Ratio of the outermost to the innermost radial brick size.
    quadratic : bool
        10-node tetrahedra or 20-node bricks (midside nodes on straight edges), else
        4-node tetrahedra or 8-node bricks.
    blade_radius : float, optional
        Cells outside this radius form the cell group ``"blade"``.
    bricks : bool
        Hexahedra (VTK node order) instead of six tetrahedra per brick.

    Returns
    -------
    MeshArrays
        Node groups ``"low"`` (theta = 0), ``"high"`` (theta = 2 pi / N), ``"hub"``
        (r = b), ``"rim"`` (r = a); cell groups ``"disc"`` and ``"blade"``.
    """
    q = grading ** (1.0 / max(n_radial - 1, 1))
    steps = q ** np.arange(n_radial)
    r = inner + (outer - inner) * np.concatenate([[0.0], np.cumsum(steps)]) / steps.sum()
    th = np.linspace(0.0, 2.0 * np.pi / n_blades, n_circ + 1)
    z = np.linspace(0.0, thickness, n_thick + 1)
    R, T, Z = np.meshgrid(r, th, z, indexing="ij")
    pts = np.column_stack([(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), Z.ravel()])
    ids = np.arange(pts.shape[0]).reshape(R.shape)
    corner = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    paths = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        p, path = np.zeros(3, int), [0]
        for ax in perm:
            p[ax] = 1
            path.append(int(np.flatnonzero((corner == p).all(axis=1))[0]))
        paths.append(path)
    i, j, k = np.meshgrid(np.arange(n_radial), np.arange(n_circ), np.arange(n_thick), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    hexes = np.stack([ids[i + a, j + b, k + c] for a, b, c in corner], axis=1)
    if bricks:
        tets, brick, edges = hexes[:, [0, 4, 6, 2, 1, 5, 7, 3]], i, HEX_EDGES
    else:
        tets, brick, edges = np.concatenate([hexes[:, p] for p in paths]), np.tile(i, 6), TET_EDGES
    if quadratic:
        pts, tets = _midside(pts, tets, edges)
    groups = {
        "low": ids[:, 0, :].ravel(),
        "high": ids[:, -1, :].ravel(),
        "hub": ids[0, :, :].ravel(),
        "rim": ids[-1, :, :].ravel(),
    }
    if quadratic:
        groups = {g: _with_midside(v, tets, edges) for g, v in groups.items()}
    cut = np.inf if blade_radius is None else blade_radius
    in_blade = r[brick] >= cut * (1 - 1e-9)
    cell_groups = {"disc": np.flatnonzero(~in_blade), "blade": np.flatnonzero(in_blade)}
    return MeshArrays(pts, tets, groups, cell_groups, "annular_sector_mesh")


#: Edges of a tetrahedron in meshio/VTK order (the 10-node cell's nodes 4..9).
TET_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))

#: Edges of a hexahedron in meshio/VTK order (the 20-node cell's nodes 8..19).
HEX_EDGES = (
    (0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)
)  # fmt: skip


def _midside(pts: np.ndarray, cells: np.ndarray, edges=TET_EDGES):
    """Append a node at the middle of every edge: 10-node tetrahedra, 20-node bricks."""
    e = np.concatenate([np.sort(cells[:, [a, b]], axis=1) for a, b in edges])
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    mid = pts[uniq].mean(axis=1)
    extra = len(pts) + inv.reshape(len(edges), -1).T
    return np.vstack([pts, mid]), np.hstack([cells, extra])


def _with_midside(verts: np.ndarray, cells: np.ndarray, edges=TET_EDGES) -> np.ndarray:
    """A vertex group plus the midside nodes of cell edges between its vertices."""
    inside = np.zeros(int(cells.max()) + 1, dtype=bool)
    inside[verts] = True
    out = [verts]
    nv = 8 if len(edges) == len(HEX_EDGES) else 4
    for n, (a, b) in enumerate(edges):
        both = inside[cells[:, a]] & inside[cells[:, b]]
        out.append(cells[both, nv + n])
    return np.unique(np.concatenate(out))


_DERIVED = (
    "sector_stiffness",
    "sector_mass",
    "low_dofs",
    "high_dofs",
    "blade_dofs",
    "force_dofs",
    "response_dofs",
    "blade_mass_matrix",
    "blade_stiffness_matrix",
    "boundary_frame",
)


@register_model(
    "mesh_sector",
    kinds={
        "mesh": "mesh",
        "force_point": "floats",
        "response_point": "floats",
        "families": "ints",
        "target": "ints",
    },
    exclude=_DERIVED,
)
@dataclass(frozen=True, kw_only=True, eq=False)
class MeshSectorModel(CMMModel):
    r"""Component-mode mistuning model of a sector assembled from a tetrahedral or brick mesh.

    The sector is assembled by :func:`mesh_sector` (scikit-fem, 3-D elasticity, cyclic
    faces matched by rotation, Cartesian boundary frame), then reduced as
    :class:`~patopt.models.cmm.CMMModel` (sparse tuned modes per nodal diameter, MAC
    family tracking, static residuals, the blade's mistuning projected once).

    Parameters
    ----------
    mesh : MeshArrays or patopt.io.mesh.MeshData
        In a config, a mesh file name (``.msh`` or any meshio format, ``.cdb``).
    n_blades : int
    young_modulus, poisson_ratio, density : float
        Pa, -, kg/m^3.
    low_group, high_group, clamped_group : str
        Mesh groups: the two cyclic faces and the clamped nodes.
    blade_group, blade_radius : optional
        The mistuned blade: a cell group, or the cells at radius >= blade_radius (m);
        one of them is required.
    force_point : sequence of 3 float
        The engine-order force acts on the node nearest this point (m) ...
    force_direction : {"x", "y", "z"}
        ... in this direction (default "z", axial).
    response_point : sequence of 3 float, optional
        The blade response node (default the force node), same direction.
    element_order : {1, 2}, optional
        Linear or quadratic tetrahedra or bricks (default: from the file).
    loss_factor, mistuning, families, target, shift, residual
        As :class:`~patopt.models.cmm.CMMModel`.
    accurate_range : float
        Largest ``|deviation|`` treated as accurate, warned beyond (default
        ``SOLID_ACCURATE_RANGE``, 0.20: the range measured on solid blades).
    load_modes, shape_loads : int, optional
        Residual vectors of the blade's mistuning loads, as
        :class:`~patopt.models.cmm.CMMModel`: cantilevered blade modes (default 1 for
        stiffness mistuning) and blade shapes of the kept tuned modes (default 8 for
        stiffness mistuning, 0 for mass). A solid blade under stiffness mistuning needs
        the shape loads beyond about +-5 %: on the 720-DOF plate of
        ``tests/test_fe_mesh.py`` at +-20 % the AF error against the sparse reference
        is 1.7e-2 with ``shape_loads = 0`` and 1.3e-3 with the default
        (docs/guides/fe-user.md, "Accuracy").
    deviation_modes : int
        Cantilevered blade modes whose frequency deviations may be given one by one
        (default 1: every blade mode of blade j shifts by ``d[j]``); with ``m > 1``
        deviations of shape ``(B, N, m)`` (see :class:`~patopt.models.cmm.CMMModel`).
    """

    mesh: object
    young_modulus: float
    poisson_ratio: float
    density: float
    low_group: str
    high_group: str
    clamped_group: str
    force_point: object
    blade_group: str | None = None
    blade_radius: float | None = None
    force_direction: str = "z"
    response_point: object = None
    element_order: int | None = None
    accurate_range: float = SOLID_ACCURATE_RANGE
    sector_stiffness: object = None
    sector_mass: object = None
    low_dofs: object = None
    high_dofs: object = None
    blade_dofs: object = None
    force_dofs: object = None
    response_dofs: object = None

    def __post_init__(self) -> None:
        if self.blade_group is None and self.blade_radius is None:
            raise ValueError("blade_group must be given, or blade_radius (the mistuned blade)")
        sector = mesh_sector(
            self.mesh,
            n_blades=self.n_blades,
            young_modulus=self.young_modulus,
            poisson_ratio=self.poisson_ratio,
            density=self.density,
            low_group=self.low_group,
            high_group=self.high_group,
            clamped_group=self.clamped_group,
            element_order=self.element_order,
            blade_group=self.blade_group,
            blade_radius=self.blade_radius,
        )
        force = sector.nearest_dof("force_point", self.force_point, self.force_direction)
        resp_point = self.force_point if self.response_point is None else self.response_point
        resp = sector.nearest_dof("response_point", resp_point, self.force_direction)
        s = object.__setattr__
        s(self, "sector_stiffness", sector.stiffness)
        s(self, "sector_mass", sector.mass)
        s(self, "low_dofs", sector.low_dofs)
        s(self, "high_dofs", sector.high_dofs)
        s(self, "blade_dofs", sector.blade_dofs)
        s(self, "force_dofs", [force])
        s(self, "response_dofs", [resp])
        s(self, "blade_mass_matrix", sector.blade_mass)
        s(self, "blade_stiffness_matrix", sector.blade_stiffness)
        s(self, "boundary_frame", "cartesian")
        self._ops["mesh_sector"] = sector
        super().__post_init__()

    @property
    def assembled(self) -> MeshSector:
        """The assembled sector (matrices, DOF positions)."""
        return self._ops["mesh_sector"]
