"""Exact AF sensitivities of rotating (Coriolis) models: the left-solve adjoint of the
non-symmetric ``K (1 + i eta) - w^2 M + i w Omega G(d)``, against central finite
differences of the engine (issue 19: correct or refused, never a wrong number)."""

import dataclasses

import numpy as np
import pytest
from conftest import ROOT

import patopt
from patopt.cli import main
from patopt.models import CoriolisDisc
from patopt.robustness import gradients
from patopt.robustness.gradients import sensitivity


def central_differences(model, d, eos, h, band=None):
    n = len(d)
    steps = np.eye(n) * h
    af = patopt.forced_response(model, np.concatenate([d + steps, d - steps]), eos, band=band)
    return (af.amplification[:n] - af.amplification[n:]) / (2 * h)


def _relative_error(grad, fd):
    return (np.abs(grad - fd).max(axis=0) / np.abs(fd).max(axis=0)).max()


@pytest.mark.parametrize(
    "mistuning, omega, amplitude, seed",
    [("mass", 250.0, 0.01, 1), ("mass", 600.0, 0.05, 2), ("stiffness", 100.0, 0.03, 3)],
)
def test_rotating_gradient_matches_central_differences(mistuning, omega, amplitude, seed):
    model = CoriolisDisc(mistuning=mistuning, omega_rotation=omega)
    assert model.rotating
    rng = np.random.default_rng(np.random.SeedSequence([19, seed]))
    d = rng.uniform(-amplitude, amplitude, model.n_blades)
    eos = [2, 5] if seed == 1 else [2]
    sens = sensitivity(model, d, eos)
    assert not sens.tied.any() and not sens.at_band_edge.any()
    fd = central_differences(model, d, eos, h=1e-5 * max(amplitude, 0.01))
    assert _relative_error(sens.gradient, fd) <= 1e-5
    np.testing.assert_allclose(
        sens.amplification, patopt.forced_response(model, d, eos).amplification
    )


def test_the_symmetric_adjoint_is_wrong_on_a_rotating_disc(monkeypatch):
    """The check can fail: without G (the old path) the gradient is far off."""
    model = CoriolisDisc(omega_rotation=250.0)
    d = np.random.default_rng(np.random.SeedSequence(7)).uniform(-0.02, 0.02, model.n_blades)
    fd = central_differences(model, d, [2], h=2e-7)
    real = gradients.dynamic_system

    def without_rotation(*args):
        return dataclasses.replace(real(*args), gyroscopic=None, dgyroscopic=None)

    monkeypatch.setattr(gradients, "dynamic_system", without_rotation)
    wrong = sensitivity(model, d, [2]).gradient
    assert _relative_error(wrong, fd) > 0.1


def test_rotation_zero_is_the_non_rotating_gradient():
    spinning = CoriolisDisc(omega_rotation=1e-9)
    still = CoriolisDisc(omega_rotation=0.0)
    d = np.random.default_rng(np.random.SeedSequence(8)).uniform(-0.02, 0.02, still.n_blades)
    np.testing.assert_allclose(
        sensitivity(spinning, d, [2]).gradient,
        sensitivity(still, d, [2]).gradient,
        rtol=1e-5,
        atol=1e-8,
    )


def test_cli_on_the_shipped_rotating_config(tmp_path):
    assert (
        main(["sensitivity", str(ROOT / "configs" / "coriolis24.toml"), "--output", str(tmp_path)])
        == 0
    )
    import json

    assert json.loads((tmp_path / "sensitivity.manifest.json").read_text())["complete"] is True
