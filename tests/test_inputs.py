"""Bad input gets a clear ValueError (API) or exit code 2 and one line (CLI)."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import ROOT, family, lumped

import patopt
from patopt.cli import main
from patopt.io.files import read_patterns

LUMPED = dict(
    n_blades=26,
    blade_mass=1.0,
    disc_mass=1.0,
    blade_stiffness=1.0,
    disc_stiffness=1.0,
    coupling_stiffness=0.05,
    loss_factor=0.003,
)


@pytest.mark.parametrize(
    "deviations,match",
    [
        (np.zeros(25), "26 values"),
        (np.zeros((2, 27)), "26 values"),
        (np.r_[np.nan, np.zeros(25)], "finite"),
        (np.r_[np.inf, np.zeros(25)], "finite"),
        (np.r_[-1.0, np.zeros(25)], "> -1"),
        (np.r_[-1.5, np.zeros(25)], "> -1"),
        (np.zeros((2, 2, 26)), "shape"),
        (["a"] * 26, "numbers"),
    ],
)
@pytest.mark.parametrize("make", [lumped, family])
def test_bad_deviations(make, deviations, match):
    with pytest.raises(ValueError, match=match):
        patopt.forced_response(make(), deviations, 3)


@pytest.mark.parametrize("engine_order", [[], 2.5, [3, "6"], None, True])
def test_bad_engine_orders(engine_order):
    with pytest.raises(ValueError, match="engine_order"):
        patopt.forced_response(lumped(), np.zeros(26), engine_order)


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("loss_factor", 0.0, "loss_factor must be > 0"),
        ("loss_factor", -0.01, "loss_factor must be > 0"),
        ("blade_mass", 0.0, "blade_mass must be > 0"),
        ("disc_mass", -1.0, "disc_mass must be > 0"),
        ("blade_stiffness", 0.0, "blade_stiffness"),
        ("disc_stiffness", float("nan"), "disc_stiffness must be finite"),
        ("coupling_stiffness", -0.1, "coupling_stiffness must be >= 0"),
        ("n_blades", 2, "n_blades must be >= 3"),
        ("n_blades", 26.0, "n_blades must be an integer"),
        ("mistuning", "both", "mistuning must be one of"),
    ],
)
def test_bad_lumped_parameters(key, value, match):
    with pytest.raises(ValueError, match=match):
        patopt.LumpedDisc(**{**LUMPED, key: value})


def test_bad_family_parameters():
    with pytest.raises(ValueError, match="14 values"):
        patopt.FamilyModel(n_blades=26, tuned_frequencies=np.ones(13), loss_factor=0.003)
    with pytest.raises(ValueError, match="tuned_frequencies must be finite and > 0"):
        patopt.FamilyModel(
            n_blades=26, tuned_frequencies=np.r_[0.0, np.ones(13)], loss_factor=0.003
        )
    with pytest.raises(ValueError, match="participation must be <= 1"):
        patopt.FamilyModel(
            n_blades=26,
            tuned_frequencies=np.ones(14),
            loss_factor=0.003,
            participation=np.full(14, 1.5),
        )
    with pytest.raises(ValueError, match="loss_factor"):
        patopt.FamilyModel(n_blades=26, tuned_frequencies=np.ones(14), loss_factor=0)


def test_bad_cyclic_parameters():
    good = dict(
        n_blades=6,
        sector_mass=np.eye(2),
        sector_stiffness=np.array([[1, -1], [-1, 3.0]]),
        sector_coupling=np.array([[0, 0], [0, -0.1]]),
        blade_dofs=[0],
        force_dofs=[0],
        response_dofs=[0],
        loss_factor=0.003,
    )
    patopt.CyclicModel(**good)
    with pytest.raises(ValueError, match="sector_mass must be positive definite"):
        patopt.CyclicModel(**{**good, "sector_mass": np.diag([1.0, 0.0])})
    with pytest.raises(ValueError, match="sector_stiffness must be symmetric"):
        patopt.CyclicModel(**{**good, "sector_stiffness": np.array([[1, -1], [0, 3.0]])})
    with pytest.raises(ValueError, match="force_dofs must be sector DOF indices"):
        patopt.CyclicModel(**{**good, "force_dofs": [2]})
    with pytest.raises(ValueError, match="positive definite"):
        patopt.CyclicModel(
            **{
                **good,
                "sector_stiffness": np.array([[1, -1], [-1, 1.0]]),
                "sector_coupling": np.zeros((2, 2)),
            }
        )


def test_band_without_a_resonance_is_rejected():
    model = lumped()
    w = model.tuned_family_frequencies()
    with pytest.raises(ValueError, match="no tuned resonance"):
        patopt.forced_response(model, np.zeros(26), 3, band=(w.max() * 1.1, w.max() * 1.2))
    with pytest.raises(ValueError, match="0 < low < high"):
        patopt.forced_response(model, np.zeros(26), 3, band=(1.0, 0.5))
    # an explicit band that holds the family gives the same answer as the default
    d = np.random.default_rng(0).uniform(-0.02, 0.02, 26)
    default = patopt.forced_response(model, d, 3)
    explicit = patopt.forced_response(model, d, 3, band=(0.95 * w.min(), 1.05 * w.max()))
    assert explicit.amplification == pytest.approx(default.amplification, rel=1e-6)


@pytest.mark.parametrize(
    "text,match",
    [
        ("1,2,3\n", "expected 26 deviations"),
        (",".join(["x"] * 26) + "\n", "must be numbers"),
        ("# only a comment\n\n", "holds no pattern"),
    ],
)
def test_malformed_csv(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        read_patterns(p, 26)


def test_csv_with_names_and_comments(tmp_path):
    p = tmp_path / "ok.csv"
    p.write_text("# header\nmine," + ",".join(["0.01"] * 26) + "\n" + ",".join(["0"] * 26) + "\n")
    names, d = read_patterns(p, 26)
    assert names == ["mine", "pattern_1"]
    assert d.shape == (2, 26) and d[0, 0] == 0.01


# -- CLI ---------------------------------------------------------------------------

GOOD = textwrap.dedent(
    """
    [model]
    type = "lumped"
    n_blades = 26
    blade_mass = 1.0
    disc_mass = 1.0
    blade_stiffness = 1.0
    disc_stiffness = 1.0
    coupling_stiffness = 0.02
    loss_factor = 0.003

    [excitation]
    engine_orders = [3, 6]
    """
)


def test_cli_evaluate_writes_json(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(GOOD)
    out = tmp_path / "r.json"
    rc = main(
        [
            "evaluate",
            str(cfg),
            "--deviations",
            str(ROOT / "configs/quickstart_patterns.csv"),
            "--json",
            str(out),
        ]
    )
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["engine_orders"] == [3, 6]
    names = [p["name"] for p in data["patterns"]]
    assert names[0] == "tuned"
    assert data["patterns"][0]["amplification"]["3"] == pytest.approx(1.0, abs=1e-9)
    d = np.array(data["patterns"][1]["deviations"])
    direct = patopt.forced_response(lumped(26, 0.02), d, [3, 6]).amplification
    assert data["patterns"][1]["amplification"]["6"] == pytest.approx(direct[1], rel=1e-12)
    assert "AF 3EO" in capsys.readouterr().out


BAD_CONFIGS = [
    (
        GOOD.replace("loss_factor = 0.003", "loss_factor = 0.003\ncolour = 1"),
        "[model] colour: unknown key",
    ),
    (GOOD.replace("n_blades = 26", 'n_blades = "26"'), "[model] n_blades: must be an integer"),
    (
        GOOD.replace("loss_factor = 0.003", "loss_factor = -0.003"),
        "[model] loss_factor: must be > 0",
    ),
    (GOOD.replace("n_blades = 26", "n_blades = 2"), "[model] n_blades: must be >= 3"),
    (GOOD.replace('type = "lumped"', 'type = "fe"'), "[model] type: got 'fe'"),
    (GOOD.replace("engine_orders = [3, 6]", "engine_orders = []"), "[excitation] engine_orders"),
    (GOOD.replace("engine_orders = [3, 6]", "engine_orders = [3.5]"), "[excitation] engine_orders"),
    (
        GOOD.replace("engine_orders = [3, 6]", "engine_orders = [3]\nband = [5.0, 6.0]"),
        "no tuned resonance",
    ),
    (GOOD.replace("disc_mass = 1.0\n", ""), "[model] disc_mass: missing"),
    (GOOD + "\n[nonsense]\nx = 1\n", "[nonsense]: unknown section"),
    ("[model\n", "not valid TOML"),
]


@pytest.mark.parametrize("text,match", BAD_CONFIGS)
def test_cli_bad_config_exits_2_with_one_line(tmp_path, capsys, text, match):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    rc = main(["evaluate", str(cfg)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.startswith("patopt: error:")
    assert match in err


def test_cli_subprocess_no_traceback(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(GOOD)
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "patopt.cli", "evaluate", str(cfg), "--deviations", str(bad)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "expected 26 deviations" in proc.stderr
    helped = subprocess.run(
        [sys.executable, "-m", "patopt.cli", "evaluate", "--help"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert helped.returncode == 0 and "--deviations" in helped.stdout and "--json" in helped.stdout


def test_shipped_configs_load():
    from patopt.config import load_config

    for name in ("fan26.toml", "quickstart.toml", "family26.toml"):
        cfg = load_config(ROOT / "configs" / name)
        assert cfg.model.n_blades == 26 and cfg.engine_orders


def test_cyclic_and_family_configs_read_matrix_files(tmp_path):
    """A user's FE sector as .npy/.csv files gives the same AF as the built-in model."""
    from patopt.config import load_config

    disc = lumped(26, 0.05)
    cyc = disc.cyclic
    np.save(tmp_path / "M0.npy", cyc.sector_mass)
    np.savetxt(tmp_path / "K0.csv", cyc.sector_stiffness, delimiter=",")
    np.save(tmp_path / "K1.npy", cyc.sector_coupling)
    np.save(tmp_path / "Kb.npy", cyc.blade_stiffness_matrix)
    np.save(tmp_path / "Mb.npy", cyc.blade_mass_matrix)
    cfg = tmp_path / "cyclic.toml"
    cfg.write_text(
        textwrap.dedent("""
        [model]
        type = "cyclic"
        n_blades = 26
        sector_mass = "M0.npy"
        sector_stiffness = "K0.csv"
        sector_coupling = "K1.npy"
        blade_mass_matrix = "Mb.npy"
        blade_stiffness_matrix = "Kb.npy"
        blade_dofs = [0]
        force_dofs = [0]
        response_dofs = [0]
        loss_factor = 0.003

        [excitation]
        engine_orders = [3, 13]
    """)
    )
    model = load_config(cfg).model
    d = np.random.default_rng(1).uniform(-0.05, 0.05, (4, 26))
    np.testing.assert_allclose(
        patopt.forced_response(model, d, [3, 13]).amplification,
        patopt.forced_response(disc, d, [3, 13]).amplification,
        rtol=1e-12,
    )
    np.savetxt(tmp_path / "freqs.csv", disc.tuned_family_frequencies(), delimiter=",")
    fam = tmp_path / "family.toml"
    fam.write_text(
        textwrap.dedent("""
        [model]
        type = "family"
        n_blades = 26
        tuned_frequencies = "freqs.csv"
        loss_factor = 0.003

        [excitation]
        engine_orders = [3]
    """)
    )
    fm = load_config(fam).model
    np.testing.assert_allclose(fm.tuned_frequencies, disc.tuned_family_frequencies())
    cfg.write_text(cfg.read_text().replace('"K1.npy"', '"missing.npy"'))
    rc = main(["evaluate", str(cfg)])
    assert rc == 2
