"""Calibration of jaxcell models against measured force curves.

- ``fitting.data``: the force-curve data model, CSV and instrument-file loaders (afmformats),
  validation, baseline / contact-point / deflection preprocessing;
- ``fitting.model``: which jaxcell simulation a curve is compared with (cell or layer, probe,
  mesh) and its residual function;
- ``fitting.fit``: least squares with free, fixed, tied and bounded parameters
  (Levenberg-Marquardt, host loop or optimistix), multi-start, several curves at once,
  Laplace intervals and correlations, loss profiles, and optax minimisation.
"""

from .data import ForceCurve, load_afm, load_csv, preprocess, validate, write_csv
from .fit import CompiledResiduals, FitResult, Profile, fit_gradient, fit_least_squares, fit_multistart, joint_residuals, profile

__all__ = ["CompiledResiduals", "FitResult", "ForceCurve", "Profile", "fit_gradient", "fit_least_squares", "fit_multistart", "joint_residuals", "profile", "load_afm", "load_csv", "preprocess", "validate", "write_csv"]
