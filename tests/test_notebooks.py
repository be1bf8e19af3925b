"""The notebooks run top to bottom at tiny sizes (JAXDT_TINY=1), force no matplotlib backend (so
Jupyter shows their plots), and the quickstart displays the deployment animation."""

from __future__ import annotations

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
