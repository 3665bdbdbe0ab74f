"""CMM accuracy on a 3-D solid sector under +-20 % stiffness mistuning (issue 22): the
kept-mode blade-shape loads (``shape_loads``) against the sparse exact reference."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("skfem", reason='the mesh path needs the "mesh" extra (scikit-fem)')
pytest.importorskip("meshio", reason='the mesh path needs the "mesh" extra (meshio)')

import dataclasses  # noqa: E402

import patopt  # noqa: E402
from patopt.testing import plate_sector, sparse_reference  # noqa: E402

N_BLADES = 16


@pytest.fixture(scope="module")
def plate():
    """A 16-sector annular steel plate (6 x 1 x 1 graded bricks in 10-node tetrahedra,
    324 sector DOFs, 3,456 disc DOFs), its outer ring (r >= 0.18 m) the blade, stiffness
    mistuned; one +-20 % pattern at EO 1, the AF searched in +-30 % around the tuned
    family-0 ND-1 frequency; the sparse reference AF computed once."""
    model = plate_sector(N_BLADES, 6, 1)
    rng = np.random.default_rng(np.random.SeedSequence([1, N_BLADES, 6]))
    d = rng.uniform(-0.2, 0.2, (2, N_BLADES))[1]
    f = model.family_table()[1, 0]
    band = (0.7 * f, 1.3 * f)
    ref = sparse_reference(model, d, 1, band=band, details=True)
    assert ref["confirm_error"] < 1e-6  # the reference's own check
    return model, d, band, ref["amplification"]


def _error(model, d, band, ref):
    af = patopt.forced_response(model, d, 1, band=band).amplification.item()
    return abs(af / ref - 1)


def test_stiffness_mistuning_at_20_percent_within_1_percent(plate):
    """The default (8 blade-shape loads for stiffness mistuning) within 1 % of the sparse
    reference (measured 1.7e-3); the previous default (``shape_loads = 0``: the force
    and one cantilevered-mode load only) misses on the same pattern (measured 2.1e-2),
    so the test can fail."""
    model, d, band, ref = plate
    assert model.shape_loads == 8
    assert _error(model, d, band, ref) <= 1e-2
    old = dataclasses.replace(model, shape_loads=0)
    assert old.n_reduced < model.n_reduced
    assert _error(old, d, band, ref) > 1e-2


def test_shape_loads_cost_one_vector_per_nd_each(plate):
    """Each blade-shape load adds one Ritz vector per ND: the reduced size grows by about
    N per load (never beyond it), whatever the mesh; mass mistuning keeps none."""
    model, *_ = plate
    sizes = [dataclasses.replace(model, shape_loads=k).n_reduced for k in (0, 2, 4)]
    assert 0 < sizes[1] - sizes[0] <= 2 * N_BLADES and 0 < sizes[2] - sizes[1] <= 2 * N_BLADES
    mass = dataclasses.replace(model, mistuning="mass", shape_loads=None, load_modes=None)
    assert mass.shape_loads == 0
    with pytest.raises(ValueError, match="shape_loads"):
        dataclasses.replace(model, shape_loads=-1)
