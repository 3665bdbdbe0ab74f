"""The notebooks execute headless (small settings), so they cannot rot."""

import nbformat
import pytest
from conftest import ROOT

NOTEBOOKS = ["pareto_front.ipynb", "large_mistuning.ipynb", "fe_mesh.ipynb"]


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(name, monkeypatch):
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("PATOPT_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(ROOT / "notebooks")}},
    )
    client.execute()
    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors
    # the notebook imports only the public API
    src = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    assert "patopt._" not in src and "from patopt." not in src and "patopt.search" not in src
