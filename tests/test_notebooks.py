"""The notebooks run top to bottom at tiny sizes (JAXDT_TINY=1), force no matplotlib backend (so
Jupyter shows their plots), and the quickstart displays the deployment animation."""

from __future__ import annotations

import ast
import os
import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = pathlib.Path(__file__).resolve().parents[1] / "notebooks"
NAMES = ["quickstart", "twin_explorer", "reproduce"]


@pytest.mark.parametrize("name", NAMES)
def test_notebook_forces_no_backend(name):
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    sources = [c.source for c in nb.cells if c.cell_type == "code"]
    assert not [s for s in sources if "matplotlib.use(" in s or "%matplotlib agg" in s.lower()]


def _tiny(name: str) -> dict:
    """The ``tiny = dict(...)`` a notebook runs under JAXDT_TINY, as a literal."""
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    for cell in nb.cells:
        for node in ast.walk(ast.parse(cell.source)) if cell.cell_type == "code" else ():
            if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "tiny":
                call = node.value
                return {kw.arg: ast.literal_eval(kw.value) for kw in call.keywords}
    raise AssertionError(f"{name}: no tiny = dict(...)")


def test_tiny_notebooks_run_the_slam_tests_configuration():
    """The notebooks' CI runs are test_slam's batch (4 runs, 3 rounds) and single run, so their
    kernels compile nothing of DT-SLAM that the suite has not compiled already."""
    from test_slam import TINY

    assert _tiny("quickstart") == {**TINY, "rounds": 3}
    assert _tiny("twin_explorer") == TINY


# reproduce runs in tests/test_convergence.py on that module's saved run (it would otherwise
# train the same CI-sized convergence run a second time)
@pytest.mark.parametrize("name", [n for n in NAMES if n != "reproduce"])
def test_notebook_executes(name, tmp_path, monkeypatch):
    monkeypatch.setenv("JAXDT_TINY", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")  # the kernel inherits it: no display here
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    resources = {"metadata": {"path": str(tmp_path)}}
    NotebookClient(nb, timeout=600, kernel_name="python3", resources=resources).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    if name == "quickstart":
        assert any("image/gif" in o.get("data", {}) for o in outputs), (
            "no deployment animation shown"
        )
    assert os.environ["JAXDT_TINY"] == "1"
