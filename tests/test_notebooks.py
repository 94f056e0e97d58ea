"""The notebooks run top to bottom at small settings (``JAXCELL_NOTEBOOK_SMALL=1``): their code
cells are executed in order in one namespace, as a kernel would, and their own assertions
(fitted values, the effect found) must hold. The aspiration and transit notebooks run from
``test_notebooks_experiments.py``, so that two test workers share the load."""

import os

import pytest

NOTEBOOKS = os.path.join(os.path.dirname(__file__), "..", "notebooks")
EXPERIMENTS = {"aspiration.ipynb", "transit_sweeps.ipynb"}  # run by test_notebooks_experiments.py


def test_every_notebook_is_run_by_the_tests():
    found = {f for f in os.listdir(NOTEBOOKS) if f.endswith(".ipynb")}
    assert found == {"diagnosis.ipynb", "indentation_calibration.ipynb"} | EXPERIMENTS


# the diagnosis notebook runs a whole diagnosis: a long verification run (slow)
@pytest.mark.parametrize("name", [pytest.param("diagnosis.ipynb", marks=pytest.mark.slow), "indentation_calibration.ipynb"])
def test_notebook_runs(name, run_notebook):
    run_notebook(name)
