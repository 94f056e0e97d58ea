"""Progress reporting: the fit's host loop reports each iteration, and the bar is quiet unless
stderr is a terminal or it is asked for."""

import io
import sys

import jax.numpy as jnp
import numpy as np
import pytest

from fitting import fit_least_squares
from jaxcell._progress import progress_bar


def test_fit_reports_every_iteration_and_bar_is_quiet_off_a_terminal(capsys, monkeypatch):
    t = np.linspace(0.0, 2.0, 30)
    data = 3.0 * np.exp(-t / 0.7)

    def residuals(v):
        return v["A"] * jnp.exp(-t / v["tau"]) - data

    calls = []
    res = fit_least_squares(residuals, {"A": 1.0, "tau": 2.0}, ("A", "tau"), progress=lambda it, **kw: calls.append((it, kw)))
    assert res.converged and res.values["tau"] == pytest.approx(0.7, rel=1e-8)
    assert [c[0] for c in calls] == list(range(1, res.iterations + 1))
    assert all("cost" in c[1] for c in calls)
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # not a terminal
    assert progress_bar(unit="step") is None
    monkeypatch.undo()
    bar = progress_bar(unit="step", desc="transit", enabled=True)
    for k in range(1, 4):
        bar(k, cost="1")
    bar.close()
    assert "transit" in capsys.readouterr().err
