"""The notebooks run top to bottom at small settings (``JAXCELL_NOTEBOOK_SMALL=1``): their code
cells are executed in order in one namespace, as a kernel would, and their own assertions
(fitted values, the effect found) must hold."""

import json
import os

import pytest

NOTEBOOKS = os.path.join(os.path.dirname(__file__), "..", "notebooks")


def _notebooks():
    return sorted(f for f in os.listdir(NOTEBOOKS) if f.endswith(".ipynb"))


def test_there_are_notebooks():
    assert {"diagnosis.ipynb", "indentation_calibration.ipynb"} <= set(_notebooks())


@pytest.mark.parametrize("name", _notebooks())
def test_notebook_runs(name, monkeypatch, tmp_path):
    monkeypatch.setenv("JAXCELL_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.chdir(tmp_path)  # anything a notebook writes stays out of the checkout
    with open(os.path.join(NOTEBOOKS, name)) as f:
        cells = json.load(f)["cells"]
    namespace = {"__name__": "__main__"}
    for i, cell in enumerate(cells):
        if cell["cell_type"] != "code":
            continue
        source = "".join(cell["source"])
        try:
            exec(compile(source, f"{name}[cell {i}]", "exec"), namespace)
        except Exception as exc:
            raise AssertionError(f"{name}, cell {i} failed: {type(exc).__name__}: {exc}") from exc
