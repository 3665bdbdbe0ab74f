"""The README and the documentation cannot rot.

Every plain ``python`` block of the README and of ``docs/guides/*.md`` runs here (from the
repository root); the pages of ``docs/`` with ``{code-cell}`` blocks are executed by the
documentation build instead (``sphinx-build -W``, in CI), so no other page of ``docs/`` may
hold a Python example that nothing runs. Every ``patopt COMMAND configs/...`` line shown
passes the CLI's validation, and the docstrings' ``>>>`` examples (rendered in the API
reference) run as doctests. The config reference is generated from the settings; a check
below makes sure it knows every settings section there is.
"""

import dataclasses
import importlib
import importlib.util
import pkgutil
import re

import pytest
from conftest import ROOT

import patopt

DOCS = ROOT / "docs"
_PLAIN = re.compile(r"```python\n(.*?)```", flags=re.S)
SOURCES = [ROOT / "README.md", *sorted((DOCS / "guides").glob("*.md"))]
BLOCKS = [
    (f"{path.relative_to(ROOT)} block {i}", code)
    for path in SOURCES
    for i, code in enumerate(_PLAIN.findall(path.read_text()))
]


def _pages():
    return [p for p in DOCS.rglob("*.md") if "_build" not in p.parts and "generated" not in p.parts]


def test_readme_has_a_python_example():
    assert any(name.startswith("README.md") for name, _ in BLOCKS)


@pytest.mark.parametrize("index", range(len(BLOCKS)), ids=[name for name, _ in BLOCKS])
def test_python_block_runs(index, monkeypatch):
    monkeypatch.chdir(ROOT)
    name, code = BLOCKS[index]
    exec(compile(code, name, "exec"), {})


def test_every_python_example_of_the_docs_is_executed():
    """A page outside docs/guides/ with a plain python block would be shown, not run."""
    unexecuted = [
        str(p.relative_to(ROOT))
        for p in _pages()
        if p.parent != DOCS / "guides"
        and _PLAIN.search(p.read_text())
        and "file_format: mystnb" not in p.read_text()
    ]
    executed_without_cells = [
        str(p.relative_to(ROOT))
        for p in _pages()
        if "file_format: mystnb" in p.read_text() and "```{code-cell}" not in p.read_text()
    ]
    assert not unexecuted and not executed_without_cells, (unexecuted, executed_without_cells)
    for p in _pages():
        if "file_format: mystnb" in p.read_text():
            assert not _PLAIN.search(p.read_text()), f"{p}: a plain python block, not run"


def test_readme_links_resolve():
    text = (ROOT / "README.md").read_text()
    links = re.findall(r"\]\((docs/[^)#]+)\)", text)
    assert links
    missing = [link for link in links if not (ROOT / link).exists()]
    assert not missing, missing


def _config_reference():
    spec = importlib.util.spec_from_file_location(
        "config_reference", DOCS / "_ext" / "config_reference.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_config_reference_covers_every_settings_section():
    """Every dataclass of patopt whose fields carry a validation rule is in the reference,
    and every key of it (and of every registered model) appears in the generated page."""
    ref = _config_reference()
    listed = {cls for _, cls, _ in ref.DECLARATIVE}
    found = set()
    for info in pkgutil.walk_packages(patopt.__path__, "patopt."):
        if info.name.startswith("patopt.service") or info.name == "patopt.__main__":
            continue  # the service's settings are flags, not config keys; __main__ runs
        module = importlib.import_module(info.name)
        for obj in vars(module).values():
            if (
                isinstance(obj, type)
                and dataclasses.is_dataclass(obj)
                and obj.__module__ == info.name
                and any("rule" in f.metadata for f in dataclasses.fields(obj))
            ):
                found.add(obj)
    assert found - listed == set(), f"settings missing from the config reference: {found - listed}"
    text = ref.markdown()
    for _, cls, _ in ref.DECLARATIVE:
        for f in dataclasses.fields(cls):
            assert f"`{f.name}`" in text
    from patopt.models.registry import MODEL_TYPES, model_schema

    for name in MODEL_TYPES:
        assert f'`type = "{name}"`' in text
        for key in model_schema(name).kinds:
            assert f"| `{key}` |" in text


_COMMAND = re.compile(
    r"(?:\.venv/bin/)?patopt (evaluate|run|study|pareto|mc|sequence|sensitivity|tolerance|campbell)"
    r" (configs/[^\s`]+)([^`\n#]*)"
)
COMMAND_LINES = sorted(
    {
        " ".join([m.group(1), m.group(2), *re.sub(r"[\\\[\]]", " ", m.group(3)).split()])
        for path in [ROOT / "README.md", *_pages()]
        for m in _COMMAND.finditer(path.read_text())
    }
)


def test_the_docs_show_command_lines():
    assert len(COMMAND_LINES) >= 10, COMMAND_LINES


@pytest.mark.parametrize("line", COMMAND_LINES)
def test_documented_command_line_validates(line, monkeypatch):
    """Every `patopt COMMAND configs/...` line of the README and the docs names a shipped
    config, real flags and files, and passes all the validation the CLI does before
    computing (the job's execute is replaced by a stop)."""
    from patopt.cli import main
    from patopt.jobs.contract import Job

    class Validated(SystemExit):
        pass

    def stop(self, *args, **kwargs):
        raise Validated(0)

    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(Job, "execute", stop)
    argv = line.split()
    with pytest.raises(Validated):
        code = main(argv)
        pytest.fail(f"{line!r} ended with exit code {code} before computing")


def _modules_with_examples():
    import objectives

    names = []
    for package in (patopt, objectives):
        prefix = package.__name__ + "."
        for info in pkgutil.walk_packages(package.__path__, prefix):
            spec = importlib.util.find_spec(info.name)
            if spec.origin and ">>> " in open(spec.origin, encoding="utf-8").read():
                names.append(info.name)
        if ">>> " in open(package.__file__, encoding="utf-8").read():
            names.append(package.__name__)
    return sorted(names)


@pytest.mark.parametrize("name", _modules_with_examples())
def test_docstring_examples_run(name, monkeypatch):
    """The ``>>>`` examples of the docstrings (shown in the API reference) run as doctests."""
    import doctest

    monkeypatch.chdir(ROOT)
    module = importlib.import_module(name)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(module, optionflags=flags, report=True)
    assert result.failed == 0, result  # (io.outputs marks its sketch +SKIP)


def test_api_reference_lists_every_public_name():
    """A name added to ``patopt.__all__`` or ``objectives.__all__`` must be added to the
    API reference page too (submodules and constants aside)."""
    import types

    import objectives

    text = (DOCS / "reference" / "api.md").read_text()
    missing = []
    for package in (patopt, objectives):
        for name in package.__all__:
            obj = getattr(package, name)
            if isinstance(obj, types.ModuleType) or not callable(obj):
                continue
            if f"   {package.__name__}.{name}\n" not in text:
                missing.append(f"{package.__name__}.{name}")
    assert not missing, missing
