"""The aspiration and the transit-and-sweeps notebooks run top to bottom at small settings
(see ``test_notebooks.py``); their own assertions (L(t) against the converged values, the
threshold, T* against the stored study, Eq. 6.10 refitted) must hold."""

import pytest


@pytest.mark.parametrize("name", ["aspiration.ipynb", "transit_sweeps.ipynb"])
def test_notebook_runs(name, run_notebook):
    run_notebook(name)
