"""The diagnosis loop (fit, residual, candidates, add the effect) on synthetic curves.

Same-mesh data (refinement 2, the fit's mesh; so without the mesh correction) with 1% noise:
this checks the decision logic and the candidate scoring, not the discretisation; the
finer-mesh version of the acceptance is ``benchmarks/studies/diagnosis.py``. Marked slow (each diagnosis fits the base model and five candidates, about ten
minutes on 2 cores): outside the default run, ``python -m pytest -q -m slow`` runs it."""

import numpy as np
import pytest

pytestmark = pytest.mark.slow

from fitting import ForceCurve
from fitting.diagnose import diagnose
from fitting.model import IndentationModel

MODEL = IndentationModel(refinement=2, max_depth_step=0.04)
TRUTH = {"G": 185.0, "mu": 31.0, "gamma": 31.0}


def _cycle(extra=None, seed=0, points=30):
    t = np.linspace(0.0, 2.0 / 5.1, points)
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    template = ForceCurve(t, depth, np.zeros_like(t))
    v = {**TRUTH, **(extra or {})}
    clean = np.asarray(MODEL.simulator(template, v)(v))
    noisy = clean + 0.01 * clean.max() * np.random.default_rng(seed).standard_normal(t.size)
    return ForceCurve(t, depth, noisy)


def test_no_missing_effect_keeps_the_base_model():
    d = diagnose(_cycle(), model=MODEL, values={"G": 150.0, "mu": 40.0}, mesh_correction=False)
    print(d.statement, d.to_json()["before"]["rmse_pN"])
    assert d.added == ()
    assert "noise" in d.statement


def test_an_undeclared_force_baseline_is_found_and_removed():
    """A residual force baseline (offset 12 pN, tilt -20 pN/um: 2% and 4% of the 540 pN peak)
    hidden in the data: the loop adds the baseline effect, recovers it within 3 standard
    errors, and the RMSE falls to the noise level (within 30%)."""
    curve = _cycle({"force_offset": 12.0, "force_tilt": -20.0}, seed=1)
    d = diagnose(curve, model=MODEL, values={"G": 150.0, "mu": 40.0}, mesh_correction=False)
    out = d.to_json()
    print(d.statement, out["before"]["rmse_pN"], out["after"]["rmse_pN"], out["candidates"])
    assert d.added[:1] == ("force_baseline",)
    sigma = 0.01 * np.max(curve.force_pN)
    assert d.after.rmse == pytest.approx(sigma, rel=0.3)
    assert d.before.rmse > 1.5 * d.after.rmse
    assert abs(d.after.values["force_offset"] - 12.0) < 3 * d.after.stderr["force_offset"]
