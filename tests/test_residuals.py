"""Residual statistics (noise or structure), against closed forms and Monte Carlo rates."""

import math

import numpy as np
import pytest

from fitting.residuals import difference_noise, durbin_watson, lag_autocorrelation, phases, runs_test, summarise
from jaxcell import ParameterError


def test_runs_test_closed_form_counts():
    """Signs + + - - + - + -: 6 runs; n+ = n- = 4, so 2 n+ n- / n + 1 = 5 are expected."""
    res = runs_test(np.array([1.0, 2.0, -1.0, -3.0, 0.5, -0.2, 1.0, -1.0]))
    assert res.runs == 6 and res.expected == pytest.approx(2 * 4 * 4 / 8 + 1)
    alternating = runs_test(np.array([1.0, -1.0] * 10))
    assert alternating.runs == 20 and alternating.z > 3
    blocks = runs_test(np.array([1.0] * 10 + [-1.0] * 10))
    assert blocks.runs == 2 and blocks.z < -3 and blocks.p_value < 1e-3


def test_difference_noise_ignores_smooth_structure():
    """White noise of sd 2 on top of a smooth curve 50 times larger: the second-difference
    estimate is within 10% of 2 (n = 400), the plain RMS is not."""
    x = np.linspace(0.0, 1.0, 400)
    r = 100.0 * np.sin(2 * np.pi * x) + 2.0 * np.random.default_rng(0).standard_normal(x.size)
    assert difference_noise(r) == pytest.approx(2.0, rel=0.10)
    assert np.sqrt(np.mean(r**2)) > 30.0


def test_white_noise_is_noise_and_smooth_structure_is_not():
    """Monte Carlo over 300 seeds (n = 40, alpha = 0.01, two one-sided tests): white noise is
    called structured in at most 3% of seeds (expected <= 2%); a sine period of amplitude 2
    noise levels added to it (variance 2) is called structured in at least 90%. Durbin-Watson is near
    2 for white noise and the lag-1 autocorrelation near 0."""
    n, seeds = 40, 300
    x = np.linspace(0.0, 1.0, n)
    false_pos = hits = 0
    dw, rho = [], []
    for seed in range(seeds):
        e = np.random.default_rng(seed).standard_normal(n)
        false_pos += summarise(e).structured
        hits += summarise(e + 2.0 * np.sin(2 * np.pi * x)).structured
        dw.append(durbin_watson(e))
        rho.append(lag_autocorrelation(e))
    print(f"false positives {false_pos}/{seeds}, detections {hits}/{seeds}")
    assert false_pos <= 0.03 * seeds
    assert hits >= 0.90 * seeds
    assert np.mean(dw) == pytest.approx(2.0, abs=0.1)
    assert abs(np.mean(rho)) < 0.05


def test_phase_labels_and_summary_by_phase():
    """A triangle then a hold: loading, unloading and hold points counted; a residual offset
    only during unloading shows up as that phase's mean."""
    depth = np.concatenate([np.linspace(0, 1, 11), np.linspace(0.9, 0.5, 5), np.full(5, 0.5)])
    labels = phases(depth)
    assert list(labels[:11]).count("loading") == 11 and (labels[11:16] == "unloading").all() and (labels[16:] == "hold").all()
    r = np.zeros(depth.size)
    r[11:16] = 3.0
    r += 0.01 * np.random.default_rng(1).standard_normal(r.size)
    s = summarise(r, depth)
    assert s.by_phase["unloading"]["mean"] == pytest.approx(3.0, abs=0.05)
    assert abs(s.by_phase["loading"]["mean"]) < 0.05 and s.by_phase["hold"]["points"] == 5
    assert s.structured
    with pytest.raises(ParameterError, match="at least"):
        summarise(np.ones(3))
    assert math.isfinite(s.to_json()["runs_z"])
