"""The one file resolver (patopt.io.resolver): what it opens, what it refuses, and that no
name leaves a sandbox (hypothesis)."""

from __future__ import annotations

import os
import string
import threading

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from patopt.errors import ConfigError
from patopt.io.resolver import OUTSIDE, FileResolver, resolver_for, sandbox


@pytest.fixture
def tree(tmp_path):
    """A job folder with a file, a subfolder, and links in and out; a secret outside."""
    job = tmp_path / "job"
    (job / "sub").mkdir(parents=True)
    (job / "a.csv").write_text("1,2\n")
    (job / "sub" / "b.csv").write_text("3\n")
    (tmp_path / "secret.csv").write_text("SECRET\n")
    os.symlink(tmp_path / "secret.csv", job / "out_link.csv")
    os.symlink(job / "a.csv", job / "in_link.csv")
    os.symlink(tmp_path, job / "up")
    os.symlink(job / "loop1", job / "loop2")
    os.symlink(job / "loop2", job / "loop1")
    os.mkfifo(job / "fifo.csv")
    return tmp_path


def _sandboxed(tree):
    return FileResolver(tree / "job", root=(tree / "job").resolve())


def test_reads_files_inside(tree):
    r = _sandboxed(tree)
    assert r.read_text("a.csv", "k") == "1,2\n"
    assert r.read_text("sub/b.csv", "k") == "3\n"
    assert r.read_text("sub/../a.csv", "k") == "1,2\n"
    assert r.read_text("in_link.csv", "k") == "1,2\n"  # a link that stays inside
    assert r.show(r.path("sub/b.csv", "k")) == "sub/b.csv"


@pytest.mark.parametrize(
    "name",
    ["out_link.csv", "up/secret.csv", "../secret.csv", "{abs}", "~/x", "..\\secret.csv", "C:x"],
)
def test_escapes_refused_alike(tree, name):
    r = _sandboxed(tree)
    name = name.replace("{abs}", str(tree / "secret.csv"))
    with pytest.raises(ConfigError) as err:
        r.read_bytes(name, "[model] mass")
    msg = str(err.value)
    assert msg == f"[model] mass: {name!r} is {OUTSIDE}"
    assert "SECRET" not in msg and "exist" not in msg


def test_a_missing_escape_reads_as_an_existing_one(tree):
    r = _sandboxed(tree)
    answers = set()
    for name in ("../secret.csv", "../no_such_file.csv"):
        with pytest.raises(ConfigError) as err:
            r.path(name, "k")
        answers.add(str(err.value).replace(name, "X"))
    assert len(answers) == 1


@pytest.mark.parametrize(
    "name, words",
    [
        ("fifo.csv", "a FIFO"),
        ("sub", "a directory"),
        ("loop1", "is "),
        ("missing.csv", "does not exist"),
    ],
)
def test_not_regular_files_refused_before_reading(tree, name, words):
    """A FIFO would block a reader forever: refused at once (the test would hang)."""
    for r in (_sandboxed(tree), FileResolver(tree / "job")):
        done = threading.Event()
        with pytest.raises(ConfigError, match=words):
            try:
                r.read_bytes(name, "k")
            finally:
                done.set()
        assert done.is_set()


def test_devices_and_size_limit(tree):
    cli = FileResolver(tree)
    with pytest.raises(ConfigError, match="a device"):
        cli.read_bytes("/dev/zero", "k")
    with pytest.raises(ConfigError, match="a device"):
        cli.read_bytes("/dev/null", "k")
    small = FileResolver(tree, max_bytes=3)
    with pytest.raises(ConfigError, match="larger than the limit of 3 bytes"):
        small.read_bytes("secret.csv", "k")


def test_cli_reads_any_readable_path(tree):
    r = FileResolver(tree / "job")
    assert r.read_text(str(tree / "secret.csv"), "k") == "SECRET\n"
    assert r.read_text("out_link.csv", "k") == "SECRET\n"
    assert r.read_text("../secret.csv", "k") == "SECRET\n"


def test_encodings(tree):
    r = FileResolver(tree)
    (tree / "bom.csv").write_bytes(b"\xef\xbb\xbf1,2\n")
    assert r.read_text("bom.csv", "k") == "1,2\n"
    (tree / "l1.csv").write_bytes("é\n".encode("latin-1"))
    with pytest.raises(ConfigError, match="not UTF-8 text .*with or without a byte-order mark"):
        r.read_text("l1.csv", "--blades", "CSV")


def test_sandbox_context_and_depth(tree):
    assert resolver_for(tree).root is None
    with sandbox(tree / "job"):
        r = resolver_for(tree / "job")
        assert r.root == (tree / "job").resolve()
        with pytest.raises(ConfigError, match="not allowed"):
            r.path(str(tree / "secret.csv"), "k")
        deep = r
        for _ in range(8):
            deep = deep.child(tree / "job" / "m.toml", "[model] source")
        with pytest.raises(ConfigError, match="levels deep"):
            deep.child(tree / "job" / "m.toml", "[model] source")
    assert resolver_for(tree).root is None


# -- hypothesis: no name reads outside the sandbox -------------------------------------

_PARTS = st.sampled_from(["..", ".", "sub", "a.csv", "up", "out_link.csv", "", "~", "x"])
_NAMES = st.one_of(
    st.lists(_PARTS, min_size=1, max_size=6).map("/".join),
    st.text(alphabet=string.printable + "é\u202e", max_size=40),
    st.lists(_PARTS, min_size=1, max_size=4).map(lambda p: "/" + "/".join(p)),
)


@settings(
    max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(name=_NAMES)
def test_no_name_leaves_the_sandbox(tree, name):
    r = _sandboxed(tree)
    root = (tree / "job").resolve()
    try:
        path = r.path(name, "k")
    except ConfigError as exc:
        msg = str(exc)
        assert "SECRET" not in msg and str(tree) not in msg.replace(repr(name)[1:-1], "")
        assert "\n" not in msg.replace(name, "")
        return
    real = path.resolve()
    assert real == root or root in real.parents
    assert r.read_bytes(name, "k") != b"SECRET\n"
