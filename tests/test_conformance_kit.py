"""The public conformance kit (:mod:`patopt.testing`): every model passes it, and it
catches models that break an invariant."""

from dataclasses import dataclass

import numpy as np
import pytest
from conftest import ROOT, family, lumped, three_dof_sector

import patopt
from patopt.engine.modal import ModalSystem
from patopt.testing import CHECKS, check_model

MODELS = {
    "lumped-mass": lambda: lumped(12, 0.05, "mass"),
    "lumped-stiffness": lambda: lumped(7, 0.05, "stiffness"),
    "cyclic3-mass": lambda: three_dof_sector(7, "mass"),
    "cyclic3-stiffness": lambda: three_dof_sector(7, "stiffness"),
    "family-mass": lambda: family(12, "mass"),
    "family-stiffness": lambda: family(11, "stiffness"),
    "family-from-cyclic": lambda: patopt.FamilyModel.from_cyclic(lumped(12, 0.05, "mass")),
    "fan-default": lambda: patopt.load_config(ROOT / "configs" / "fan26.toml").model,
}


@pytest.mark.parametrize("name", list(MODELS))
def test_every_model_conforms(name):
    report = check_model(MODELS[name](), amplitude=0.3, seed=3)
    assert report == {c: "passed" for c in CHECKS}


@dataclass(frozen=True, kw_only=True, eq=False)
class _ShiftedPoles(patopt.LumpedDisc):
    """A broken model: its modal system's poles are 1e-5 too high."""

    def modal_system(self, deviations, engine_orders, blade_vectors=False):
        ms = super().modal_system(deviations, engine_orders, blade_vectors)
        return ModalSystem(**{**ms.__dict__, "poles": ms.poles * (1 + 1e-5)})


@dataclass(frozen=True, kw_only=True, eq=False)
class _SlotZeroForce(patopt.LumpedDisc):
    """A broken model: slot 0 is forced 10 % harder (not cyclically symmetric)."""

    def modal_system(self, deviations, engine_orders, blade_vectors=False):
        lam, modes = self._eig(np.asarray(deviations, dtype=float))
        f = self._force(np.asarray(engine_orders))
        f[0] *= 1.1
        mt = np.swapaxes(modes, 1, 2)
        mf = (mt @ f.real) + 1j * (mt @ f.imag)
        return ModalSystem(
            poles=lam + 1j * lam * self.loss_factor,
            response=np.ascontiguousarray(self._response(modes)),
            modal_force=np.ascontiguousarray(mf),
            variable="w2",
            band_modes=self._family_modes(),
            loss_factor=self.loss_factor,
        )


def _kw(n=12):
    return dict(
        n_blades=n,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=0.05,
        loss_factor=0.003,
    )


def test_kit_catches_wrong_poles():
    with pytest.raises(AssertionError, match="'modal'"):
        check_model(_ShiftedPoles(**_kw()), checks=("modal",))


def test_kit_catches_broken_rotation_symmetry():
    with pytest.raises(AssertionError, match="'rotation'"):
        check_model(_SlotZeroForce(**_kw()), checks=("rotation",), amplitude=0.1)


def test_kit_tags_a_model_without_reflection_symmetry():
    """An asymmetric sector coupling: reflecting the order is not the negated EO."""
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    model = patopt.CyclicModel(
        n_blades=9,
        sector_mass=a @ a.T + 3 * np.eye(3),
        sector_stiffness=b @ b.T + 18 * np.eye(3),
        sector_coupling=0.3 * rng.normal(size=(3, 3)),
        blade_dofs=[0, 1],
        force_dofs=[0],
        response_dofs=[0, 1],
        loss_factor=0.003,
        mistuning="stiffness",
    )
    band = (
        0.5 * model.tuned_family_frequencies().min(),
        3 * model.tuned_family_frequencies().max(),
    )
    assert model.symmetries() == frozenset({"rotation"})
    report = check_model(model, amplitude=0.1, band=band, checks=("reversal", "rotation"))
    assert report["reversal"].startswith("not a symmetry")
    assert all(v == "passed" for k, v in report.items() if k != "reversal")
    # and the tag is right: reversal with negated EO really changes the AF here
    d = rng.uniform(-0.1, 0.1, 9)
    x = patopt.forced_response(model, d, [1, 2], band=band).amplification
    y = patopt.forced_response(model, d[::-1], [-1, -2], band=band).amplification
    assert np.abs(x / y - 1).max() > 1e-3


def test_unknown_check_is_an_error():
    with pytest.raises(ValueError, match="checks must be among"):
        check_model(lumped(7), checks=("nonsense",))
