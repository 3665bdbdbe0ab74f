"""``patopt tolerance``, ``patopt sensitivity`` and the FE file readers against bad input.

Each case runs the CLI in-process and must end with exit 2 and one line
``patopt: error: ...`` naming the key, flag or file, before anything is written. Then
the output-set contract of the two commands: the manifest last, Ctrl-C (a set cancel
event) honoured with one line saying what was saved, and an interrupted rerun never
replacing a complete set (issue 19).
"""

from __future__ import annotations

import json
import os
import threading

import numpy as np
import pytest
from conftest import SMALL_LUMPED

from patopt.cli import main

PATTERN = "0.05,-0.05,0.02,0.0,-0.02,0.04,-0.04\n"
SEARCHED = '[pattern]\nfamily = "pseudo_linear"\n[pattern.search]\namplitude = [0.01, 0.2]\n'


def _files(tmp):
    return {p: p.stat().st_mtime_ns for p in tmp.rglob("*") if p.is_file()}


def _run(tmp, capsys, text, args, command):
    cfg = tmp / "c.toml"
    cfg.write_text(text)
    (tmp / "p.csv").write_text(PATTERN) if not (tmp / "p.csv").exists() else None
    before = _files(tmp)
    where = ["--json", str(tmp / "out" / "e.json")] if command == "evaluate" else ["--output"]
    if command != "evaluate":
        where.append(str(tmp / "out"))
    argv = [command, str(cfg), *where, *args]
    rc = main([a.replace("{tmp}", str(tmp)) for a in argv])
    err = capsys.readouterr().err
    after = _files(tmp)
    return rc, err, before, after


def _check(tmp_path, capsys, cases, command):
    """The problems of the cases (one line each); every case in its own folder."""
    problems = []
    for i, (text, args, words) in enumerate(cases):
        tmp = tmp_path / f"case{i}"
        tmp.mkdir()
        rc, err, before, after = _run(tmp, capsys, text, args, command)
        lines = err.strip().splitlines()
        bad = []
        if rc != 2:
            bad.append(f"exit {rc}")
        if len(lines) != 1 or not lines[0].startswith("patopt: error: "):
            bad.append("not one error line")
        if not any(w in err for w in words):
            bad.append(f"does not name {words}")
        if "Traceback" in err:
            bad.append("traceback")
        if after != before:
            bad.append(f"wrote {sorted(set(after) - set(before))}")
        if bad:
            problems.append(f"case {i} {args} {words}: {', '.join(bad)}: {err[-300:]}")
    return problems


def _tolerance_cases():
    base = SMALL_LUMPED
    cases = []
    for target in ["-1", "0", "nan", "inf", "-inf", "x", "1e400"]:
        cases.append((base, ["--target", target], ["--target", "target"]))
    cases.append((base, ["--target", "0.5"], ["--target"]))  # random mode: below 1
    for value in ["0", "1", "-0.1", "2", "nan", "inf"]:
        cases.append((base, ["--target", "2", "--max-range", value], ["--max-range"]))
        cases.append((base, ["--target", "2", "--exceedance", value], ["--exceedance"]))
    for key, value in [
        ("n_samples", "-5"),
        ("n_samples", "0"),
        ("n_samples", "5"),
        ("n_samples", "1000000000"),
        ("n_samples", '"many"'),
        ("n_samples", "10.5"),
        ("n_samples", "true"),
        ("n_sample", "100"),
        ("seed", '"x"'),
        ("seed", "-1"),
        ("seed", "1.5"),
        ("sed", "3"),
        ("distribution", '"cauchy"'),
        ("ranges", "[2.0]"),
        ("ranges", "[]"),
    ]:
        text = base + f"[mc]\n{key} = {value}\n"
        cases.append((text, ["--target", "2"], [f"[mc] {key}"]))
    for key, value in [
        ("seed", '"x"'),
        ("seed", "-3"),
        ("seed", "2.5"),
        ("n_trails", "5"),
        ("sampler", '"magic"'),
        ("workers", "0"),
        ("workers", "100000"),
    ]:
        text = base + f"[search]\n{key} = {value}\n"
        cases.append((text, ["--target", "2"], [f"[search] {key}"]))
    cases.append((base + "[mc]\nn_samples = 20\n[mc.x]\ny = 1\n", ["--target", "2"], ["[mc] x"]))
    cases.append((base + "mc = 3\n", ["--target", "2"], ["[mc]", "mc"]))
    # the pattern: files that are missing, not files, not numbers, the wrong length
    for name, words in [
        ("{tmp}/missing.csv", ["--deviations", "missing.csv"]),
        ("{tmp}", ["--deviations"]),
        ("/dev/zero", ["--deviations", "/dev/zero"]),
        ("/dev/null", ["--deviations", "/dev/null"]),
        ("{tmp}/fifo.csv", ["--deviations", "fifo"]),
        ("{tmp}/loop.csv", ["--deviations", "loop"]),
        ("{tmp}/short.csv", ["deviations"]),
        ("{tmp}/words.csv", ["deviations"]),
        ("{tmp}/latin1.csv", ["deviations"]),
        ("{tmp}/empty.csv", ["deviations"]),
    ]:
        cases.append((base, ["--target", "2", "--deviations", name], words))
    # searched pattern without best.json, and best.json that is not one
    cases.append((base + SEARCHED, ["--target", "2"], ["best.json", "[pattern]"]))
    # the output directory: checked before computing
    cases.append((base, ["--target", "2", "--output", "{tmp}/p.csv"], ["--output"]))
    return cases


def _sensitivity_cases():
    base = SMALL_LUMPED
    cases = []
    for name, words in [
        ("{tmp}/missing.csv", ["--deviations"]),
        ("/dev/zero", ["--deviations"]),
        ("/dev/null", ["--deviations"]),
        ("{tmp}/fifo.csv", ["--deviations"]),
        ("{tmp}/loop.csv", ["--deviations"]),
        ("{tmp}", ["--deviations"]),
        ("{tmp}/short.csv", ["deviations"]),
        ("{tmp}/words.csv", ["deviations"]),
        ("{tmp}/latin1.csv", ["deviations"]),
        ("{tmp}/empty.csv", ["deviations"]),
    ]:
        cases.append((base, ["--deviations", name], words))
    for key, value in [
        ("loss_factor", "-1"),
        ("n_blades", "0"),
        ("n_blade", "7"),
        ("coupling_stiffness", "nan"),
        ("mistuning", '"colour"'),
    ]:
        text = base.replace("[model]", f"[model]\n{key} = {value}", 1)
        if text.count(f"\n{key} =") > 1:  # set twice: not TOML
            text = base.replace(f"{key} = ", f"{key} = {value}\n#", 1)
        cases.append((text, [], [key, "config"]))
    cases.append((base + "[excitation2]\nx = 1\n", [], ["excitation2"]))
    cases.append((base, ["--output", "{tmp}/p.csv"], ["--output"]))
    return cases


def _fe_cases(tmp_path):
    """Model files and matrix files: not files, too big, complex, pattern-only, deep."""
    d = tmp_path / "fe"
    d.mkdir()
    write = {
        "huge.mtx": "%%MatrixMarket matrix coordinate real general\n1000000 1000000 1\n1 1 1\n",
        "complex.mtx": "%%MatrixMarket matrix coordinate complex general\n2 2 1\n1 1 1 2\n",
        "pattern.mtx": "%%MatrixMarket matrix coordinate pattern general\n2 2 1\n1 1\n",
        "nohead.mtx": "2 2 1\n1 1 1\n",
        "badsize.mtx": "%%MatrixMarket matrix coordinate real general\nx y z\n",
        "short.mtx": "%%MatrixMarket matrix coordinate real general\n2 2 3\n1 1 1\n",
        "words.csv": "a,b\nc,d\n",
        "deep.toml": "[model]\nx = " + "[" * 20_000 + "]" * 20_000 + "\n",
        "self.toml": '[model]\ntype = "reduced"\nsource = "self.toml"\n',
        "a.toml": '[model]\ntype = "reduced"\nsource = "b.toml"\n',
        "b.toml": '[model]\ntype = "reduced"\nsource = "a.toml"\n',
        "notoml.toml": "[model\n",
        "latin1.toml": None,
    }
    for name, text in write.items():
        if text is not None:
            (d / name).write_text(text)
    (d / "latin1.toml").write_bytes('[model]\ntype = "lumpé"\n'.encode("latin-1"))
    np.save(d / "c.npy", np.eye(2) * (1 + 1j))
    np.save(d / "s.npy", np.array([["a", "b"], ["c", "d"]]))
    with open(d / "hugehead.npy", "wb") as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f8", "fortran_order": False, "shape": (10**6, 10**6)}
        )
    os.mkfifo(d / "fifo.mtx")
    os.mkfifo(d / "fifo.toml")
    os.symlink(d / "loop.mtx", d / "loop.mtx")
    os.symlink(d / "loop.toml", d / "loop.toml")
    os.mkdir(d / "dir.mtx")
    cyclic = (
        '[model]\ntype = "cyclic"\nn_blades = 6\nsector_mass = "{m}"\n'
        "sector_stiffness = [[2.0, -1.0], [-1.0, 2.2]]\nblade_dofs = [0]\nforce_dofs = [0]\n"
        'response_dofs = [0]\nloss_factor = 0.003\nmistuning = "stiffness"\n'
        "[excitation]\nengine_orders = [1]\n"
    )
    cases = []
    for m in [
        "huge.mtx",
        "complex.mtx",
        "pattern.mtx",
        "nohead.mtx",
        "badsize.mtx",
        "short.mtx",
        "c.npy",
        "s.npy",
        "hugehead.npy",
        "fifo.mtx",
        "loop.mtx",
        "dir.mtx",
        "missing.mtx",
        "/dev/zero.mtx",
        "words.csv",
        "m.txt",
        "two.npz#K",
    ]:
        cases.append((cyclic.replace("{m}", str(d / m)), [], ["[model] sector_mass"]))
    for f in [
        "deep.toml",
        "self.toml",
        "a.toml",
        "notoml.toml",
        "latin1.toml",
        "fifo.toml",
        "loop.toml",
        "missing.toml",
        "/dev/zero",
        "/dev/null",
        str(d),
    ]:
        text = f'[model]\nfile = "{d / f if not f.startswith("/") else f}"\n'
        text += "[excitation]\nengine_orders = [1]\n"
        cases.append((text, [], ["[model]"]))
    return cases


@pytest.fixture
def inputs(tmp_path):
    """Pattern files each case folder may name (made per case by _prepare)."""
    return tmp_path


def _prepare(tmp):
    (tmp / "short.csv").write_text("0.1,0.2\n")
    (tmp / "words.csv").write_text("a,b,c,d,e,f,g\n")
    (tmp / "latin1.csv").write_bytes("é,0,0,0,0,0,0,0\n".encode("latin-1"))
    (tmp / "empty.csv").write_text("")
    os.mkfifo(tmp / "fifo.csv")
    os.symlink(tmp / "loop.csv", tmp / "loop.csv")


def _with_inputs(tmp_path, cases):
    for i in range(len(cases)):
        tmp = tmp_path / f"case{i}"
        tmp.mkdir()
        _prepare(tmp)
    return cases


def _check_prepared(tmp_path, capsys, cases, command):
    problems = []
    for i, (text, args, words) in enumerate(cases):
        tmp = tmp_path / f"case{i}"
        rc, err, before, after = _run(tmp, capsys, text, args, command)
        lines = err.strip().splitlines()
        bad = []
        if rc != 2:
            bad.append(f"exit {rc}")
        if len(lines) != 1 or not lines[0].startswith("patopt: error: "):
            bad.append("not one error line")
        if not any(w in err for w in words):
            bad.append(f"does not name {words}")
        if after != before:
            bad.append(f"wrote {sorted(str(p) for p in set(after) - set(before))}")
        if bad:
            problems.append(f"case {i} {args} {words}: {', '.join(bad)}: {err[-300:]}")
    return problems


#: how many bad inputs each surface tried (the closing note counts them)
TRIED = {}


def test_tolerance_bad_inputs(tmp_path, capsys):
    cases = _with_inputs(tmp_path, _tolerance_cases())
    problems = _check_prepared(tmp_path, capsys, cases, "tolerance")
    TRIED["tolerance"] = len(cases)
    assert not problems, "\n".join(problems)
    assert len(cases) >= 55


def test_sensitivity_bad_inputs(tmp_path, capsys):
    cases = _with_inputs(tmp_path, _sensitivity_cases())
    problems = _check_prepared(tmp_path, capsys, cases, "sensitivity")
    assert not problems, "\n".join(problems)
    assert len(cases) >= 17


def test_fe_file_bad_inputs(tmp_path, capsys):
    cases = _with_inputs(tmp_path, _fe_cases(tmp_path))
    problems = _check_prepared(tmp_path, capsys, cases, "evaluate")
    assert not problems, "\n".join(problems)
    assert len(cases) >= 28


# -- the output-set contract -------------------------------------------------------------


class _CancelAfter:
    """A cancel event that is set after ``n`` progress reports (Ctrl-C mid-run)."""

    def __init__(self, n):
        self.n, self.event = n, threading.Event()

    def progress(self, fraction, message):
        self.n -= 1
        if self.n <= 0:
            self.event.set()


def _job(command, tmp, options, text=SMALL_LUMPED):
    import patopt.jobs

    cfg = tmp / "c.toml"
    cfg.write_text(text)
    return patopt.jobs.prepare(command, str(cfg), options=options)


def _three_patterns(tmp):
    p = tmp / "three.csv"
    p.write_text(PATTERN + PATTERN.replace("0.05", "0.07") + PATTERN.replace("0.04", "0.01"))
    return str(p)


def test_sensitivity_set_manifest_last_and_complete(tmp_path):
    out = tmp_path / "out"
    res = _job("sensitivity", tmp_path, {"deviations": _three_patterns(tmp_path)}).execute(out)
    manifest = json.loads((out / "sensitivity.manifest.json").read_text())
    assert manifest["complete"] is True and res["complete"] is True
    assert set(manifest["files"]) == {"sensitivity.csv", "sensitivity.png"}
    assert (out / "sensitivity.manifest.json").stat().st_mtime_ns >= max(
        (out / n).stat().st_mtime_ns for n in manifest["files"]
    )
    assert len(res["patterns"]) == 3


def test_sensitivity_interrupted_saves_the_finished_patterns(tmp_path):
    out = tmp_path / "out"
    stop = _CancelAfter(2)  # the start line, then the first pattern
    job = _job("sensitivity", tmp_path, {"deviations": _three_patterns(tmp_path)})
    res = job.execute(out, progress=stop.progress, cancel=stop.event)
    assert res["complete"] is False and len(res["patterns"]) == 1
    assert "1/3 patterns" in res["saved"] and "sensitivity.csv" in res["saved"]
    manifest = json.loads((out / "sensitivity.manifest.json").read_text())
    assert manifest["complete"] is False
    import pandas as pd

    assert set(pd.read_csv(out / "sensitivity.csv")["pattern"]) == {"pattern_0"}


def test_an_interrupted_rerun_keeps_a_complete_set(tmp_path):
    out = tmp_path / "out"
    job = _job("sensitivity", tmp_path, {"deviations": _three_patterns(tmp_path)})
    job.execute(out)
    before = (out / "sensitivity.csv").read_bytes()
    stop = _CancelAfter(2)
    res = job.execute(out, progress=stop.progress, cancel=stop.event)
    assert res["complete"] is False and res["saved"].startswith("nothing")
    assert "is kept" in res["saved"]
    assert (out / "sensitivity.csv").read_bytes() == before
    assert json.loads((out / "sensitivity.manifest.json").read_text())["complete"] is True


def test_cli_ctrl_c_exit_130_and_one_line(tmp_path, capsys, monkeypatch):
    """A Ctrl-C (the CLI's cancel event set) ends with exit 130 and one 'saved' line."""
    import patopt.cli

    event = threading.Event()
    event.set()  # Ctrl-C before the first pattern: nothing saved, and it says so
    real = patopt.cli._job

    def job(command, args, **options):
        j = real(command, args, **options)
        run = j.execute
        j.execute = lambda out_dir=None, **kw: run(out_dir, cancel=event)
        return j

    monkeypatch.setattr(patopt.cli, "_job", job)
    cfg = tmp_path / "c.toml"
    cfg.write_text(SMALL_LUMPED)
    rc = main(["sensitivity", str(cfg), "--output", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    said = [line for line in err if line.startswith("patopt: interrupted")]
    assert rc == 130 and len(said) == 1 and said[0] == err[-1], err
    assert said[0].startswith("patopt: interrupted: saved nothing"), err
    assert not (tmp_path / "out" / "sensitivity.manifest.json").exists()


def test_tolerance_random_mode_honours_ctrl_c(tmp_path):
    out = tmp_path / "out"
    text = SMALL_LUMPED + "[mc]\nn_samples = 10\nseed = 1\n"
    stop = _CancelAfter(1)
    res = _job("tolerance", tmp_path, {"target": 1.5}, text).execute(
        out, progress=stop.progress, cancel=stop.event
    )
    assert res["complete"] is False and res["saved"].startswith("nothing (stopped at range 1/")
    assert not (out / "tolerance.manifest.json").exists()
    # and uninterrupted: the whole set, manifest last
    res = _job("tolerance", tmp_path, {"target": 1.5}, text).execute(out)
    manifest = json.loads((out / "tolerance.manifest.json").read_text())
    assert manifest["complete"] is True and res["complete"] is True
    assert set(manifest["files"]) == {"tolerance.json", "tolerance.csv", "tolerance.png"}


@pytest.mark.parametrize("kind", ["fifo", "loop", "directory", "zero", "latin1", "deep"])
@pytest.mark.parametrize("command", ["evaluate", "sensitivity", "tolerance"])
def test_config_file_that_is_not_one(tmp_path, capsys, kind, command):
    """The config itself: refused before reading (a FIFO would hang the command)."""
    path = tmp_path / "c.toml"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "loop":
        os.symlink(path, path)
    elif kind == "directory":
        path.mkdir()
    elif kind == "latin1":
        path.write_bytes("[model]\ntype = 'é'\n".encode("latin-1"))
    elif kind == "deep":
        path.write_text("x = " + "[" * 30_000 + "]" * 30_000 + "\n")
    else:
        path = "/dev/zero"
    argv = [command, str(path)] + (["--target", "2"] if command == "tolerance" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("patopt: error: config"), err
