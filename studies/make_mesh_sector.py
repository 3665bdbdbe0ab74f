"""Generate the shipped example mesh: one sector of a flat annular steel plate.

A 24-sector flat annular disc (outer radius 300 mm, inner 30 mm, 6 mm thick: the
geometry of the Leissa check, b/a = 0.1, h/a = 0.02), clamped at the inner radius,
meshed with 10-node tetrahedra (a structured Kuhn split of r-theta-z bricks, graded
towards the hub, :func:`patopt.models.mesh.annular_sector_mesh`) and written as a gmsh
2.2 file with physical groups:

* ``low``, ``high``: the cyclic faces (theta = 0 and 15 degrees; physical points);
* ``hub``: the clamped inner radius; ``rim``: the outer radius;
* ``disc`` and ``blade``: the volume groups, ``blade`` the ring outside 60 % of the
  radius (it carries the mistuning of ``configs/fe_mesh.toml``).

Usage::

    python studies/make_mesh_sector.py                  # writes configs/mesh/plate24.msh
    python studies/make_mesh_sector.py --radial 12 --circ 3 --out /tmp/fine.msh
"""

from __future__ import annotations

import argparse
from pathlib import Path

from patopt.io.mesh import write_mesh
from patopt.models.mesh import annular_sector_mesh

ROOT = Path(__file__).resolve().parent.parent

#: Geometry (m) and mesh of the shipped sector.
DEFAULTS = dict(
    inner=0.03,
    outer=0.3,
    thickness=0.006,
    n_blades=24,
    radial=8,
    circ=2,
    thick=1,
    grading=3.0,
    blade_radius=0.18,
)


def make(out: Path, **kw) -> Path:
    """Write the mesh to ``out``; returns the path."""
    p = {**DEFAULTS, **kw}
    mesh = annular_sector_mesh(
        p["inner"],
        p["outer"],
        p["thickness"],
        p["n_blades"],
        p["radial"],
        p["circ"],
        p["thick"],
        grading=p["grading"],
        quadratic=True,
        blade_radius=p["blade_radius"],
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    write_mesh(out, mesh)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "configs" / "mesh" / "plate24.msh")
    ap.add_argument("--radial", type=int, default=DEFAULTS["radial"])
    ap.add_argument("--circ", type=int, default=DEFAULTS["circ"])
    ap.add_argument("--thick", type=int, default=DEFAULTS["thick"])
    a = ap.parse_args(argv)
    path = make(a.out, radial=a.radial, circ=a.circ, thick=a.thick)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
