"""Is a fit's residual noise or structure? Statistics that estimate the noise from the data
itself, and where the structure sits (the diagnosis issue's first stage).

- ``difference_noise``: the noise level from second differences of the residual, insensitive
  to any smooth structure (a residual that is smooth on the sampling scale contributes
  O(h^2) to its second differences);
- ``runs_test``: Wald-Wolfowitz runs of the residual's signs about zero: too few runs means
  that neighbouring residuals share their sign (structure);
- ``lag_autocorrelation`` and ``durbin_watson``: serial correlation of neighbours;
- ``phase_summary``: RMS and mean residual per phase of the probe program (loading,
  unloading, hold), against the noise level.
"""

import dataclasses
import math
import statistics

import numpy as np

from jaxcell import ParameterError


def _as_residual(r, minimum=8):
    r = np.asarray(r, dtype=float).ravel()
    if r.size < minimum:
        raise ParameterError(f"residual has {r.size} points; at least {minimum} are needed")
    if not np.all(np.isfinite(r)):
        raise ParameterError("residual is not finite")
    return r


def difference_noise(r) -> float:
    """Noise standard deviation (same units as ``r``) from second differences: for white noise
    of variance s^2, r[i-1] - 2 r[i] + r[i+1] has variance 6 s^2. Robust: the median absolute
    deviation of the differences, scaled for a normal distribution."""
    r = _as_residual(r, 5)
    d2 = r[:-2] - 2.0 * r[1:-1] + r[2:]
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return mad / 0.6744897501960817 / math.sqrt(6.0)


@dataclasses.dataclass(frozen=True)
class RunsTest:
    runs: int
    expected: float
    z: float  # (runs - expected) / sd; strongly negative: residuals cluster by sign
    p_value: float  # two-sided, normal approximation


def runs_test(r) -> RunsTest:
    """Wald-Wolfowitz runs test on the signs of ``r`` (zeros dropped)."""
    r = _as_residual(r)
    s = np.sign(r[r != 0.0])
    n_pos, n_neg = int(np.sum(s > 0)), int(np.sum(s < 0))
    n = n_pos + n_neg
    if n_pos == 0 or n_neg == 0:
        return RunsTest(1, 1.0, -math.inf, 0.0)
    runs = 1 + int(np.sum(s[1:] != s[:-1]))
    mean = 2.0 * n_pos * n_neg / n + 1.0
    var = 2.0 * n_pos * n_neg * (2.0 * n_pos * n_neg - n) / (n * n * (n - 1.0))
    z = (runs - mean) / math.sqrt(var) if var > 0 else 0.0
    return RunsTest(runs, mean, z, math.erfc(abs(z) / math.sqrt(2.0)))


def lag_autocorrelation(r, lag: int = 1) -> float:
    """Sample autocorrelation of ``r`` at ``lag`` (about its mean)."""
    r = _as_residual(r)
    if not 1 <= lag < r.size:
        raise ParameterError(f"lag = {lag} must be in [1, {r.size - 1}]")
    c = r - r.mean()
    return float(c[:-lag] @ c[lag:] / (c @ c)) if c @ c > 0 else 0.0


def durbin_watson(r) -> float:
    """sum (r[i] - r[i-1])^2 / sum r^2: about 2 for white noise, near 0 for smooth structure."""
    r = _as_residual(r)
    return float(np.sum(np.diff(r) ** 2) / (r @ r)) if r @ r > 0 else 2.0


def phases(depth, *, tol=1e-9):
    """Label each point of a probe program by phase: 'loading' (depth increasing into the
    point), 'unloading' (decreasing), 'hold' (constant); the first point takes the label of the
    second."""
    d = np.asarray(depth, dtype=float)
    step = np.diff(d)
    scale = tol * max(float(np.max(np.abs(d))), 1e-300)
    labels = np.where(step > scale, "loading", np.where(step < -scale, "unloading", "hold"))
    return np.concatenate([labels[:1], labels]) if labels.size else np.array(["hold"] * d.size)


@dataclasses.dataclass(frozen=True)
class ResidualSummary:
    rmse: float
    noise: float  # from second differences
    ratio: float  # rmse / noise: about 1 for noise
    runs: RunsTest
    autocorrelation: float  # lag 1
    durbin_watson: float
    by_phase: dict  # phase -> {"points", "rmse", "mean"}
    structured: bool  # the decision

    def to_json(self) -> dict:
        return {
            "rmse_pN": self.rmse, "noise_pN": self.noise, "rmse_over_noise": self.ratio,
            "runs": self.runs.runs, "runs_expected": self.runs.expected, "runs_z": self.runs.z, "runs_p": self.runs.p_value,
            "autocorrelation_lag1": self.autocorrelation, "durbin_watson": self.durbin_watson,
            "by_phase": self.by_phase, "structured": self.structured,
        }


def summarise(r, depth=None, *, alpha=0.01) -> ResidualSummary:
    """Noise or structure? Structured when neighbouring residuals are related: the runs test
    finds too few sign runs, or the lag-1 autocorrelation is positive beyond its white-noise
    spread (z = rho sqrt(n)), each one-sided at level ``alpha``. ``ratio`` = RMS over the
    difference-based noise level measures how much of the residual the structure carries."""
    r = _as_residual(r)
    rmse = float(np.sqrt(np.mean(r * r)))
    noise = difference_noise(r)
    runs = runs_test(r)
    rho = lag_autocorrelation(r)
    z_alpha = _normal_quantile(1.0 - alpha)
    structured = bool(runs.z < -z_alpha or rho * math.sqrt(r.size) > z_alpha)
    by_phase = {}
    if depth is not None:
        labels = phases(depth)
        if labels.size != r.size:
            raise ParameterError(f"depth has {labels.size} points, the residual {r.size}")
        for name in ("loading", "unloading", "hold"):
            sel = labels == name
            if sel.any():
                by_phase[name] = {"points": int(sel.sum()), "rmse": float(np.sqrt(np.mean(r[sel] ** 2))), "mean": float(np.mean(r[sel]))}
    return ResidualSummary(rmse, noise, rmse / noise if noise > 0 else math.inf, runs, rho, durbin_watson(r), by_phase, structured)


def _normal_quantile(p: float) -> float:
    return statistics.NormalDist().inv_cdf(p)
