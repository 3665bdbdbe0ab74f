"""Every bad input is a clean error: exit 2, one line naming the key, nothing half-written.

The table is generated from compact specs: each case is a mutation of a shipped config
(``configs/*.toml``, shrunk so that an input wrongly accepted finishes quickly), a set
of command-line flags, or a file fixture. Every case runs in-process through
``patopt.cli.main(argv)`` and must

- return exit code 2,
- print exactly one line on standard error, ``patopt: error: ...``, naming the key,
- print no traceback,
- leave no output behind (no files in the output directory, no ``.tmp`` files).
"""

from __future__ import annotations

import copy
import json
import math
import os
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from patopt.cli import main

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
DEL = object()  # a mutation value that deletes the key

BASES = {
    "evaluate": "fan26.toml",
    "run": "quickstart.toml",
    "study": "thesis_table6_14.toml",
    "pareto": "pareto.toml",
    "mc": "fan26.toml",
}
COMMANDS = tuple(BASES)
#: Keep an input that is (wrongly) accepted cheap: a few trials, draws and samples.
SHRINK = {
    "run": {"search.n_trials": 2, "objective.n": 2},
    "study": {"study.n": 2},
    "pareto": {
        "pareto.pop_size": 4,
        "pareto.n_generations": 1,
        "pareto.random_reference_samples": 2,
        "objective.n": 2,
    },
    "mc": {"mc.n_samples": 10, "mc.ranges": [0.01, 0.02], "mc.sample_sizes": [10]},
}

FAMILY_MODEL = {
    "type": "family",
    "n_blades": 26,
    "tuned_frequencies": [
        98.4,
        98.6,
        99.1,
        99.9,
        100.9,
        101.9,
        102.9,
        103.8,
        104.6,
        105.2,
        105.7,
        106.0,
        106.2,
        106.3,
    ],
    "loss_factor": 0.003,
    "mistuning": "mass",
}
CYCLIC_MODEL = {  # the lumped disc's own 2-DOF sector
    "type": "cyclic",
    "n_blades": 26,
    "sector_mass": [[1.0, 0.0], [0.0, 1.0]],
    "sector_stiffness": [[1.0, -1.0], [-1.0, 2.04]],
    "sector_coupling": [[0.0, 0.0], [0.0, -0.02]],
    "blade_dofs": [0],
    "force_dofs": [0],
    "response_dofs": [0],
    "loss_factor": 0.003,
}


@dataclass
class Case:
    """One bad input: ``command`` on its base config after ``mutations``, plus ``args``.

    ``expect`` must appear in the error line (the key). ``setup(tmp_path)`` may create
    files and return extra mutations and arguments; ``{tmp}`` in string values and
    arguments is replaced by the case's temporary directory.
    """

    id: str
    command: str
    mutations: dict = field(default_factory=dict)
    args: tuple = ()
    expect: str = ""
    setup: object = None
    config_path: str | None = None  # overrides the config argument


CASES: list[Case] = []


def add(command, mutations, expect, *, args=(), id=None, setup=None, config_path=None):
    if isinstance(mutations, tuple):
        mutations = {mutations[0]: mutations[1]}
    ident = id or "-".join(
        [command] + [f"{k}={_short(v)}" for k, v in mutations.items()] + list(args)
    )
    n = sum(c.id.startswith(ident) for c in CASES)
    CASES.append(
        Case(
            ident + (f"#{n}" if n else ""),
            command,
            mutations,
            tuple(args),
            expect,
            setup,
            config_path,
        )
    )


def _short(v):
    if v is DEL:
        return "DEL"
    text = json.dumps(v, default=str) if not isinstance(v, str) else v
    return text if len(text) <= 24 else text[:21] + "..."


def cycle(i):
    """Spread shared sections over every subcommand."""
    return COMMANDS[i % len(COMMANDS)]


# -- [model] ----------------------------------------------------------------------------
BAD_NUMBERS = [0, -1, -1e-3, math.nan, math.inf, -math.inf, 1e300, "1.0", True, [1.0]]
i = 0
for key in ("blade_mass", "disc_mass", "blade_stiffness", "disc_stiffness", "loss_factor"):
    for v in BAD_NUMBERS:
        add(cycle(i), (f"model.{key}", v), key)
        i += 1
for v in [-1, -1e-3, math.nan, math.inf, 1e300, "0.02", False]:
    add(cycle(i), ("model.coupling_stiffness", v), "coupling_stiffness")
    i += 1
for v in [10.0, 1.5, 1e3]:
    add(cycle(i), ("model.loss_factor", v), "loss_factor")  # absurd damping
    i += 1
for v in [2, 0, -26, 26.0, "26", True, 2**62, 2**63 - 1, 100_000, 2**70]:
    add(cycle(i), ("model.n_blades", v), "n_blades")
    i += 1
for v in ["both", 1, "", "MASS", ["mass"]]:
    add(cycle(i), ("model.mistuning", v), "mistuning")
    i += 1
for v in [2, -1, 1.5, "0", True]:
    add(cycle(i), ("model.family", v), "family")
    i += 1
for v in ["fe", 1, "", DEL]:
    add(cycle(i), ("model.type", v), "type")
    i += 1
for key in ("colour", "blade_masss", "calibration"):
    add(cycle(i), (f"model.{key}", 1.0), key)
    i += 1
for v in [DEL]:
    add(cycle(i), ("model.disc_mass", v), "disc_mass")
    i += 1
add("evaluate", ("model", 5), "model")
add("run", ("model", DEL), "model")
add("mc", ("model.file", "missing.toml"), "file")
add("mc", ("model.file", 5), "file")

# family model
FAM = {"model": FAMILY_MODEL}
for v, why in [
    ([], "empty"),
    ([100.0] * 13, "13 values"),
    ([[100.0, 101.0]] * 7, "(7, 2)"),
    ([[100.0] * 14], "(1, 14)"),
    ([0.0] + [100.0] * 13, "zero"),
    ([-100.0] + [100.0] * 13, "negative"),
    ([math.nan] + [100.0] * 13, "nan"),
    ([math.inf] + [100.0] * 13, "inf"),
    ([1e300] * 14, "1e300"),
    ("missing.npy", "missing file"),
    ("freqs.txt", "suffix"),
    (["a"] * 14, "strings"),
    (100.0, "a number"),
]:
    for cmd in ("evaluate", "mc"):
        add(cmd, {**FAM, "model.tuned_frequencies": v}, "tuned_frequencies", id=f"{cmd}-fam-{why}")
for key, v in [
    ("participation", [1.5] * 14),
    ("participation", [0.0] * 14),
    ("participation", [1.0] * 13),
    ("participation", [[1.0] * 7] * 2),
    ("blade_amplitude", [-1.0] * 14),
    ("blade_amplitude", [math.nan] * 14),
    ("loss_factor", 1e300),
    ("loss_factor", 0),
    ("mistuning", "x"),
]:
    add("evaluate", {**FAM, f"model.{key}": v}, key, id=f"evaluate-fam-{key}={_short(v)}")
add("evaluate", {**FAM, "model.n_blades": 25}, "tuned_frequencies", id="evaluate-fam-n_blades=25")

# cyclic model
CYC = {"model": CYCLIC_MODEL}
for key, v in [
    ("sector_mass", [[1.0, 0.0], [0.0, 0.0]]),
    ("sector_mass", [[1.0, 0.5], [0.0, 1.0]]),
    ("sector_mass", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    ("sector_mass", [[math.nan, 0.0], [0.0, 1.0]]),
    ("sector_mass", [[1e300, 0.0], [0.0, 1.0]]),
    ("sector_stiffness", [[1.0, -1.0], [0.0, 2.04]]),
    ("sector_stiffness", [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
    ("sector_stiffness", [[1.0, -1.0], [-1.0, 1.0]]),
    ("sector_coupling", [[0.0], [0.0]]),
    ("sector_coupling", "missing.csv"),
    ("blade_dofs", [2]),
    ("blade_dofs", []),
    ("blade_dofs", [0, 0]),
    ("blade_dofs", [-1]),
    ("force_dofs", [5]),
    ("response_dofs", [0.5]),
    ("blade_mass_matrix", [[0.0, 0.0], [0.0, 0.0]]),
    ("blade_mass_matrix", [[2.0, 0.0], [0.0, 0.0]]),
    ("blade_mass_matrix", [[1.0], [0.0]]),
    ("family", 2),
    ("loss_factor", 1e300),
    ("n_blades", 100_000),
]:
    for cmd in ("evaluate", "mc"):
        add(cmd, {**CYC, f"model.{key}": v}, key, id=f"{cmd}-cyc-{key}={_short(v)}")
add(
    "evaluate",
    {**CYC, "model.mistuning": "stiffness", "model.blade_stiffness_matrix": [[0.0, 0.0]] * 2},
    "blade_stiffness_matrix",
    id="evaluate-cyc-zero-blade-stiffness",
)
add(
    "mc",
    {**CYC, "model.mistuning": "stiffness", "model.blade_stiffness_matrix": [[0.0, 0.0]] * 2},
    "blade_stiffness_matrix",
    id="mc-cyc-zero-blade-stiffness",
)


def _matrix_dir(tmp):
    (tmp / "M0.npy").mkdir()
    return {"model": CYCLIC_MODEL, "model.sector_mass": "M0.npy"}, ()


def _matrix_csv_dir(tmp):
    (tmp / "f.csv").mkdir()
    return {"model": FAMILY_MODEL, "model.tuned_frequencies": "f.csv"}, ()


def _matrix_garbage(tmp):
    (tmp / "M0.npy").write_bytes(b"\x00\x01garbage")
    return {"model": CYCLIC_MODEL, "model.sector_mass": "M0.npy"}, ()


def _matrix_bad_csv(tmp):
    (tmp / "f.csv").write_text("1,2,x\n")
    return {"model": FAMILY_MODEL, "model.tuned_frequencies": "f.csv"}, ()


for name, fn, key in [
    ("npy-is-dir", _matrix_dir, "sector_mass"),
    ("csv-is-dir", _matrix_csv_dir, "tuned_frequencies"),
    ("npy-garbage", _matrix_garbage, "sector_mass"),
    ("csv-not-numbers", _matrix_bad_csv, "tuned_frequencies"),
]:
    for cmd in ("evaluate", "run"):
        add(cmd, {}, key, id=f"{cmd}-{name}", setup=fn)

# -- [excitation] -----------------------------------------------------------------------
i = 0
for key, v in [
    ("engine_orders", []),
    ("engine_orders", [3.5]),
    ("engine_orders", "3"),
    ("engine_orders", [True]),
    ("engine_orders", DEL),
    ("engine_orders", [3, 3]),
    ("engine_orders", 3),
    ("band", [0.6]),
    ("band", [0.7, 0.6]),
    ("band", [math.nan, 1.0]),
    ("band", [0.5, math.inf]),
    ("band", [5.0, 6.0]),
    ("band", ["a", "b"]),
    ("band", [-1.0, 1.0]),
    ("eo", [3]),
]:
    for _ in range(2):
        add(cycle(i), (f"excitation.{key}", v), key)
        i += 1
add("evaluate", ("excitation", DEL), "excitation")
add("mc", ("excitation", [3]), "excitation")

# -- [output] and [compute], in every command ---------------------------------------------
for cmd in COMMANDS:
    add(cmd, ("output.directroy", "results/x"), "directroy")
    add(cmd, ("output.directory", ""), "directory")
    add(cmd, ("output.directory", 5), "directory")
    add(cmd, ("output", "results"), "output")
    for v in [0, -1, "2", 1.5, True]:
        add(cmd, ("compute.workers", v), "workers")
    for v in [5, "", True, ["local"]]:
        add(cmd, ("compute.scheduler", v), "scheduler")
    add(cmd, ("compute.threads", 2), "threads")
    add(cmd, ("compute", 2), "compute")
    add(cmd, ("nonsense.x", 1), "nonsense")


def _out_is_file(tmp):
    (tmp / "outfile").write_text("keep me\n")
    return {"output.directory": "{tmp}/outfile"}, ()


def _out_under_file(tmp):
    (tmp / "outfile").write_text("keep me\n")
    return {"output.directory": "{tmp}/outfile/sub"}, ()


def _flag_out_is_file(tmp):
    (tmp / "outfile").write_text("keep me\n")
    return {}, ("--output", "{tmp}/outfile")


def _flag_out_under_file(tmp):
    (tmp / "outfile").write_text("keep me\n")
    return {}, ("--output", "{tmp}/outfile/sub/dir")


for cmd in ("run", "study", "pareto", "mc"):
    add(cmd, {}, "directory", id=f"{cmd}-output-is-a-file", setup=_out_is_file)
    add(cmd, {}, "directory", id=f"{cmd}-output-under-a-file", setup=_out_under_file)
    add(cmd, {}, "--output", id=f"{cmd}-flag-output-is-a-file", setup=_flag_out_is_file)
    add(cmd, {}, "--output", id=f"{cmd}-flag-output-under-a-file", setup=_flag_out_under_file)
    add(cmd, {}, "--output", args=("--output", "/proc/patopt-no/such"), id=f"{cmd}-output-proc")

# -- [search] (run) ---------------------------------------------------------------------
for key, values in {
    "sampler": ["bad", 1, "TPE"],
    "n_trials": [0, -1, "10", 1.5, True],
    "timeout": [0, -1, math.nan, math.inf, "x"],
    "seed": [-1, "1", 1.5, True],
    "storage": ["nope", 5, "foo://x/y", "sqlite:////nonexistent-dir/sub/s.db", "sqlite://"],
    "study_name": ["", 5],
    "workers": [0, -2, "2"],
    "grid_points": [1, "5", 2.5],
    "trials": [10],
}.items():
    for v in values:
        add("run", (f"search.{key}", v), key)
add("run", ("search", "tpe"), "search")

# -- [pattern] (run) --------------------------------------------------------------------
PAT = "pattern"
for v in ["bad", 5, DEL]:
    add("run", (f"{PAT}.family", v), "family")
add("run", (PAT, DEL), "pattern")
add("run", (PAT, 5), "pattern")
for v in [0, -1, math.nan, "x", math.inf]:
    add("run", (f"{PAT}.resolution", v), "resolution")
add("run", (f"{PAT}.colour", 1), "colour")
add("run", (f"{PAT}.fixed", 5), "fixed")
add("run", (f"{PAT}.fixed.nope", 5), "nope")
for v in [0, "2", 1.5, -3, 27, True]:
    add("run", {f"{PAT}.search.levels": DEL, f"{PAT}.fixed.levels": v}, "levels")
for v in [1.5, -0.1, math.nan, math.inf, "x", 1.0, True]:
    add("run", {f"{PAT}.search.amplitude": DEL, f"{PAT}.fixed.amplitude": v}, "amplitude")
for v in [
    [math.nan, 0.4],
    [0.005, math.inf],
    [0.4, 0.1],
    [-0.1, 0.2],
    [0.1],
    "x",
    [0.1, 1.5],
    [0.1, 0.2, 0.3],
    {"choices": []},
    {"choices": [0.1], "x": 1},
    {"choices": [0.1, 2.0]},
    {"choices": [math.nan]},
]:
    add("run", (f"{PAT}.search.amplitude", v), "amplitude")
for v in [[0, 8], [1.5, 3], [2, 100], [8, 2], ["a", "b"], {"choices": [0, 2]}]:
    add("run", (f"{PAT}.search.levels", v), "levels")
add("run", (f"{PAT}.search.nope", [0, 1]), "nope")
add("run", (f"{PAT}.search", [1, 2]), "search")
add("run", {f"{PAT}.fixed.levels": 3}, "levels", id="run-fixed-and-searched")
add("run", {f"{PAT}.search.amplitude": [0.1, 0.99], "objective.range": 0.2}, "range")


def pat(family, fixed=None, search=None):
    t = {"family": family}
    if fixed is not None:
        t["fixed"] = fixed
    if search is not None:
        t["search"] = search
    return {PAT: t}


for family, fixed, search, key in [
    ("n_periodic", {"period": 0}, {"amplitude": [0.01, 0.1]}, "period"),
    ("n_periodic", {"period": -2}, {"amplitude": [0.01, 0.1]}, "period"),
    ("n_periodic", {"period": 27}, {"amplitude": [0.01, 0.1]}, "period"),
    ("n_periodic", {"period": 2.5}, {"amplitude": [0.01, 0.1]}, "period"),
    ("n_periodic", None, {"period": [0, 4]}, "period"),
    ("n_periodic", None, {"period": [2, 40]}, "period"),
    ("n_periodic", {"block": [0.1, 20.0]}, {"amplitude": [0.01, 0.1]}, "block"),
    ("n_periodic", {"block": []}, {"amplitude": [0.01, 0.1]}, "block"),
    ("damaged", {"n_damaged": 30}, {"deviation": [0.15, 0.4]}, "n_damaged"),
    ("damaged", {"n_damaged": 0}, {"deviation": [0.15, 0.4]}, "n_damaged"),
    ("damaged", None, {"n_damaged": [1, 30]}, "n_damaged"),
    ("damaged", {"positions": [30]}, {"deviation": [0.15, 0.4]}, "positions"),
    ("damaged", {"positions": [1, 1]}, {"deviation": [0.15, 0.4]}, "positions"),
    ("damaged", {"deviation": -1.5}, {"n_damaged": [1, 3]}, "deviation"),
    ("damaged", {"deviation": math.nan}, {"n_damaged": [1, 3]}, "deviation"),
    ("damaged", {"base": 1.5}, {"n_damaged": [1, 3]}, "base"),
    ("damaged", {"seed": -1}, {"n_damaged": [1, 3]}, "seed"),
    ("damaged", {"first_position": 40}, {"n_damaged": [1, 3]}, "first_position"),
    ("damaged", None, {"first_position": [0, 40]}, "first_position"),
    ("damaged", None, {"deviation": [-2.0, 0.4]}, "deviation"),
    ("harmonic", {"harmonic": -1}, {"amplitude": [0.01, 0.1]}, "harmonic"),
    ("harmonic", {"harmonic": 1.5}, {"amplitude": [0.01, 0.1]}, "harmonic"),
    ("harmonic", {"phase": math.nan}, {"amplitude": [0.01, 0.1]}, "phase"),
    ("harmonic", {"phase": math.inf}, {"amplitude": [0.01, 0.1]}, "phase"),
    ("harmonic", None, {"harmonic": [1, 1000]}, "harmonic"),
    ("harmonic", None, {"phase": [0.0, math.inf]}, "phase"),
    ("harmonic", {"amplitude": 2.0}, {"phase": [0.0, 1.0]}, "amplitude"),
    ("alternate", {"high": 1.2}, {"low": [0.0, 0.1]}, "high"),
    ("alternate", {"low": -0.5}, {"high": [0.0, 0.1]}, "low"),
    ("linear", None, {"amplitude": [0.0, 3.0]}, "amplitude"),
    ("random", {"seed": -1}, {"amplitude": [0.01, 0.1]}, "seed"),
    ("random", {"seed": 1.5}, {"amplitude": [0.01, 0.1]}, "seed"),
    ("random", {"amplitude": 1.5}, {"seed": [0, 10]}, "amplitude"),
    ("explicit", {"values": [0.01] * 25}, {}, "values"),
    ("explicit", {"values": [-2.0] * 26}, {}, "values"),
    ("explicit", {"values": [math.nan] * 26}, {}, "values"),
    ("explicit", {"values": "x"}, {}, "values"),
    ("arrangement", {"blades": [0.01] * 26, "order": [0] * 26}, {}, "order"),
    ("arrangement", {"blades": [0.01] * 20}, {}, "blades"),
    ("arrangement", {"blades": [50.0] * 26}, {}, "blades"),
    ("pseudo_harmonic", {"error": "l3"}, {"amplitude": [0.01, 0.1]}, "error"),
    ("pseudo_harmonic", {"levels": 0}, {"amplitude": [0.01, 0.1]}, "levels"),
    ("pseudo_linear", {"levels": 40}, {"amplitude": [0.01, 0.1]}, "levels"),
]:
    add("run", pat(family, fixed, search), key, id=f"run-{family}-{key}={_short(fixed or search)}")

# -- [objective] (run and pareto) -------------------------------------------------------
i = 0
OBJ = "objective"
for mut, key in [
    ({f"{OBJ}.kind": "bad"}, "kind"),
    ({f"{OBJ}.kind": 5}, "kind"),
    ({f"{OBJ}.n": 0}, "n"),
    ({f"{OBJ}.n": -1}, "n"),
    ({f"{OBJ}.n": "5"}, "n"),
    ({f"{OBJ}.n": 1.5}, "n"),
    ({f"{OBJ}.n": 10**12}, "n"),
    ({f"{OBJ}.range": -0.1}, "range"),
    ({f"{OBJ}.range": 1.0}, "range"),
    ({f"{OBJ}.range": math.nan}, "range"),
    ({f"{OBJ}.range": "x"}, "range"),
    ({f"{OBJ}.statistic": "median"}, "statistic"),
    ({f"{OBJ}.statistic": "quantile", f"{OBJ}.q": 0}, "q"),
    ({f"{OBJ}.statistic": "quantile", f"{OBJ}.q": 1.5}, "q"),
    ({f"{OBJ}.statistic": "quantile", f"{OBJ}.q": math.nan}, "q"),
    ({f"{OBJ}.seed": -1}, "seed"),
    ({f"{OBJ}.seed": "s"}, "seed"),
    ({f"{OBJ}.aggregate": "min"}, "aggregate"),
    ({f"{OBJ}.base": "perturbed"}, "base"),
    ({f"{OBJ}": {"kind": "robustness", "base": "x"}}, "base"),
    ({f"{OBJ}": {"kind": "blade_types", "resolution": 0}}, "resolution"),
    ({f"{OBJ}": {"kind": "blade_types", "resolution": math.nan}}, "resolution"),
    ({f"{OBJ}": {"kind": "composite", "components": []}}, "components"),
    ({f"{OBJ}": {"kind": "composite", "components": [1, 2]}}, "components"),
    ({f"{OBJ}": {"kind": "composite", "components": [{"kind": "x"}]}}, "kind"),
    (
        {f"{OBJ}": {"kind": "composite", "components": [{"kind": "nominal"}] * 2}},
        "components",
    ),
    (
        {f"{OBJ}": {"kind": "composite", "components": [{"kind": "nominal", "weight": "x"}]}},
        "weight",
    ),
    (
        {f"{OBJ}": {"kind": "composite", "components": [{"kind": "nominal", "weight": math.nan}]}},
        "weight",
    ),
    (
        {f"{OBJ}": {"kind": "composite", "mode": "avg", "components": [{"kind": "nominal"}]}},
        "mode",
    ),
    ({f"{OBJ}": 5}, "objective"),
]:
    for cmd in ("run", "pareto"):
        add(cmd, mut, key)

# -- [study] ----------------------------------------------------------------------------
ST = "study"
for key, values in {
    "permutations": ["no", 1, "true", 0],
    "n": [0, "5", 1.5, -3, 10**12],
    "range": [1.0, -0.1, math.nan, "x"],
    "seed": [-1, "x", 1.5],
    "patterns": [[], 5, [5], [{"name": "x"}], DEL],
    "trials": [5],
}.items():
    for v in values:
        add("study", (f"{ST}.{key}", v), key)
add("study", (ST, DEL), "study")
add("study", (ST, 5), "study")
for p, key in [
    ({"family": "bad"}, "family"),
    ({"family": "harmonic", "nope": 1}, "nope"),
    ({"family": "harmonic", "sweep": 5}, "sweep"),
    ({"family": "harmonic", "sweep": {"amplitude": []}}, "sweep"),
    ({"family": "harmonic", "amplitude": 1.5}, "amplitude"),
    ({"family": "harmonic", "sweep": {"amplitude": [0.1, 1.5]}}, "amplitude"),
    ({"family": "damaged", "n_damaged": 30}, "n_damaged"),
    ({"family": "alternate", "high": math.nan}, "high"),
    ({"family": "n_periodic", "period": 0}, "period"),
    ({"family": "explicit", "values": [0.1] * 3}, "values"),
    ({"family": "harmonic", "name": 5}, "name"),
    ({"family": "pseudo_linear", "levels": 0}, "levels"),
    ({"family": "harmonic", "sweep": {"amplitude": [0.1] * 400, "phase": [0.0] * 400}}, "sweep"),
]:
    add("study", (f"{ST}.patterns", [p]), key, id=f"study-pattern-{key}={_short(p)}")

# -- [mc] -------------------------------------------------------------------------------
for key, values in {
    "ranges": [[], [0], [1.0], [0.01, 0.01], [math.nan], "0.1", DEL, [-0.1], [0.01, "x"]],
    "n_samples": [5, "100", DEL, 1.5, -10, 10**12],
    "seed": [-1, DEL, "x", 1.5],
    "distribution": ["gauss", 1],
    "batch_size": [0, "10", 1.5],
    "confidence": [0, 1, 1.5, math.nan],
    "alpha": [0, 1.0, "x"],
    "exceedance": [[0], [-1.0], "x", [math.nan], [1.5, 1.5]],
    "fit": ["yes", 1],
    "distributions": [["nope"], [], "weibull", ["normal", "normal"]],
    "sample_sizes": [[5], [1.5], "x"],
    "fit_blades": ["no"],
    "sample": [1],
}.items():
    for v in values:
        add("mc", (f"mc.{key}", v), key)
add(
    "mc",
    {"mc.distribution": "normal", "mc.ranges": [0.01, 0.9], "mc.n_samples": 2000},
    "ranges",
    id="mc-normal-0.9",
)
add("mc", ("mc", DEL), "mc")
add("mc", ("mc", [1]), "mc")

# -- [pareto] ---------------------------------------------------------------------------
PA = "pareto"
for key, values in {
    "families": [[], ["bad"], "pseudo_linear", [1]],
    "blade_types": [[0, 8], [8, 1], [1.5, 3], [1, 100], [1]],
    "amplitude": [[0.4, 0.1], [0.0, 1.5], [math.nan, 0.1], {"choices": []}, {"choices": [2.0]}],
    "harmonic": [[0, 3], [1, 100], [3, 1]],
    "phase": [[math.nan, 1.0], [1.0], [0.0, math.inf]],
    "n_damaged": [[0, 2], [1, 100]],
    "damaged_base": [1, -0.1, math.nan],
    "pop_size": [3, "40", 10**9],
    "n_generations": [0, 1.5],
    "seed": [-1, "x"],
    "maximize_tolerance_range": ["no", 0],
    "max_nominal_af": [0, math.nan, "x"],
    "min_tolerance_range": [-1, math.nan],
    "hv_reference": [[1], [math.nan, 1.0], [1.0, 2.0, 3.0]],
    "random_reference_samples": [0, "x"],
    "workers": [0, "2"],
    "chunks": [0],
    "population": [40],
}.items():
    for v in values:
        add("pareto", (f"{PA}.{key}", v), key)
add("pareto", (PA, DEL), "pareto")

# -- command-line flags -------------------------------------------------------------------
for v in ["0", "-1", "abc", "1.5"]:
    add("run", {}, "--workers", args=("--workers", v))
    add("run", {}, "--n-trials", args=("--n-trials", v))
    add("pareto", {}, "--workers", args=("--workers", v))
for cmd in ("pareto", "mc"):
    add(cmd, {}, "scheduler", args=("--scheduler", ""))
    add(cmd, {}, "scheduler", args=("--scheduler", "tcp://127.0.0.1:1"))
    add(cmd, {}, "scheduler", args=("--scheduler", "not an address"))
    add(cmd, ("compute.scheduler", "tcp://127.0.0.1:1"), "scheduler", id=f"{cmd}-unreachable")
add("evaluate", {}, "--frobnicate", args=("--frobnicate",))
add("run", {}, "--json", args=("--json", "x.json"))


def _devs(text, name="d.csv", binary=False):
    def setup(tmp):
        p = tmp / name
        p.write_bytes(text) if binary else p.write_text(text)
        return {}, ("--deviations", str(p))

    return setup


ROW = ",".join(["0.01"] * 26)
for ident, setup in [
    ("csv-short-row", _devs("1,2,3\n")),
    ("csv-not-numbers", _devs(",".join(["x"] * 26) + "\n")),
    ("csv-nan", _devs(",".join(["nan"] * 26) + "\n")),
    ("csv-inf", _devs("inf," + ",".join(["0"] * 25) + "\n")),
    ("csv-1e300", _devs("1e300," + ",".join(["0"] * 25) + "\n")),
    ("csv-minus-one", _devs("-1," + ",".join(["0"] * 25) + "\n")),
    ("csv-minus-two", _devs(ROW + "\n-2," + ",".join(["0"] * 25) + "\n")),
    ("csv-huge", _devs(ROW + "\n1e20," + ",".join(["0"] * 25) + "\n")),
    ("csv-empty", _devs("")),
    ("csv-comment-only", _devs("# nothing\n")),
    ("csv-binary", _devs(b"\xff\xfe\x00\x01\x02", binary=True)),
]:
    add("evaluate", {}, "deviations", id=f"evaluate-{ident}", setup=setup)


def _devs_dir(tmp):
    (tmp / "d.csv").mkdir()
    return {}, ("--deviations", str(tmp / "d.csv"))


def _json_dir(tmp):
    (tmp / "out.json").mkdir()
    return {}, ("--json", str(tmp / "out.json"))


def _json_under_file(tmp):
    (tmp / "f").write_text("x")
    return {}, ("--json", str(tmp / "f" / "out.json"))


add("evaluate", {}, "deviations", args=("--deviations", "missing.csv"), id="evaluate-csv-missing")
add("evaluate", {}, "deviations", id="evaluate-csv-is-dir", setup=_devs_dir)
add("evaluate", {}, "--json", id="evaluate-json-is-dir", setup=_json_dir)
add("evaluate", {}, "--json", id="evaluate-json-under-file", setup=_json_under_file)


def _config_dir(tmp):
    (tmp / "dir.toml").mkdir()
    return {}, ()


def _config_text(text, binary=False):
    def setup(tmp):
        p = tmp / "raw.toml"
        p.write_bytes(text) if binary else p.write_text(text)
        return {}, ()

    return setup


for cmd in COMMANDS:
    add(cmd, {}, "config", id=f"{cmd}-config-is-dir", setup=_config_dir, config_path="dir.toml")
    add(cmd, {}, "config", id=f"{cmd}-config-missing", config_path="missing.toml")
    add(
        cmd,
        {},
        "TOML",
        id=f"{cmd}-config-bad-toml",
        setup=_config_text("[model\n"),
        config_path="raw.toml",
    )
    add(
        cmd,
        {},
        "config",
        id=f"{cmd}-config-binary",
        setup=_config_text(b"\xff\xfe[model]\x00", binary=True),
        config_path="raw.toml",
    )
    add(cmd, {}, "model", id=f"{cmd}-config-empty", setup=_config_text(""), config_path="raw.toml")


# -- running the table ----------------------------------------------------------------------


def _set(doc, path, value):
    parts = path.split(".")
    node = doc
    for p in parts[:-1]:
        if not isinstance(node.get(p), dict):
            node[p] = {}
        node = node[p]
    if value is DEL:
        node.pop(parts[-1], None)
    else:
        node[parts[-1]] = copy.deepcopy(value)


def _fill(value, tmp):
    if isinstance(value, str):
        return value.replace("{tmp}", str(tmp))
    if isinstance(value, list):
        return [_fill(v, tmp) for v in value]
    if isinstance(value, dict):
        return {k: _fill(v, tmp) for k, v in value.items()}
    return value


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def dumps(doc: dict) -> str:
    """A TOML document: top-level values first, then one table per section (inline below)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for name, table in doc.items():
        if isinstance(table, dict):
            lines.append(f"[{name}]")
            lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def base_config(command: str, out: Path) -> dict:
    doc = tomllib.loads((ROOT / "configs" / BASES[command]).read_text())
    if "file" in doc.get("model", {}):
        # the table mutates the lumped keys: inline the lumped fan of the same size (the
        # default FanDisc has its own table, tests/test_fan.py)
        model = tomllib.loads((ROOT / "configs" / "models" / "fan26_weak.toml").read_text())
        doc["model"] = {**model, **{k: v for k, v in doc["model"].items() if k != "file"}}
    if command == "study":
        doc["study"]["patterns"] = doc["study"]["patterns"][:1]
        doc["study"]["patterns"][0]["sweep"] = {"high": [0.05]}
    for path, value in SHRINK.get(command, {}).items():
        _set(doc, path, value)
    doc.setdefault("output", {})["directory"] = str(out)
    return doc


def run_case(case: Case, tmp: Path, capsys):
    out = tmp / "out"
    doc = base_config(case.command, out)
    extra_mut, extra_args = {}, ()
    if case.setup is not None:
        extra_mut, extra_args = case.setup(tmp)
    for path, value in {**case.mutations, **extra_mut}.items():
        _set(doc, path, _fill(value, tmp))
    cfg = tmp / "config.toml"
    cfg.write_text(dumps(doc))
    config_arg = str(tmp / case.config_path) if case.config_path else str(cfg)
    argv = [case.command, config_arg]
    if case.command == "evaluate" and "--json" not in case.args + tuple(extra_args):
        argv += ["--json", str(out / "evaluate.json")]
    argv += [_fill(a, tmp) for a in case.args + tuple(extra_args)]
    before = {p: p.read_bytes() for p in tmp.rglob("*") if p.is_file()}
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    captured = capsys.readouterr()
    return rc, captured, before, out


class _Timeout(Exception):
    pass


@pytest.fixture
def deadline():
    """Fail (not hang) a case that runs away; a generous limit, not a timing assertion."""

    limit = int(os.environ.get("PATOPT_CASE_LIMIT", "60"))

    def on_alarm(signum, frame):
        raise _Timeout(f"the command ran for more than {limit} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(limit)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def parser():
    """One argument parser for the whole table (building it costs more than most cases)."""
    import patopt.cli

    return patopt.cli.build_parser()


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case, tmp_path, capsys, deadline, parser, monkeypatch):
    monkeypatch.setattr("patopt.cli.build_parser", lambda: parser)
    rc, captured, before, out = run_case(case, tmp_path, capsys)
    err = captured.err
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err
    assert rc == 2, f"exit {rc}; stderr: {err[-2000:]}"
    assert len(lines) == 1, err
    assert lines[0].startswith("patopt: error: "), err
    assert case.expect in lines[0], f"{case.expect!r} not named in {lines[0]!r}"
    # nothing half-written: no new or changed file, no temporary file
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    new = sorted(str(p.relative_to(tmp_path)) for p in after if p not in before)
    assert new == ["config.toml"] or new == [], new
    assert all(after[p] == before[p] for p in before if p in after)
    assert not list(tmp_path.rglob("*.tmp"))
    assert not out.exists() or not any(p.is_file() for p in out.rglob("*"))


def test_the_table_is_large():
    assert len(CASES) >= 300
    assert {c.command for c in CASES} == set(COMMANDS)
    assert len({c.id for c in CASES}) == len(CASES)
