"""Generate the example FE sector: a 2-D beam blade on a ring-disc segment.

The sector is what an FE code's cyclic-symmetry model gives: one sector's stiffness and
mass with both cyclic boundaries, written as Matrix Market files, plus the tuned
frequencies per nodal diameter and mode family as a CSV (what a cyclic modal analysis
reports). Usage::

    python studies/make_example_sector.py            # writes configs/sectors/
    python studies/make_example_sector.py --blade-elements 4 --out /tmp/s

Model (out-of-plane vibration, SI units):

* the disc rim is a straight-beam ring segment of ``ring_elements`` Euler-Bernoulli
  elements spanning one sector pitch ``2 pi R / N``; each ring node has three DOFs:
  axial deflection ``w``, bending slope ``dw/ds`` and twist ``dw/dr`` (torsion). The
  first node is the low cyclic boundary, the last the high one. The disc web below the
  rim is a distributed spring to ground on ``w`` and on the twist;
* the blade is a cantilever of ``blade_elements`` bending elements rooted at the middle
  ring node: its root deflection is the ring's ``w`` and its root slope the ring's twist
  (so blade bending loads the rim in torsion, which couples the blades);
* consistent mass matrices (non-diagonal, like a Craig-Bampton sector's).

DOF order: ring nodes (w, slope, twist) node by node, then blade nodes (w, slope) from
root to tip. The blade DOFs (all blade nodes above the root) carry the mistuning; the
blade tip ``w`` is forced and measured.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import scipy.io
import scipy.linalg
import scipy.sparse

# Steel blade 200 x 40 x 4 mm on a 300 mm radius steel rim, 26 sectors.
DEFAULTS = dict(
    n_blades=26,
    ring_elements=2,
    blade_elements=7,
    radius=0.30,
    blade_length=0.20,
    young=2.0e11,
    shear=7.7e10,
    density=7800.0,
    blade_section=(0.040, 0.004),
    ring_section=(0.030, 0.012),
    web_stiffness=4.0e6,
    web_twist_stiffness=2.0e3,
    blade_strips=1,
    chord_coupling=8.0,
)


def beam_element(length, ei, rho_a):
    """Euler-Bernoulli bending element, DOFs (w1, t1, w2, t2): stiffness and mass."""
    L = length
    k = (ei / L**3) * np.array(
        [
            [12, 6 * L, -12, 6 * L],
            [6 * L, 4 * L**2, -6 * L, 2 * L**2],
            [-12, -6 * L, 12, -6 * L],
            [6 * L, 2 * L**2, -6 * L, 4 * L**2],
        ]
    )
    m = (rho_a * L / 420.0) * np.array(
        [
            [156, 22 * L, 54, -13 * L],
            [22 * L, 4 * L**2, 13 * L, -3 * L**2],
            [54, 13 * L, 156, -22 * L],
            [-13 * L, -3 * L**2, -22 * L, 4 * L**2],
        ]
    )
    return k, m


class _Assembly:
    """COO triplets of an FE matrix: ``add(dofs, block)``, then dense or sparse."""

    def __init__(self):
        self.rows, self.cols, self.vals = [], [], []

    def add(self, dofs, block):
        dofs = np.asarray(dofs)
        block = np.asarray(block, dtype=float)
        self.rows.append(np.repeat(dofs, len(dofs)))
        self.cols.append(np.tile(dofs, len(dofs)))
        self.vals.append(block.ravel())

    def matrix(self, n, sparse):
        a = scipy.sparse.csr_array(
            (np.concatenate(self.vals), (np.concatenate(self.rows), np.concatenate(self.cols))),
            shape=(n, n),
        )
        return a if sparse else a.toarray()


def example_sector(sparse: bool = False, **overrides) -> dict:
    """Full sector matrices (with both cyclic boundaries) and their DOF lists.

    Parameters
    ----------
    sparse : bool
        Return the matrices as ``scipy.sparse.csr_array`` (for big sectors) instead of
        dense arrays.
    **overrides
        Any of :data:`DEFAULTS`; ``blade_strips`` > 1 makes the blade a grillage of
        parallel strips tied chordwise (``chord_coupling`` sets how far the first
        chordwise mode lies above the first bending one, as a squared-frequency ratio).

    Returns
    -------
    dict
        ``stiffness``, ``mass`` (shape (n, n), N/m and kg), ``blade_stiffness``
        and ``blade_mass`` (the blade's own element matrices, root DOFs included:
        what stiffness or mass mistuning scales; the rest of the sector, the disc, stays
        positive semi-definite), ``low_dofs``,
        ``high_dofs``, ``blade_dofs``, ``force_dofs``, ``response_dofs`` (lists of int,
        0-based) and ``n_blades``.
    """
    p = {**DEFAULTS, **overrides}
    nb, nr, ne = p["n_blades"], p["ring_elements"], p["blade_elements"]
    strips = int(p["blade_strips"])
    if nr % 2:
        raise ValueError("ring_elements must be even (the blade sits on the middle node)")
    if strips < 1:
        raise ValueError("blade_strips must be >= 1")
    n_ring = 3 * (nr + 1)
    n = n_ring + 2 * ne * strips
    K, M, Kb, Mb = _Assembly(), _Assembly(), _Assembly(), _Assembly()
    E, G, rho = p["young"], p["shear"], p["density"]
    # ring: bending (w, slope) and torsion (twist) elements
    b, h = p["ring_section"]
    area, i_bend = b * h, b * h**3 / 12.0
    j_tors = b * h**3 / 3.0 * (1 - 0.63 * h / b)
    i_polar = b * h * (b**2 + h**2) / 12.0
    le = 2 * np.pi * p["radius"] / nb / nr
    kb_, mb_ = beam_element(le, E * i_bend, rho * area)
    kt = G * j_tors / le * np.array([[1.0, -1.0], [-1.0, 1.0]])
    mt = rho * i_polar * le / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    for e in range(nr):
        a, c = 3 * e, 3 * (e + 1)
        bend = [a, a + 1, c, c + 1]
        K.add(bend, kb_)
        M.add(bend, mb_)
        tw = [a + 2, c + 2]
        K.add(tw, kt)
        M.add(tw, mt)
        for node, share in ((a, 0.5), (c, 0.5)):  # the web, per unit length of rim
            K.add([node], [[share * p["web_stiffness"] * le]])
            K.add([node + 2], [[share * p["web_twist_stiffness"] * le]])
    # blade: bending elements from the root (ring middle node: w, twist) to the tip; with
    # blade_strips > 1 the blade is a grillage of parallel strips (each 1/strips of the
    # section) whose nodes are tied chordwise by shear springs: a plate-like blade whose
    # first bending family is the single beam's and whose chordwise modes lie above it
    b, h = p["blade_section"]
    le_b = p["blade_length"] / ne
    ei, rho_a = E * b * h**3 / 12.0 / strips, rho * b * h / strips
    kb_, mb_ = beam_element(le_b, ei, rho_a)
    root = 3 * (nr // 2)
    for st in range(strips):
        first = n_ring + 2 * ne * st
        nodes = [(root, root + 2)] + [(first + 2 * i, first + 2 * i + 1) for i in range(ne)]
        for e in range(ne):
            dofs = [*nodes[e], *nodes[e + 1]]
            for a, add in ((K, kb_), (Kb, kb_), (M, mb_), (Mb, mb_)):
                a.add(dofs, add)
    if strips > 1:  # chordwise springs between neighbouring strips' deflections
        w_b = 1.875**2 * np.sqrt(ei / (rho_a * p["blade_length"] ** 4))
        k_c = p["chord_coupling"] * w_b**2 * rho_a * le_b * strips**2 / np.pi**2
        spring = k_c * np.array([[1.0, -1.0], [-1.0, 1.0]])
        for st in range(strips - 1):
            for i in range(ne):
                pair = [n_ring + 2 * ne * st + 2 * i, n_ring + 2 * ne * (st + 1) + 2 * i]
                K.add(pair, spring)
                Kb.add(pair, spring)
    tip = n_ring + 2 * (ne - 1)  # the tip deflection of the first strip
    return dict(
        n_blades=nb,
        stiffness=K.matrix(n, sparse),
        mass=M.matrix(n, sparse),
        blade_stiffness=Kb.matrix(n, sparse),
        blade_mass=Mb.matrix(n, sparse),
        low_dofs=[0, 1, 2],
        high_dofs=[n_ring - 3, n_ring - 2, n_ring - 1],
        blade_dofs=list(range(n_ring, n)),
        force_dofs=[tip],
        response_dofs=[tip],
    )


def example_model(mistuning: str = "mass", loss_factor: float = 0.003, **overrides):
    """The example sector as a ``patopt.CyclicModel`` (26 x 20 DOFs by default)."""
    import patopt

    s = example_sector(**overrides)
    keys = ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs")
    return patopt.CyclicModel.from_sector(
        s["stiffness"],
        s["mass"],
        n_blades=s["n_blades"],
        loss_factor=loss_factor,
        mistuning=mistuning,
        blade_stiffness_matrix=s["blade_stiffness"],
        blade_mass_matrix=s["blade_mass"],
        **{k: s[k] for k in keys},
    )


def tuned_frequencies(sector: dict, n_families: int) -> np.ndarray:
    """Tuned frequencies in Hz, shape (N//2 + 1, n_families), by the cyclic formula.

    Independent of patopt: the high boundary DOFs are replaced by ``e^{i theta}`` times
    the low ones (``theta = 2 pi n / N``) and the sector problem is solved per ND.
    """
    K, M = sector["stiffness"], sector["mass"]
    n = K.shape[0]
    low, high = sector["low_dofs"], sector["high_dofs"]
    keep = [i for i in range(n) if i not in high]
    nb = sector["n_blades"]
    out = []
    for nd in range(nb // 2 + 1):
        t = np.zeros((n, len(keep)), dtype=complex)
        t[keep, np.arange(len(keep))] = 1.0
        for lo, hi in zip(low, high):
            t[hi, keep.index(lo)] = np.exp(2j * np.pi * nd / nb)
        kk = t.conj().T @ K @ t
        mm = t.conj().T @ M @ t
        lam = scipy.linalg.eigh(kk, mm, eigvals_only=True)
        out.append(np.sqrt(lam[:n_families]) / (2 * np.pi))
    return np.array(out)


def write(out: Path, sector: dict, n_families: int = 4) -> None:
    out.mkdir(parents=True, exist_ok=True)
    comment = "example FE sector: 2-D beam blade on a ring-disc segment (make_example_sector.py)"
    matrices = (("K", "stiffness"), ("M", "mass"), ("Kb", "blade_stiffness"), ("Mb", "blade_mass"))
    for name, key in matrices:
        scipy.io.mmwrite(
            out / f"example_{name}.mtx",
            scipy.sparse.coo_array(sector[key]),
            comment=f"{comment}: {key}",
            symmetry="symmetric",
            precision=17,
        )
    freqs = tuned_frequencies(sector, n_families)
    lines = ["nodal_diameter,family,frequency"]
    for nd, row in enumerate(freqs):
        lines += [f"{nd},{f},{v:.6f}" for f, v in enumerate(row)]
    (out / "example_tuned.csv").write_text("\n".join(lines) + "\n")
    dofs = {
        k: sector[k]
        for k in ("low_dofs", "high_dofs", "blade_dofs", "force_dofs", "response_dofs", "n_blades")
    }
    (out / "example_dofs.json").write_text(json.dumps(dofs, indent=1) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "configs/sectors"))
    ap.add_argument("--blade-elements", type=int, default=DEFAULTS["blade_elements"])
    ap.add_argument("--ring-elements", type=int, default=DEFAULTS["ring_elements"])
    ap.add_argument("--n-blades", type=int, default=DEFAULTS["n_blades"])
    ap.add_argument("--blade-strips", type=int, default=DEFAULTS["blade_strips"])
    ap.add_argument("--web-stiffness", type=float, default=DEFAULTS["web_stiffness"])
    ap.add_argument(
        "--ring-thickness", type=float, default=DEFAULTS["ring_section"][1], help="rim, m"
    )
    args = ap.parse_args(argv)
    sector = example_sector(
        n_blades=args.n_blades,
        blade_elements=args.blade_elements,
        ring_elements=args.ring_elements,
        blade_strips=args.blade_strips,
        web_stiffness=args.web_stiffness,
        ring_section=(DEFAULTS["ring_section"][0], args.ring_thickness),
    )
    write(Path(args.out), sector)
    n = sector["stiffness"].shape[0] - len(sector["high_dofs"])
    print(f"wrote {args.out}: {args.n_blades} sectors x {n} DOFs")
    print(np.array2string(tuned_frequencies(sector, 4), precision=1, max_line_width=100))


if __name__ == "__main__":
    main()
