"""What the import contracts in ``pyproject.toml`` cannot say.

The layers, "reports import no engine" and "kernels import nothing of patopt" are
``import-linter`` contracts (``lint-imports`` in CI, and :func:`test_import_contracts`
here). This file checks the rest: no import circle anywhere (registration included),
imports at the top of each module, a lazy package root, one command table, and
functions a reader can hold.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Third-party packages a module may import inside a function: optional extras and heavy
#: plotting/serving/FE libraries (README, "Dependencies").
LOCAL_OK = (
    "matplotlib",
    "fastapi",
    "sqlalchemy",
    "dask",
    "distributed",
    "uvicorn",
    "skfem",
    "meshio",
    "gmsh",
    "ansys",
    "cmaes",
    "httpx",
    "psycopg2",
    "starlette",
    "pydantic",
    "multipart",
    "numba",
    "tomli",
    "threadpoolctl",
    "resource",
    "fcntl",
    "msvcrt",
)
#: Modules that import their own layers on use: the lazy root, and the command line
#: (``patopt --help`` must not load numpy, scipy and numba).
LAZY_MODULES = {"patopt", "patopt.cli", "patopt.__main__"}
#: The longest function the library may have (tests, studies and benchmarks aside).
MAX_FUNCTION_LINES = 80


def _modules():
    for base in ("patopt", "objectives"):
        for path in sorted((ROOT / base).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


MODULES = list(_modules())
NAMES = {m for m, _ in MODULES}


def _own_imports(module: str, path: Path, top_level_only: bool):
    """(imported patopt/objectives module, line) pairs of ``module``."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{module}: relative import at line {node.lineno}"
            target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                yield (sub if sub in NAMES else target), node.lineno


def _graph():
    graph = {}
    for module, path in MODULES:
        graph[module] = {t for t, _ in _own_imports(module, path, False) if t in NAMES}
        graph[module].discard(module)
    return graph


def _cycles(graph):
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    sys.setrecursionlimit(10_000)

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    """A package's ``__init__`` importing its own submodules is not a circle; a
    submodule importing the package that imports it back is."""
    graph = _graph()
    # a submodule importing its parent package is the registration pattern: refuse it
    for module, targets in graph.items():
        parents = {module.rsplit(".", i)[0] for i in range(1, module.count(".") + 1)}
        bad = sorted(t for t in targets & parents if t != "patopt")
        assert not bad, f"{module} imports its own package {bad} (import the module itself)"
    assert _cycles(graph) == []


def test_import_contracts():
    """The import-linter contracts of pyproject.toml hold (CI also runs lint-imports)."""
    exe = Path(sys.executable).with_name("lint-imports")
    if not exe.exists():
        pytest.skip("import-linter is not installed (it comes with the test extra)")
    out = subprocess.run([str(exe)], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]


@pytest.mark.parametrize("module,path", MODULES, ids=[m for m, _ in MODULES])
def test_imports_are_at_the_top(module, path):
    """Only optional or heavy third-party packages (and imports tried for an optional
    feature) are imported inside functions, except in the lazy root and the command line."""
    if module in LAZY_MODULES:
        pytest.skip("lazy by design")
    tree = ast.parse(path.read_text())
    top = set(tree.body)
    # an import tried for an optional feature (try/except ImportError) may stay where used
    tried = {
        n for t in ast.walk(tree) if isinstance(t, ast.Try) for b in t.body for n in ast.walk(b)
    }
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)) and node not in top | tried:
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
            if not all((n or "").split(".")[0] in LOCAL_OK for n in names):
                bad.append(f"line {node.lineno}: {ast.unparse(node)}")
    # imports guarded at module level (try/except ImportError, version checks) are top too
    bad = [b for b in bad if not _guarded_at_module_level(tree, int(b.split(":")[0][5:]))]
    assert not bad, f"{module} imports inside functions: " + "; ".join(bad)


def _guarded_at_module_level(tree, line):
    for node in tree.body:
        if isinstance(node, (ast.If, ast.Try)) and node.lineno <= line <= node.end_lineno:
            return True
    return False


def test_root_is_lazy_and_help_loads_no_numerics():
    code = (
        "import sys, patopt, patopt.cli; "
        "heavy = [m for m in ('numpy', 'scipy', 'numba', 'pandas') if m in sys.modules]; "
        "print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_one_command_table():
    """The CLI's subcommands, the service's and the job table are the same names, and
    each entry is a job module with a ``prepare``."""
    import patopt.cli
    import patopt.jobs

    sub = next(
        a for a in patopt.cli.build_parser()._actions if a.__class__.__name__ == "_SubParsersAction"
    )
    jobs = set(patopt.jobs.COMMANDS)
    assert jobs <= set(sub.choices), jobs - set(sub.choices)
    for name, module in patopt.jobs.COMMANDS.items():
        assert module.__name__ == f"patopt.jobs.{name}"
        assert callable(module.prepare)


def test_objectives_import_alone_in_a_fresh_interpreter():
    """The old circle: ``from objectives import Perturbed`` first must work."""
    code = "from objectives import Perturbed; import patopt; print(patopt.LumpedDisc)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr


def _long_functions():
    for module, path in MODULES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    yield f"{module}.{node.name} ({n} lines)"


#: Functions still being split (issue 18): this list only shrinks.
NOT_YET_SPLIT = {
    "patopt.cli.build_parser",
    "patopt.config.space.parse_pattern",
    "patopt.config.space.parse_objective",
    "patopt.jobs.mc.run_mc",
    "patopt.jobs.pareto.parse_pareto",
    "patopt.jobs.pareto.run_pareto",
    "patopt.jobs.run.run_config",
    "patopt.jobs.study.study_config",
    "patopt.jobs.tolerance.prepare",
    "patopt.jobs.tolerance.run",
    "patopt.models.cyclic.__post_init__",
    "patopt.models.gyroscopic.state_space_modal_system",
    "patopt.models.reduced.__post_init__",
    "patopt.search.optuna_run.run_study",
    "patopt.search.pareto.pareto_search",
    "patopt.search.tolerance.pattern_tolerance",
    "patopt.service.app.create_app",
    "patopt.service.worker.run_job",
    "patopt.testing.check_model",
}


def test_functions_a_reader_can_hold():
    long = [f for f in _long_functions() if f.split(" (")[0] not in NOT_YET_SPLIT]
    assert not long, f"split these by their phases (at most {MAX_FUNCTION_LINES} lines): {long}"
