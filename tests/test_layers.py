"""Imports only go down the layers (README, "Architecture"); no import circle.

Each module's imports are read with ``ast`` (top-level and function-level alike) and
every import of a patopt or objectives module must be of the same or a lower layer.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: (layer number, name, module prefixes); a module takes the longest matching prefix.
LAYERS = [
    (
        0,
        "base",
        [
            "patopt._validation",
            "patopt.errors",
            "patopt.modal",
            "patopt.checkpoints",
            "patopt.storage",
            "patopt.interrupt",
            "patopt.outputs",
            "patopt._kernels",
            "patopt.io",
            "patopt.runners",
        ],
    ),
    (1, "models", ["patopt.models"]),
    (2, "engine", ["patopt.response", "patopt.testing"]),
    (3, "patterns", ["patopt.patterns"]),
    (4, "objectives and statistics", ["objectives", "patopt.stats", "patopt.sensitivities"]),
    (5, "search", ["patopt.search", "patopt.sequencing", "patopt.tolerance"]),
    (
        6,
        "settings and jobs",
        [
            "patopt.config",
            "patopt.settings",
            "patopt.search.space",
            "patopt.search.polish",
            "patopt.reports",
            "patopt.sequencing.job",
            "patopt.sequencing.study",
            "patopt.robust_jobs",
            "patopt.campbell",
            "patopt.jobs",
            "patopt.commands",
            "patopt.run",
            "patopt.mc",
            "patopt.pareto_run",
        ],
    ),
    (
        7,
        "reports and interfaces",
        ["patopt.cli", "patopt.__main__", "patopt.service"],
    ),
]


def layer_of(module: str):
    best = None
    for number, name, prefixes in LAYERS:
        for p in prefixes:
            if module == p or module.startswith(p + "."):
                if best is None or len(p) > best[2]:
                    best = (number, name, len(p))
    return best


def _modules():
    for base in ("patopt", "objectives"):
        for path in sorted((ROOT / base).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


def _imports(module: str, path: Path):
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [f"{target}.{a.name}" for a in node.names]
            # ``from . import x`` imports the submodule x when it is one
            for name in names:
                if name.endswith(".__version__"):
                    continue
                yield (name if layer_of(name) and _is_module(name) else target), node.lineno


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (ROOT / rel).with_suffix(".py").exists() or (ROOT / rel / "__init__.py").exists()


MODULES = [(m, p) for m, p in _modules() if m != "patopt"]  # the lazy root re-exports


def test_every_module_has_a_layer():
    missing = [m for m, _ in MODULES if layer_of(m) is None]
    assert not missing, f"add these modules to LAYERS (and the README table): {missing}"


@pytest.mark.parametrize("module,path", MODULES, ids=[m for m, _ in MODULES])
def test_imports_only_go_down(module, path):
    mine = layer_of(module)
    if mine is None:
        pytest.skip("no layer")
    bad = []
    for target, line in _imports(module, path):
        if not (target == "objectives" or target.startswith(("patopt", "objectives."))):
            continue
        if target == "patopt":
            bad.append(f"line {line}: imports the package root (import the module itself)")
            continue
        theirs = layer_of(target)
        if theirs is not None and theirs[0] > mine[0]:
            bad.append(f"line {line}: {target} ({theirs[1]}) from {mine[1]}")
    assert not bad, f"{module} imports upwards: " + "; ".join(bad)


def test_objectives_import_alone_in_a_fresh_interpreter():
    """The old circle: ``from objectives import Perturbed`` first must work."""
    import subprocess
    import sys

    code = "from objectives import Perturbed; import patopt; print(patopt.LumpedDisc)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr


def test_reports_compute_nothing():
    """Reports draw and write what a job computed: no engine, model, search or objective."""
    computing = (
        "patopt.response",
        "patopt.models",
        "patopt.search",
        "objectives",
        "patopt.stats",
        "patopt.sensitivities",
        "patopt.sequencing",
    )
    for module, path in MODULES:
        if module.startswith("patopt.reports"):
            bad = [t for t, _ in _imports(module, path) if t.startswith(computing)]
            assert not bad, f"{module} imports {bad}"
