"""Sector meshes from files: any ``meshio``-readable mesh (gmsh ``.msh`` and others) or an
ANSYS archive (``.cdb``, through ``ansys-mapdl-reader``'s ``Archive``).

Only reading happens here: nodes, the solid cells and the named groups. Assembling the
sector stiffness and mass is a model concern (:mod:`patopt.models.mesh`). Needs the
optional extras: ``pip install "patopt[mesh]"`` (scikit-fem, meshio) and, for ``.cdb``
archives, ``pip install "patopt[fe]"`` (ansys-mapdl-reader).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from patopt.errors import ConfigError

__all__ = ["MeshData", "read_mesh", "write_mesh", "MESH_SUFFIXES"]

#: Solid cell types read, meshio names -> nodes per cell (VTK / meshio node order).
SOLID_CELLS = {"tetra": 4, "tetra10": 10, "hexahedron": 8, "hexahedron20": 20}

#: Other 3-D meshio cell types: refused by name (wedges, pyramids, 27-node bricks, ...).
OTHER_SOLIDS = (
    "wedge", "wedge12", "wedge15", "wedge18", "pyramid", "pyramid13", "pyramid14",
    "hexahedron24", "hexahedron27", "tetra20", "tetra35", "tetra56",
)  # fmt: skip

#: File suffixes of :func:`read_mesh` beyond what meshio reads itself.
MESH_SUFFIXES = (".msh", ".vtu", ".vtk", ".inp", ".med", ".xdmf", ".mesh", ".cdb")

#: ANSYS element types read from a ``.cdb`` (solid tetrahedra; 20-node SOLID186 /
#: SOLID95 bricks collapsed to tetrahedra are read too).
ANSYS_TETS = {"SOLID187": 10, "SOLID92": 10, "SOLID285": 4, "SOLID72": 4}

#: ANSYS bricks read from a ``.cdb`` (8-node also in the prism form K = L, O = P, read
#: as a collapsed brick); their other degenerate forms (pyramids, 8-node tetrahedra,
#: 20-node prisms and pyramids) are refused.
ANSYS_BRICKS = {"SOLID185": 8, "SOLID45": 8, "SOLID186": 20, "SOLID95": 20}


@dataclass(frozen=True, eq=False)
class MeshData:
    """One sector's solid mesh as read from a file.

    Attributes
    ----------
    points : ndarray, shape (n_nodes, 3)
        Node coordinates, in the file's unit of length (SI: m).
    cells : ndarray of int, shape (n_cells, 4), (n_cells, 10), (n_cells, 8) or (n_cells, 20)
        Tetrahedra or bricks (hexahedra), node indices in meshio/VTK order: the
        vertices, then the edge midpoints.
    node_groups : dict of str to ndarray of int
        Named node sets (physical groups of any dimension, node components).
    cell_groups : dict of str to ndarray of int
        Named sets of the solid cells (volume physical groups, element components).
    source : str
        The file it came from (for messages).
    """

    points: np.ndarray
    cells: np.ndarray
    node_groups: dict = field(default_factory=dict)
    cell_groups: dict = field(default_factory=dict)
    source: str = ""

    @property
    def order(self) -> int:
        """Geometric order of the cells: 1 (4- and 8-node) or 2 (10- and 20-node cells)."""
        return 2 if self.cells.shape[1] in (10, 20) else 1

    def group_names(self) -> list:
        return sorted(set(self.node_groups) | set(self.cell_groups))


def read_mesh(path, where: str = "mesh") -> MeshData:
    """Read a sector mesh: nodes, solid cells (tetrahedra or bricks) and named groups.

    Parameters
    ----------
    path : str or Path
        A meshio-readable file (gmsh ``.msh`` 2.2/4.1 with physical groups, ``.vtu``,
        Abaqus ``.inp``, ...) or an ANSYS archive ``.cdb``.
    where : str
        Where the name came from, for error messages (``"[model] mesh"``).

    Returns
    -------
    MeshData
    """
    path = Path(path)
    if path.suffix.lower() == ".cdb":
        return _read_archive(path, where)
    try:
        import meshio
    except ImportError:
        raise ConfigError(
            f'{where}: reading meshes needs meshio and scikit-fem: pip install "patopt[mesh]"'
        ) from None
    try:
        m = meshio.read(path)
    except Exception as exc:  # meshio raises many kinds (ReadError, ValueError, KeyError)
        raise ConfigError(f"{where}: cannot read mesh {path.name!r}: {exc}") from None
    return _from_meshio(m, path.name, where)


def write_mesh(path, mesh, binary: bool = False) -> None:
    """Write a sector mesh as a gmsh 2.2 ``.msh`` file with named physical groups.

    Parameters
    ----------
    path : str or Path
    mesh : MeshData or patopt.models.mesh.MeshArrays
        Its cell groups must split the cells into disjoint sets (each becomes a volume
        physical group); its node groups become physical point groups.
    binary : bool
        Binary gmsh (smaller) instead of text.
    """
    import meshio

    width = np.asarray(mesh.cells).shape[1]
    kind = {n: name for name, n in SOLID_CELLS.items()}[width]
    cells, phys, fields = [], [], {}
    owner = np.full(len(mesh.cells), -1)
    for tag, (gname, idx) in enumerate(sorted(mesh.cell_groups.items()), start=1):
        if np.any(owner[idx] >= 0):
            raise ValueError(f"cell group {gname!r} overlaps another; they must be disjoint")
        owner[idx] = tag
        fields[gname] = np.array([tag, 3])
    if np.any(owner < 0):
        raise ValueError("every cell must be in one cell group")
    for tag in (int(v[0]) for v in fields.values()):
        block = np.asarray(mesh.cells)[owner == tag]
        if len(block):
            cells.append((kind, block))
            phys.append(np.full(len(block), tag))
    for tag, (gname, idx) in enumerate(sorted(mesh.node_groups.items()), start=len(fields) + 1):
        cells.append(("vertex", np.asarray(idx, dtype=np.int64)[:, None]))
        phys.append(np.full(len(idx), tag))
        fields[gname] = np.array([tag, 0])
    out = meshio.Mesh(
        np.asarray(mesh.points, dtype=float),
        cells,
        cell_data={"gmsh:physical": phys, "gmsh:geometrical": phys},
        field_data=fields,
    )
    meshio.write(str(path), out, file_format="gmsh22", binary=binary)


def _from_meshio(m, name: str, where: str) -> MeshData:
    points = np.asarray(m.points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ConfigError(f"{where}: {name!r} must be a 3-D mesh, got points {points.shape}")
    solid = [i for i, b in enumerate(m.cells) if b.type in SOLID_CELLS]
    kinds = sorted({m.cells[i].type for i in solid})
    other = sorted({b.type for b in m.cells if b.type in OTHER_SOLIDS})
    if other or not solid:
        found = sorted({b.type for b in m.cells})
        raise ConfigError(
            f"{where}: {name!r} has {'cells ' + str(other) if other else 'no solid cells'} "
            f"(found {found}); allowed solid cells: {', '.join(SOLID_CELLS)}"
        )
    if len(kinds) > 1:
        raise ConfigError(
            f"{where}: {name!r} mixes {kinds}; use one kind of solid cell "
            f"({', '.join(SOLID_CELLS)})"
        )
    cells = np.concatenate([np.asarray(m.cells[i].data, dtype=np.int64) for i in solid])
    offsets = {}
    start = 0
    for i in solid:
        offsets[i] = start
        start += len(m.cells[i].data)
    node_groups, cell_groups = {}, {}
    for gname, per_block in _cell_sets(m).items():
        nodes, cells_in = [], []
        for i, idx in enumerate(per_block):
            if idx is None or len(idx) == 0:
                continue
            idx = np.asarray(idx, dtype=np.int64)
            nodes.append(np.asarray(m.cells[i].data)[idx].ravel())
            if i in offsets:
                cells_in.append(offsets[i] + idx)
        if nodes:
            node_groups[gname] = np.unique(np.concatenate(nodes))
        if cells_in:
            cell_groups[gname] = np.unique(np.concatenate(cells_in))
    for gname, idx in (getattr(m, "point_sets", None) or {}).items():
        node_groups[gname] = np.unique(np.asarray(idx, dtype=np.int64))
    return MeshData(points, cells, node_groups, cell_groups, name)


def _cell_sets(m) -> dict:
    """Named cell sets per cell block: meshio's ``cell_sets``, else gmsh physical tags
    (``cell_data["gmsh:physical"]`` with names from ``field_data``)."""
    sets = {k: list(v) for k, v in (getattr(m, "cell_sets", None) or {}).items()}
    tags = m.cell_data.get("gmsh:physical") if m.cell_data else None
    if tags is None:
        return sets
    for gname, (tag, _dim) in (m.field_data or {}).items():
        if gname in sets:
            continue
        sets[gname] = [np.flatnonzero(np.asarray(t) == tag) for t in tags]
    return sets


def _read_archive(path: Path, where: str) -> MeshData:
    """An ANSYS archive: nodes, solid tetrahedra or bricks, node and element components."""
    try:
        from ansys.mapdl.reader import Archive
    except ImportError:
        raise ConfigError(
            f"{where}: reading ANSYS .cdb archives needs ansys-mapdl-reader: "
            'pip install "patopt[fe]"'
        ) from None
    try:
        arch = Archive(str(path), parse_vtk=False)
    except Exception as exc:  # the reader raises many kinds on a malformed file
        raise ConfigError(f"{where}: cannot read ANSYS archive {path.name!r}: {exc}") from None
    nnum = np.asarray(arch.nnum, dtype=np.int64)
    points = np.asarray(arch.nodes, dtype=float)[:, :3]
    index = {int(n): i for i, n in enumerate(nnum)}
    etypes = {int(k): int(v) for k, v in np.asarray(arch.ekey, dtype=np.int64).reshape(-1, 2)}
    cells, enums, refused = [], [], set()
    for e in arch.elem:
        e = np.asarray(e, dtype=np.int64)
        # the reader's element record: material, element type number, real, section,
        # coordinate system, birth/death, solid model reference, shape, element number,
        # then (from field 10) the nodes
        ansys_type = etypes.get(int(e[1]), 0)
        nodes = [index.get(int(n), -1) for n in e[10:] if n > 0]
        cell, shape = _ansys_cell(nodes)
        if cell is None:
            refused.add(f"SOLID{ansys_type}" + (f" ({shape})" if shape else ""))
            continue
        cells.append(cell)
        enums.append(int(e[8]))
    if refused or not cells:
        raise ConfigError(
            f"{where}: {path.name!r} has elements of ANSYS types {sorted(refused)} that "
            "patopt does not assemble; supported: 10- or 4-node tetrahedra (SOLID187, "
            "SOLID92, SOLID285, SOLID72, SOLID186/95 degenerated to tetrahedra) and bricks "
            "(8-node SOLID185/SOLID45, also in the prism form K = L, O = P; 20-node "
            "SOLID186/SOLID95)"
        )
    sizes = {len(c) for c in cells}
    if len(sizes) > 1:
        raise ConfigError(
            f"{where}: {path.name!r} mixes cells of {sorted(sizes)} nodes; use one kind "
            "(4- or 10-node tetrahedra, 8- or 20-node bricks)"
        )
    cells = np.array(cells, dtype=np.int64)
    node_groups = {
        str(k): np.unique([index[int(n)] for n in v if int(n) in index])
        for k, v in (arch.node_components or {}).items()
    }
    epos = {n: i for i, n in enumerate(enums)}
    cell_groups = {
        str(k): np.unique([epos[int(n)] for n in v if int(n) in epos])
        for k, v in (arch.element_components or {}).items()
    }
    return MeshData(points, cells, node_groups, cell_groups, path.name)


def _ansys_cell(nodes: list):
    """Node list of one ANSYS solid element -> (cell in VTK order or None, shape name).

    Tetrahedra (4, 10 nodes; a 20-node brick degenerated to a tetrahedron), bricks (8
    nodes, or the prism form K = L, O = P read as a collapsed brick; 20 nodes, all
    distinct). Anything else gives None and the name of its shape.
    """
    if not nodes or min(nodes) < 0:
        return None, "missing nodes"
    distinct = len(set(nodes))
    if len(nodes) in (4, 10) and distinct == len(nodes):
        return nodes, ""  # SOLID187: I J K L, then M N O P Q R = IJ JK KI IL JL KL
    if len(nodes) == 8:  # SOLID185: I J K L (bottom), M N O P (top), as VTK
        if distinct == 8:
            return nodes, ""
        prism = nodes[2] == nodes[3] and nodes[6] == nodes[7] and distinct == 6
        return (nodes, "") if prism else (None, "degenerated 8-node brick")
    if len(nodes) == 20:
        if distinct == 20:  # SOLID186: corners, then IJ JK KL LI, MN NO OP PM, IM JN KO LP
            return nodes, ""
        if nodes[2] == nodes[3] and len(set(nodes[4:8])) == 1:
            # SOLID186/95 degenerated tetrahedron: K = L, M = N = O = P (ANSYS manual)
            i, j, k, l_ = nodes[0], nodes[1], nodes[2], nodes[4]
            ij, jk, ki = nodes[8], nodes[9], nodes[11]
            il, jl, kl = nodes[16], nodes[17], nodes[18]
            return [i, j, k, l_, ij, jk, ki, il, jl, kl], ""
        return None, "degenerated 20-node brick (prism or pyramid)"
    return None, f"{len(nodes)} nodes"
