"""Exact AF sensitivities against central finite differences of the engine."""

import numpy as np
import pytest
from conftest import lumped, three_dof_sector

import patopt
from patopt.robustness.gradients import sensitivity


def central_differences(model, d, eos, h):
    """dAF/dd_j by central differences of forced_response, shape (N, n_eo)."""
    n = len(d)
    steps = np.eye(n) * h
    batch = np.concatenate([d + steps, d - steps])
    af = patopt.forced_response(model, batch, eos).amplification
    return (af[:n] - af[n:]) / (2 * h)


def _models(kind):
    disc = lumped(n=9, kc=0.02, kind=kind)
    return {
        "lumped": disc,
        "family": patopt.FamilyModel.from_cyclic(disc, calibrate=False),
        "cyclic": three_dof_sector(n=7, kind=kind),
    }


@pytest.mark.parametrize("kind", ["mass", "stiffness"])
@pytest.mark.parametrize("name", ["lumped", "family", "cyclic"])
@pytest.mark.parametrize("amplitude", [0.005, 0.05, 0.4])
def test_gradient_matches_central_differences(kind, name, amplitude):
    model = _models(kind)[name]
    rng = np.random.default_rng(np.random.SeedSequence([14, len(name), int(1e4 * amplitude)]))
    eos = [1, 2, 3]
    d = rng.uniform(-amplitude, amplitude, model.n_blades)
    sens = sensitivity(model, d, eos)
    assert sens.gradient.shape == (model.n_blades, 3)
    assert not sens.tied.any() and not sens.at_band_edge.any()
    fd = central_differences(model, d, eos, h=1e-5 * max(amplitude, 0.01))
    err = np.abs(sens.gradient - fd).max(axis=0) / np.abs(fd).max(axis=0)
    assert err.max() <= 1e-5, err
    res = patopt.forced_response(model, d, eos)
    np.testing.assert_allclose(sens.amplification, res.amplification)


def test_batch_shapes_and_single_eo():
    model = lumped(n=7, kc=0.05)
    rng = np.random.default_rng(np.random.SeedSequence(3))
    d = rng.uniform(-0.02, 0.02, (4, 7))
    batch = sensitivity(model, d, [2, 3])
    assert batch.gradient.shape == (4, 7, 2) and batch.tied.shape == (4, 2)
    one = sensitivity(model, d[1], 3)
    assert one.gradient.shape == (7,)
    np.testing.assert_allclose(one.gradient, batch.gradient[1, :, 1], rtol=1e-9)
    np.testing.assert_allclose(np.asarray(one), one.gradient)


def test_ties_on_the_tuned_disc_and_periodic_patterns():
    model = lumped(n=8, kc=0.05)
    tuned = sensitivity(model, np.zeros(8), [2, 3])
    assert tuned.tied.all()
    alternate = sensitivity(model, np.resize([0.05, -0.05], 8), [2])
    assert alternate.tied.all()
    # every blade is a rotation of another: the attained peak's gradient, rotated by
    # the peak blade, is the same for either tied choice (one-sided derivative)
    assert np.isfinite(tuned.gradient).all()


def test_calibrated_family_between_table_nodes():
    disc = lumped(n=9, kc=0.02)
    fam = patopt.FamilyModel.from_cyclic(disc, calibrate=True)
    grid = fam.calibration[0]
    # keep every deviation well inside one interval of the calibration table
    rng = np.random.default_rng(np.random.SeedSequence(5))
    cells = rng.integers(45, 60, 9)
    d = grid[cells] + (0.3 + 0.4 * rng.random(9)) * (grid[cells + 1] - grid[cells])
    h = 1e-7
    fd = central_differences(fam, d, [2], h)
    g = sensitivity(fam, d, [2]).gradient
    assert np.abs(g - fd).max() / np.abs(fd).max() <= 1e-5


def test_unsupported_model_names_itself():
    class Other:
        n_blades = 3

    from patopt.robustness.gradients import dynamic_system

    with pytest.raises(ValueError, match="Other"):
        dynamic_system(Other(), np.zeros((1, 3)), [1])


def test_public_name_is_the_function():
    import patopt.robustness.gradients  # noqa: F401  (importing the module must not shadow it)

    assert callable(patopt.sensitivity) and patopt.Sensitivity is not None


def test_cli_writes_csv_and_plot(tmp_path, capsys):
    import pandas as pd
    from conftest import ROOT

    from patopt.cli import main

    pats = tmp_path / "p.csv"
    pats.write_text("ramp," + ",".join(f"{-0.02 + 0.04 * j / 25:.6f}" for j in range(26)) + "\n")
    out = tmp_path / "out"
    cmd = ["sensitivity", str(ROOT / "configs" / "fan26.toml")]
    assert main(cmd + ["--deviations", str(pats), "--output", str(out)]) == 0
    table = pd.read_csv(out / "sensitivity.csv")
    assert len(table) == 26 * 3 and (out / "sensitivity.png").stat().st_size > 1000
    assert "ramp 3EO: AF" in capsys.readouterr().out
    assert main(cmd + ["--deviations", str(tmp_path / "missing.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]
