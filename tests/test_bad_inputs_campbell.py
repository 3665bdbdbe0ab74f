"""Bad inputs to ``patopt campbell``, table-driven: each case exits 2 with one line
``patopt: error: ...`` naming the option, key or file, before any eigenproblem, and
writes nothing. Then the output set a good run writes (manifest last, CSV through the
csv module)."""

from __future__ import annotations

import csv
import json
import os

import pytest
from conftest import ROOT

from patopt.cli import main
from patopt.io.outputs import verify_manifest

CORIOLIS = (ROOT / "configs" / "coriolis24.toml").read_text()
OUT = "out"


def _swap(old, new):
    assert old in CORIOLIS, old
    return CORIOLIS.replace(old, new)


CASES = []


def case(cid, config, argv, words):
    CASES.append(pytest.param(config, list(argv), words, id=cid))


# options
for k, (argv, words) in {
    "n-speeds-1": (["--n-speeds", "1"], ["campbell n_speeds", ">= 2"]),
    "n-speeds-0": (["--n-speeds", "0"], ["campbell n_speeds"]),
    "n-speeds-negative": (["--n-speeds", "-5"], ["campbell n_speeds"]),
    "n-speeds-huge": (["--n-speeds", "100000000"], ["--n-speeds", "10,000"]),
    "n-speeds-text": (["--n-speeds", "many"], ["--n-speeds"]),
    "n-speeds-float": (["--n-speeds", "3.5"], ["--n-speeds"]),
    "max-speed-negative": (["--max-speed", "-1"], ["campbell max_speed"]),
    "max-speed-nan": (["--max-speed", "nan"], ["campbell max_speed"]),
    "max-speed-inf": (["--max-speed", "inf"], ["campbell max_speed"]),
    "max-speed-text": (["--max-speed", "fast"], ["--max-speed"]),
    "min-speed-negative": (["--min-speed", "-10"], ["campbell min_speed"]),
    "min-speed-nan": (["--min-speed", "nan"], ["campbell min_speed"]),
    "min-speed-inf": (["--min-speed", "inf"], ["campbell m"]),
    "min-above-max": (["--min-speed", "400", "--max-speed", "300"], ["campbell min_speed"]),
    "min-equals-max": (["--min-speed", "300", "--max-speed", "300"], ["campbell min_speed"]),
    "max-zero": (["--max-speed", "0"], ["campbell min_speed"]),
    "unknown-option": (["--n-sped", "3"], ["--n-sped"]),
    "unknown-flag": (["--workers", "2"], ["--workers"]),
}.items():
    case(f"option-{k}", CORIOLIS, argv, words)

# a model that does not rotate, or a broken rotating model
for name in ("fan26.toml", "family26.toml", "quickstart.toml", "thesis_table6_14.toml"):
    text = (ROOT / "configs" / name).read_text()
    text = text.replace('file = "models/', f'file = "{ROOT}/configs/models/')
    case(f"not-rotating-{name}", text, [], ["[model]"])
for k, (old, new, words) in {
    "type": ('type = "coriolis"', 'type = "coriolis2"', ["[model] type"]),
    "n-blades-text": ("n_blades = 24", 'n_blades = "24"', ["[model] n_blades"]),
    "n-blades-zero": ("n_blades = 24", "n_blades = 0", ["[model] n_blades"]),
    "n-blades-float": ("n_blades = 24", "n_blades = 24.5", ["[model] n_blades"]),
    "disc-mass-negative": ("disc_mass = 8.0", "disc_mass = -8.0", ["[model] disc_mass"]),
    "disc-mass-zero": ("disc_mass = 8.0", "disc_mass = 0.0", ["[model] disc_mass"]),
    "blade-mass-text": ("blade_mass = 3.0", 'blade_mass = "3"', ["[model] blade_mass"]),
    "stiffness-nan": ("ground_stiffness = 0.9e6", "ground_stiffness = nan", ["ground_stiffness"]),
    "omega-negative": ("omega_rotation = 250.0", "omega_rotation = -250.0", ["omega_rotation"]),
    "omega-text": ("omega_rotation = 250.0", 'omega_rotation = "fast"', ["omega_rotation"]),
    "omega-inf": ("omega_rotation = 250.0", "omega_rotation = inf", ["omega_rotation"]),
    "loss-negative": ("loss_factor = 0.003", "loss_factor = -0.003", ["[model] loss_factor"]),
    "mistuning": ('mistuning = "mass"', 'mistuning = "wood"', ["[model] mistuning"]),
    "force-dofs": ("force_dofs = [2]", "force_dofs = [9]", ["force_dofs"]),
    "response-dofs": ("response_dofs = [2]", 'response_dofs = ["x"]', ["response_dofs"]),
    "unknown-model-key": ("gamma = 0.062", "gamma = 0.062\ngama = 1.0", ["gama"]),
    "eo-text": ("engine_orders = [2, 5]", 'engine_orders = ["2"]', ["engine_orders"]),
    "eo-float": ("engine_orders = [2, 5]", "engine_orders = [2.5]", ["engine_orders"]),
    "eo-empty": ("engine_orders = [2, 5]", "engine_orders = []", ["engine_orders"]),
    "eo-not-list": ("engine_orders = [2, 5]", 'engine_orders = "2"', ["engine_orders"]),
    "unknown-excitation-key": (
        "engine_orders = [2, 5]",
        "engine_orders = [2, 5]\nengine_order = 3",
        ["engine_order"],
    ),
    "unknown-section": ("[output]", "[outptu]\nx = 1\n[output]", ["outptu"]),
    "output-dir-number": ('directory = "results/coriolis24"', "directory = 5", ["directory"]),
    "toml-syntax": ("[model]", "[model", ["c.toml"]),
    "toml-duplicate-key": ("gamma = 0.062", "gamma = 0.062\ngamma = 0.1", ["c.toml"]),
    "no-model": ("[model]", "[notmodel]", ["model"]),
}.items():
    case(f"config-{k}", _swap(old, new), [], words)


def _run(tmp_path, capsys, config, argv):
    cfg = tmp_path / "c.toml"
    cfg.write_text(config)
    capsys.readouterr()
    code = main(["campbell", str(cfg), "--output", str(tmp_path / OUT), *argv])
    return code, capsys.readouterr().err


def _refused(tmp_path, code, err, words, before):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("patopt: error: "), err
    missing = [w for w in words if w not in lines[0]]
    assert not missing, f"{missing} not in: {lines[0]}"
    assert not (tmp_path / OUT).exists()
    assert {p.name for p in tmp_path.iterdir()} == before


@pytest.mark.parametrize("config, argv, words", CASES)
def test_bad_campbell_input(tmp_path, capsys, config, argv, words):
    before = {"c.toml"}
    code, err = _run(tmp_path, capsys, config, argv)
    _refused(tmp_path, code, err, words, before)


# -- the config file itself is not a file, or not UTF-8 ---------------------------------


def _config_path(tmp_path, kind):
    p = tmp_path / "c.toml"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "directory":
        p.mkdir()
    elif kind == "dev-zero":
        return "/dev/zero"
    elif kind == "loop":
        (tmp_path / "d.toml").symlink_to(p)
        p.symlink_to(tmp_path / "d.toml")
    elif kind == "missing":
        pass
    elif kind == "latin1":
        p.write_bytes(("# caf\xe9\n" + CORIOLIS).encode("latin-1"))
    elif kind == "utf16":
        p.write_bytes(CORIOLIS.encode("utf-16"))
    elif kind == "nul":
        p.write_bytes(CORIOLIS.encode() + b"\x00")
    elif kind == "empty":
        p.write_text("")
    return str(p)


KINDS = ["fifo", "directory", "dev-zero", "loop", "missing", "latin1", "utf16", "nul", "empty"]


@pytest.mark.parametrize("kind", KINDS)
def test_a_config_that_is_not_a_readable_toml_file(tmp_path, capsys, kind):
    path = _config_path(tmp_path, kind)
    before = {p.name for p in tmp_path.iterdir()}
    capsys.readouterr()
    code = main(["campbell", path, "--output", str(tmp_path / OUT)])
    err = capsys.readouterr().err
    words = ["c.toml"] if path.startswith(str(tmp_path)) else ["/dev/zero"]
    words = ["[model]"] if kind == "empty" else words
    _refused(tmp_path, code, err, words, before)


@pytest.mark.parametrize("where", ["file", "file/sub"])
def test_a_bad_output_directory_is_refused_before_computing(tmp_path, capsys, where):
    (tmp_path / "file").write_text("keep")
    cfg = tmp_path / "c.toml"
    cfg.write_text(CORIOLIS)
    capsys.readouterr()
    code = main(["campbell", str(cfg), "--n-speeds", "3", "--output", str(tmp_path / where)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--output" in err, err
    assert (tmp_path / "file").read_text() == "keep"


def test_a_good_run_is_one_output_set(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CORIOLIS)
    out = tmp_path / OUT
    assert main(["campbell", str(cfg), "--n-speeds", "3", "--output", str(out)]) == 0
    manifest = json.loads((out / "campbell.manifest.json").read_text())
    assert manifest["complete"] is True and manifest["command"] == "campbell"
    names = ["campbell.csv", "campbell.png", "crossings.csv", "interference.png"]
    assert sorted(manifest["files"]) == names
    assert verify_manifest(out, "campbell") == []
    rows = list(csv.DictReader(open(out / "campbell.csv")))
    assert len({r["omega_rotation"] for r in rows}) == 3
    per_speed = {(r["nodal_diameter"], r["family"]) for r in rows}
    assert {r["nodal_diameter"] for r in rows} == {str(nd) for nd in range(24 // 2 + 1)}
    assert len(rows) == 3 * len(per_speed)  # every speed: every nodal diameter and family


def test_case_count():
    n = len(CASES) + len(KINDS) + 2
    assert n >= 50, n
