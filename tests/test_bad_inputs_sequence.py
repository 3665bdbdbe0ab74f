"""Bad inputs to ``patopt sequence``, table-driven: each case exits 2 with one line
``patopt: error: ...`` naming the file (and line and column) or the key, before any
search, and writes nothing.

Cases: blade files with each plausibility fault (kHz / rad/s / cpm among Hz, percent
deviations, deviations beyond +-50 %, outliers, moment weights in another unit than the
limit, nominal_frequency with deviations, spares referenced differently from the disc),
encodings, control characters, CSV structure and quoting, files that are not files
(FIFOs, directories, devices, symlink loops) and bad ``[sequence]`` keys. Then the
written files (CSV quoting, formula cells, Markdown escaping), ``accept_outliers`` and a
hypothesis test of the blade-file reader.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os

import numpy as np
import pytest
from conftest import lumped_toml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from patopt.cli import main
from patopt.errors import ConfigError
from patopt.sequencing.blades import check_plausible, read_blades

N = 6
MODEL = (
    lumped_toml(6, [2])
    + """[objective]
kind = "nominal"
"""
)
SEQ = {"moment_weight_unit": '"g*mm"', "balance_limit": "50.0", "seed": "1", "effort": "0.05"}
FREQS = [100.0, 100.1, 99.9, 100.2, 99.8, 100.05]
WEIGHTS = [1000.0, 1012.0, 991.0, 1005.0, 996.0, 1003.0]
DEVS = [0.01, -0.012, 0.004, 0.02, -0.015, 0.0]


def _freq_file(freqs=FREQS, weights=WEIGHTS, serials=None, head="serial,frequency,moment_weight"):
    serials = serials or [f"B{i}" for i in range(len(freqs))]
    rows = [f"{s},{f!r},{w!r}" for s, f, w in zip(serials, freqs, weights)]
    return head + "\n" + "\n".join(rows) + "\n"


def _dev_file(devs=DEVS, weights=WEIGHTS, fixed=None):
    head = "serial,deviation,moment_weight" + (",fixed_slot" if fixed else "")
    rows = []
    for i, (d, w) in enumerate(zip(devs, weights)):
        cells = [f"B{i}", repr(d), repr(w)] + ([str(fixed[i])] if fixed else [])
        rows.append(",".join(cells))
    return head + "\n" + "\n".join(rows) + "\n"


def _with(values, i, v):
    out = list(values)
    out[i] = v
    return out


def _config(extra: dict | None = None, raw: str = "") -> str:
    seq = {**SEQ, **(extra or {})}
    seq = {k: v for k, v in seq.items() if v is not None}
    return MODEL + "[sequence]\n" + "".join(f"{k} = {v}\n" for k, v in seq.items()) + raw


# -- the cases: (id, blades, spares, config, words the one line must all hold) ---------

CASES = []


def case(cid, blades, words, *, spares=None, config=None, argv=()):
    CASES.append(pytest.param(blades, spares, config or _config(), list(argv), words, id=cid))


# plausibility: one frequency in another unit, at the first, a middle and the last line
for factor, cause in (
    (1000.0, "kHz among Hz?"),
    (1 / 1000.0, "Hz among kHz?"),
    (2 * math.pi, "rad/s among Hz?"),
    (1 / (2 * math.pi), "Hz among rad/s?"),
    (60.0, "cycles per minute among Hz?"),
    (1 / 60.0, "Hz among cycles per minute?"),
    (1.3, "a typo"),
    (0.7, "a typo"),
    (1.25, "a typo"),
):
    for i in (0, 3, N - 1):
        freqs = _with(FREQS, i, FREQS[i] * factor)
        case(
            f"freq-x{factor:.4g}-row{i}",
            _freq_file(freqs),
            ["blades.csv", f"line {i + 2}", "column frequency", cause, "accept_outliers"],
        )
# the whole set in kHz but nominal_frequency in Hz: every deviation is -99.9 %
case(
    "freq-nominal-other-unit",
    _freq_file([f / 1000 for f in FREQS]),
    ["blades.csv", "column frequency", "nominal_frequency in another unit?"],
    config=_config({"nominal_frequency": "100.0"}),
)
case(
    "freq-nominal-far",
    _freq_file(FREQS),
    ["blades.csv", "column frequency", "nominal_frequency"],
    config=_config({"nominal_frequency": "1000.0"}),
)
# deviations in percent
for k, devs in enumerate(
    ([1.0, -0.8, 2.5, 0.6, 3.0, -0.9], [1.2, 0.0, 0.5, 0.7, 0.9, 0.55], [10.0] * 6, [50.0] * 6)
):
    case(
        f"dev-percent-{k}",
        _dev_file(devs),
        ["blades.csv", "column deviation", "likely percent", "accept_outliers"],
    )
case("dev-percent-below-minus-1", _dev_file(_with(DEVS, 2, -1.5)), ["line 4", "fraction"])
# deviations beyond +-50 %
for i, v in ((0, 0.6), (2, -0.7), (5, 0.9), (1, 0.51), (4, -0.55), (3, 12.0)):
    case(
        f"dev-beyond-50pct-row{i}",
        _dev_file(_with(DEVS, i, v)),
        ["blades.csv", f"line {i + 2}", "column deviation", "50", "accept_outliers"],
    )
# one deviation far (> 20 %) from the set's median
for i, v in ((0, 0.25), (3, -0.3), (5, 0.45)):
    case(
        f"dev-outlier-row{i}",
        _dev_file(_with(DEVS, i, v)),
        ["blades.csv", f"line {i + 2}", "column deviation", "median", "accept_outliers"],
    )
# moment weights in kg*m against a g*mm limit: every order meets it trivially
for k, scale in enumerate((1e-6, 1e-5, 1e-3)):
    case(
        f"weights-trivially-{k}",
        _freq_file(weights=[w * scale for w in WEIGHTS]),
        ["blades.csv", "column moment_weight", "trivially", "different units", "accept_outliers"],
    )
case(
    "weights-all-equal-big-limit",
    _freq_file(weights=[1000.0] * 6),
    ["blades.csv", "column moment_weight", "trivially"],
)
# a limit no order can meet by orders of magnitude
for k, lim in enumerate(("1e-6", "1e-4")):
    case(
        f"weights-unreachable-{k}",
        _freq_file(weights=[1000.0, 1131.7, 870.2, 1290.9, 950.3, 1077.7]),
        ["[sequence] balance_limit", "unreachable", "blades.csv", "different units"],
        config=_config({"balance_limit": lim}),
    )
# nominal_frequency with a deviation column
for k, nom in enumerate(("100.0", "1.0", "250")):
    case(
        f"nominal-with-deviations-{k}",
        _dev_file(),
        ["blades.csv", "line 2", "column deviation", "nominal_frequency"],
        config=_config({"nominal_frequency": nom}),
    )
# spares referenced differently from the disc
DISC_DEV = _dev_file(fixed=[1, 2, 3, 4, 5, 6])
DISC_FREQ = "serial,frequency,moment_weight,fixed_slot\n" + "".join(
    f"B{i},{f!r},{w!r},{i + 1}\n" for i, (f, w) in enumerate(zip(FREQS, WEIGHTS))
)
SPARES_FREQ = "serial,frequency,moment_weight\nP1,100.1,1001.0\nP2,99.95,1004.0\n"
SPARES_DEV = "serial,deviation,moment_weight\nP1,0.001,1001.0\nP2,-0.002,1004.0\n"
case(
    "spares-freq-disc-dev",
    DISC_DEV,
    ["spares.csv", "line 2", "column frequency", "spares give frequencies"],
    spares=SPARES_FREQ,
)
case(
    "spares-dev-disc-freq",
    DISC_FREQ,
    ["spares.csv", "line 2", "column deviation", "spares give deviations"],
    spares=SPARES_DEV,
)
for k, (f, cause) in enumerate(((150.0, "a typo"), (100000.0, "kHz among Hz?"), (628.3, "rad/s"))):
    case(
        f"spares-outlier-vs-disc-{k}",
        DISC_FREQ,
        ["spares.csv", "line 3", "column frequency", "the disc's median", cause],
        spares=f"serial,frequency,moment_weight\nP1,100.1,1001.0\nP2,{f},1004.0\n",
    )
case(
    "spares-dev-beyond-50",
    DISC_DEV,
    ["spares.csv", "line 3", "column deviation", "50"],
    spares="serial,deviation,moment_weight\nP1,0.001,1001.0\nP2,0.7,1004.0\n",
)
case(
    "spares-fixed-slot",
    DISC_DEV,
    ["spares.csv", "fixed_slot"],
    spares="serial,deviation,moment_weight,fixed_slot\nP1,0.001,1001.0,1\n",
)

# encodings: only UTF-8 (with or without BOM)
GOOD = _freq_file()
for k, data in {
    "utf16-le-bom": GOOD.encode("utf-16"),
    "utf16-be-bom": b"\xfe\xff" + GOOD.encode("utf-16-be"),
    "utf16-le": GOOD.encode("utf-16-le"),
    "utf16-be": GOOD.encode("utf-16-be"),
}.items():
    case(f"encoding-{k}", data, ["--blades", "blades.csv", "UTF-16", "UTF-8"])
for k, data in {
    "latin1": _freq_file(serials=["Bé0", "B1", "B2", "B3", "B4", "B5"]).encode("latin-1"),
    "cp1252": _freq_file(serials=["B“0”", "B1", "B2", "B3", "B4", "B5"]).encode("cp1252"),
    "byte-ff": GOOD.encode() + b"\xff\n",
    "utf32": GOOD.encode("utf-32"),
    "truncated-utf8": GOOD.encode() + "é".encode()[:1],
}.items():
    case(f"encoding-{k}", data, ["--blades", "blades.csv", "UTF-8"])

# control characters in cells (serials, numbers, header)
for code in [0, 1, 7, 8, 9, 11, 12, 13, 27, 28, 29, 30, 31, 127, 0x85, 0x2028, 0x2029, 0xFEFF]:
    ch = chr(code)
    serials = ["B0", "B1", f"B{ch}2", "B3", "B4", "B5"]
    case(
        f"control-serial-U+{code:04X}",
        _freq_file(serials=serials),
        ["blades.csv", "line 4", "column serial", "control character"],
    )
for code in (0, 9, 27):
    text = GOOD.replace("100.2", f"100.2{chr(code)}")
    case(f"control-number-U+{code:04X}", text, ["blades.csv", "line 5", "control character"])
case(
    "control-header", GOOD.replace("serial,", "ser\x00ial,", 1), ["blades.csv", "line 1", "control"]
)

# CSV structure and quoting
for k, (text, words) in {
    "extra-cell": (GOOD.replace("B2,99.9,991.0", "B2,99.9,991.0,7"), ["line 4", "4 cells"]),
    "missing-cell": (GOOD.replace("B2,99.9,991.0", "B2,99.9"), ["line 4", "2 cells"]),
    "unquoted-comma-serial": (GOOD.replace("B2,", "A,1,"), ["line 4", "4 cells"]),
    "open-quote": (GOOD.replace("B2,", '"B2,'), ["blades.csv"]),
    "text-after-quote": (GOOD.replace("B2,", '"B2"x,'), ["blades.csv", "not a valid CSV"]),
    "duplicate-column": (GOOD.replace("moment_weight", "frequency"), ["line 1", "twice"]),
    "unknown-column": (GOOD.replace("moment_weight", "mass"), ["line 1", "unknown column"]),
    "no-serial": (GOOD.replace("serial,", "id,", 1), ["blades.csv", "column"]),
    "freq-and-dev": (GOOD.replace("moment_weight", "deviation"), ["blades.csv", "not both"]),
    "no-value-column": (
        "serial,moment_weight\n" + "".join(f"B{i},1000\n" for i in range(6)),
        ["blades.csv", "frequency or deviation"],
    ),
    "empty": ("", ["blades.csv", "empty"]),
    "blank-lines-only": ("\n\n  \n", ["blades.csv", "empty"]),
    "comments-only": ("# a comment\n# another\n", ["blades.csv", "empty"]),
    "header-only": ("serial,frequency,moment_weight\n", ["blades.csv", "no blades"]),
    "empty-serial": (GOOD.replace("B2,", ","), ["line 4", "column serial", "empty"]),
    "blank-serial": (GOOD.replace("B2,", "   ,"), ["line 4", "column serial", "empty"]),
    "duplicate-serial": (GOOD.replace("B2,", "B1,"), ["line 4", "duplicate serial"]),
    "text-frequency": (GOOD.replace("99.9", "ninety"), ["line 4", "column frequency"]),
    "empty-frequency": (GOOD.replace(",99.9,", ",,"), ["line 4", "column frequency"]),
    "inf-frequency": (GOOD.replace("99.9", "inf"), ["line 4", "finite"]),
    "nan-frequency": (GOOD.replace("99.9", "nan"), ["line 4", "finite"]),
    "zero-frequency": (GOOD.replace("99.9", "0"), ["line 4", "must be > 0"]),
    "negative-frequency": (GOOD.replace("99.9", "-99.9"), ["line 4", "must be > 0"]),
    "hex-frequency": (GOOD.replace("99.9", "0x63"), ["line 4", "column frequency"]),
    "comma-decimal": (GOOD.replace("B2,99.9,991.0", 'B2,"99,9",991.0'), ["line 4", "frequency"]),
    "negative-weight": (GOOD.replace("991.0", "-991.0"), ["line 4", "column moment_weight"]),
    "huge-weight": (GOOD.replace("991.0", "1e308"), ["line 4", "column moment_weight"]),
    "inf-weight": (GOOD.replace("991.0", "inf"), ["line 4", "column moment_weight"]),
    "text-weight": (GOOD.replace("991.0", "heavy"), ["line 4", "column moment_weight"]),
    "empty-weight": (GOOD.replace(",991.0", ","), ["line 4", "column moment_weight"]),
    "too-few": ("\n".join(GOOD.splitlines()[:4]) + "\n", ["3 blades", "n_blades = 6"]),
    "too-many": (GOOD + "B6,100.0,1000.0\n", ["7 blades", "n_blades = 6"]),
    "deviation-minus-1": (_dev_file(_with(DEVS, 1, -1.0)), ["line 3", "must be > -1"]),
    "deviation-text": (_dev_file().replace("-0.012", "abc"), ["line 3", "column deviation"]),
}.items():
    case(f"csv-{k}", text, words)
# fixed_slot: numbered 1..N
for k, (cell, words) in {
    "zero": ("0", ["line 2", "column fixed_slot", "slots are 1..6"]),
    "n-plus-1": ("7", ["line 2", "column fixed_slot", "slots are 1..6"]),
    "negative": ("-1", ["line 2", "column fixed_slot", "out of range"]),
    "text": ("first", ["line 2", "column fixed_slot", "not an integer"]),
    "float": ("1.5", ["line 2", "column fixed_slot", "not an integer"]),
    "huge": ("99999999999999999999", ["line 2", "column fixed_slot", "out of range"]),
}.items():
    text = _dev_file().replace("moment_weight\n", "moment_weight,fixed_slot\n")
    lines = text.splitlines()
    lines = [lines[0], lines[1] + "," + cell] + [ln + "," for ln in lines[2:]]
    case(f"fixed-slot-{k}", "\n".join(lines) + "\n", words)
case(
    "fixed-slot-taken-twice",
    _dev_file(fixed=[3, 3, 1, 2, 4, 5]),
    ["line 3", "column fixed_slot", "already taken"],
)

# bad [sequence] and [objective] keys
for k, (extra, words) in {
    "unknown-key": ({"acept_outliers": "true"}, ["[sequence] acept_outliers", "unknown key"]),
    "accept-outliers-string": ({"accept_outliers": '"yes"'}, ["[sequence] accept_outliers"]),
    "accept-outliers-int": ({"accept_outliers": "1"}, ["[sequence] accept_outliers"]),
    "effort-negative": ({"effort": "-1"}, ["[sequence] effort"]),
    "effort-zero": ({"effort": "0"}, ["[sequence] effort"]),
    "effort-text": ({"effort": '"max"'}, ["[sequence] effort"]),
    "effort-huge": ({"effort": "1e6"}, ["[sequence] effort", "100"]),
    "effort-inf": ({"effort": "inf"}, ["[sequence] effort"]),
    "seed-negative": ({"seed": "-1"}, ["[sequence] seed"]),
    "seed-float": ({"seed": "1.5"}, ["[sequence] seed"]),
    "seed-text": ({"seed": '"x"'}, ["[sequence] seed"]),
    "limit-negative": ({"balance_limit": "-1.0"}, ["[sequence] balance_limit"]),
    "limit-text": ({"balance_limit": '"50"'}, ["[sequence] balance_limit"]),
    "limit-nan": ({"balance_limit": "nan"}, ["[sequence] balance_limit"]),
    "unit-unknown": ({"moment_weight_unit": '"kg*m"'}, ["[sequence] moment_weight_unit"]),
    "unit-number": ({"moment_weight_unit": "1"}, ["[sequence] moment_weight_unit"]),
    "disc-short": ({"disc_unbalance": "[1.0]"}, ["[sequence] disc_unbalance"]),
    "disc-negative": ({"disc_unbalance": "[-1.0, 0.0]"}, ["[sequence] disc_unbalance"]),
    "disc-text": ({"disc_unbalance": '["a", 0.0]'}, ["[sequence] disc_unbalance"]),
    "fu-big": ({"frequency_uncertainty": "1.5"}, ["[sequence] frequency_uncertainty"]),
    "fu-negative": ({"frequency_uncertainty": "-0.1"}, ["[sequence] frequency_uncertainty"]),
    "mwu-big": ({"moment_weight_uncertainty": "2.0"}, ["[sequence] moment_weight_uncertainty"]),
    "nominal-zero": ({"nominal_frequency": "0"}, ["[sequence] nominal_frequency"]),
    "nominal-negative": ({"nominal_frequency": "-5.0"}, ["[sequence] nominal_frequency"]),
    "nominal-text": ({"nominal_frequency": '"100"'}, ["[sequence] nominal_frequency"]),
    "worst-text": ({"worst": '"yes"'}, ["[sequence] worst"]),
    "max-moves-negative": ({"max_moves": "-1"}, ["[sequence] max_moves"]),
    "max-moves-float": ({"max_moves": "1.5"}, ["[sequence] max_moves"]),
}.items():
    case(f"key-{k}", GOOD, words, config=_config(extra))
case(
    "key-sequence-not-table",
    GOOD,
    ["[sequence]"],
    config="sequence = 5\n" + MODEL,
)
case(
    "key-objective-kind",
    GOOD,
    ["[objective] kind"],
    config=_config().replace('kind = "nominal"', 'kind = "worst_case"'),
)
case(
    "key-fu-with-nominal",
    GOOD,
    ["[sequence] frequency_uncertainty"],
    config=_config({"frequency_uncertainty": "0.01"}),
)
case(
    "key-range-differs",
    GOOD,
    ["[objective] range"],
    config=_config({"frequency_uncertainty": "0.01"}).replace(
        'kind = "nominal"', 'kind = "perturbed"\nrange = 0.02'
    ),
)
case(
    "key-limit-without-weights",
    "serial,frequency\n" + "".join(f"B{i},{f}\n" for i, f in enumerate(FREQS)),
    ["[sequence] balance_limit", "moment_weight"],
)
# options
case("option-remove-without-replace", GOOD, ["--remove"], argv=["--remove", "B1"])
case("option-remove-unknown", DISC_DEV, ["--remove"], spares=SPARES_DEV, argv=["--remove", "ZZ"])
case("option-replace-free-disc", GOOD, ["--replace", "assembled disc"], spares=SPARES_FREQ)


def _run(tmp_path, capsys, blades, spares, config, argv):
    """Write the inputs, run ``patopt sequence`` in-process; (code, stderr, out folder)."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(config)
    bl = tmp_path / "blades.csv"
    (bl.write_bytes if isinstance(blades, bytes) else bl.write_text)(blades)
    args = ["sequence", str(cfg), "--blades", str(bl), "--output", str(tmp_path / "out")]
    if spares is not None:
        (tmp_path / "spares.csv").write_text(spares)
        args += ["--replace", str(tmp_path / "spares.csv")]
    capsys.readouterr()
    code = main(args + argv)
    return code, capsys.readouterr().err


def _refused(tmp_path, code, err, words):
    before = {p.name for p in tmp_path.iterdir()}
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("patopt: error: "), err
    missing = [w for w in words if w not in lines[0]]
    assert not missing, f"{missing} not in: {lines[0]}"
    assert not (tmp_path / "out").exists()  # nothing written
    assert {p.name for p in tmp_path.iterdir()} == before


@pytest.mark.parametrize("blades, spares, config, argv, words", CASES)
def test_bad_sequence_input(tmp_path, capsys, blades, spares, config, argv, words):
    code, err = _run(tmp_path, capsys, blades, spares, config, argv)
    _refused(tmp_path, code, err, words)


# -- files that are not files, for --blades and --replace ------------------------------


def _not_a_file(tmp_path, kind) -> str:
    p = tmp_path / "x.csv"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "directory":
        p.mkdir()
    elif kind == "dev-zero":
        return "/dev/zero"
    elif kind == "dev-null":
        return "/dev/null"
    elif kind == "loop":
        (tmp_path / "y.csv").symlink_to(p)
        p.symlink_to(tmp_path / "y.csv")
    elif kind == "self-loop":
        p.symlink_to(p)
    elif kind == "dangling":
        p.symlink_to(tmp_path / "gone.csv")
    elif kind == "missing":
        pass
    elif kind == "under-a-file":
        (tmp_path / "f").write_text("x")
        return str(tmp_path / "f" / "x.csv")
    elif kind == "link-to-fifo":
        os.mkfifo(tmp_path / "pipe")
        p.symlink_to(tmp_path / "pipe")
    return str(p)


NOT_FILES = [
    "fifo", "directory", "dev-zero", "dev-null", "loop", "self-loop", "dangling", "missing",
    "under-a-file", "link-to-fifo",
]  # fmt: skip


@pytest.mark.parametrize("option", ["--blades", "--replace"])
@pytest.mark.parametrize("kind", NOT_FILES)
def test_a_blade_file_that_is_not_a_file(tmp_path, capsys, kind, option):
    cfg = tmp_path / "c.toml"
    cfg.write_text(_config())
    bad = _not_a_file(tmp_path, kind)
    disc = tmp_path / "disc.csv"
    disc.write_text(DISC_DEV)
    args = ["sequence", str(cfg), "--output", str(tmp_path / "out")]
    args += ["--blades", bad] if option == "--blades" else ["--blades", str(disc), "--replace", bad]
    capsys.readouterr()
    code = main(args)  # returns at once: a FIFO is refused before it is opened
    err = capsys.readouterr().err
    _refused(tmp_path, code, err, [option])


@pytest.mark.parametrize(
    "where, value, words",
    [
        ("output-is-a-file", "file", ["--output", "is a file"]),
        ("output-under-a-file", "file/sub", ["--output", "is a file"]),
    ],
)
def test_a_bad_output_directory_is_refused_before_the_search(tmp_path, capsys, where, value, words):
    (tmp_path / "file").write_text("keep")
    cfg = tmp_path / "c.toml"
    cfg.write_text(_config())
    (tmp_path / "blades.csv").write_text(GOOD)
    capsys.readouterr()
    argv = ["sequence", str(cfg), "--blades", str(tmp_path / "blades.csv")]
    code = main(argv + ["--output", str(tmp_path / value)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert all(w in err for w in words), err
    assert (tmp_path / "file").read_text() == "keep"


# -- what is accepted and what is written ----------------------------------------------


def test_accept_outliers_lets_flagged_data_through(tmp_path, capsys):
    freqs = _with(FREQS, 3, FREQS[3] * 2 * math.pi)  # rad/s among Hz
    blades = _freq_file(freqs)
    code, err = _run(tmp_path, capsys, blades, None, _config(), [])
    assert code == 2 and "rad/s among Hz?" in err
    code, err = _run(tmp_path, capsys, blades, None, _config({"accept_outliers": "true"}), [])
    assert code == 0, err
    data = json.loads((tmp_path / "out" / "sequence.json").read_text())
    assert sorted(data["order"]) == [f"B{i}" for i in range(N)]


def test_utf8_with_a_byte_order_mark_is_read(tmp_path):
    p = tmp_path / "b.csv"
    p.write_bytes(b"\xef\xbb\xbf" + GOOD.replace("\n", "\r\n").encode())
    plain = tmp_path / "c.csv"
    plain.write_text(GOOD)
    a, b = read_blades(p, N), read_blades(plain, N)
    assert a.serials == b.serials and np.array_equal(a.deviations, b.deviations)
    assert a.lines == b.lines == (2, 3, 4, 5, 6, 7)


def test_written_files_quote_neutralise_and_escape(tmp_path, capsys):
    """A serial with a comma, quotes, formulas, a pipe, a backslash, backticks and a tag:
    sequence.csv reads back (csv module) to the same serials, with formula cells
    prefixed by ', numbers left as numbers; sequence.md keeps one cell per column."""
    serials = ["A,1", '=HYPERLINK("x")', "+SUM(A1)", "@cmd", "p|q\\r`s`", "<b>x</b>"]
    lines = ["serial,deviation,moment_weight"]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    for s, d, m in zip(
        serials, [-0.5 * x for x in (0.01, 0.02, 0.0, -0.01, 0.015, -0.02)], WEIGHTS
    ):
        w.writerow([s, repr(d), repr(m)])
    (tmp_path / "blades.csv").write_text("\n".join(lines) + "\n" + out.getvalue())
    cfg = tmp_path / "c.toml"
    cfg.write_text(_config())
    capsys.readouterr()
    argv = ["sequence", str(cfg), "--blades", str(tmp_path / "blades.csv")]
    assert main(argv + ["--output", str(tmp_path / "out")]) == 0, capsys.readouterr().err
    data = json.loads((tmp_path / "out" / "sequence.json").read_text())
    text = (tmp_path / "out" / "sequence.csv").read_text()
    assert text.startswith("# slots 1..N: slot 1 at the reference mark")
    rows = list(csv.reader(text.splitlines()[1:]))
    assert rows[0] == ["slot", "serial", "deviation", "moment_weight", "angle_deg"]
    assert all(len(r) == 5 for r in rows)
    body = rows[1:]
    assert [int(r[0]) for r in body] == list(range(1, N + 1))
    formula = set("=+-@\t\r")
    for r, serial in zip(body, data["order"]):
        expect = "'" + serial if serial[0] in formula else serial
        assert r[1] == expect
        for cell in r[2:]:  # numbers stay numbers, -0.005 included
            float(cell)
            assert not cell.startswith("'")
    assert any(r[2].startswith("-") for r in body)
    md = (tmp_path / "out" / "sequence.md").read_text()
    table = [ln for ln in md.splitlines() if ln.startswith("| ") and ln[2:3].isdigit()]
    table = table[:N]
    assert len(table) == N
    for ln in table:
        cells = [c for c in _md_cells(ln)]
        assert len(cells) == 5, ln
    assert "<b>" not in md and "&lt;b>" in md
    assert "p\\|q\\\\r\\`s\\`" in md


def _md_cells(line: str) -> list:
    """Split a Markdown table row on unescaped pipes."""
    cells, cur, esc = [], "", False
    for ch in line.strip()[1:-1]:
        if esc:
            cur += ch
            esc = False
        elif ch == "\\":
            cur += ch
            esc = True
        elif ch == "|":
            cells.append(cur)
            cur = ""
        else:
            cur += ch
    return cells + [cur]


# -- the reader under hypothesis --------------------------------------------------------

FIXTURE = HealthCheck.function_scoped_fixture
_SERIAL = st.text(
    alphabet=st.characters(
        blacklist_categories=("Cc", "Cs", "Zl", "Zp"), blacklist_characters="\ufeff"
    ),
    min_size=1,
    max_size=12,
).filter(lambda s: s == s.strip() and not s.startswith("#"))


@settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    serials=st.lists(_SERIAL, min_size=2, max_size=12, unique=True),
    data=st.data(),
)
def test_reader_round_trip(tmp_path, serials, data):
    """Any printable serials (commas, quotes, formulas, non-ASCII) written by the csv module
    read back exactly, in canonical order, whatever the row order."""
    n = len(serials)
    devs = data.draw(st.lists(st.floats(-0.1, 0.1), min_size=n, max_size=n))
    weights = data.draw(st.lists(st.floats(0, 1e6), min_size=n, max_size=n))
    perm = data.draw(st.permutations(range(n)))
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["serial", "deviation", "moment_weight"])
    for i in perm:
        w.writerow([serials[i], repr(devs[i]), repr(weights[i])])
    p = tmp_path / "h.csv"
    p.write_text(out.getvalue(), encoding="utf-8")
    b = read_blades(p, n)
    order = sorted(range(n), key=lambda i: serials[i])
    assert b.serials == tuple(serials[i] for i in order)
    assert b.deviations.tolist() == [devs[i] for i in order]
    assert b.moment_weights.tolist() == [weights[i] for i in order]


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(raw=st.binary(max_size=300) | st.text(max_size=200).map(lambda t: t.encode("utf-8")))
def test_reader_never_fails_other_than_config_error(tmp_path, raw):
    """Arbitrary bytes: a BladeSet or one ConfigError line, never another exception."""
    p = tmp_path / "r.csv"
    p.write_bytes(b"serial,frequency,moment_weight\n" + raw)
    try:
        b = read_blades(p)
        check_plausible(b)
    except ConfigError as exc:
        assert "\n" not in str(exc) and "r.csv" in str(exc)


def test_case_count():
    """The table holds the cases the report counts."""
    n = len(CASES) + 2 * len(NOT_FILES) + 2
    assert n >= 150, n
