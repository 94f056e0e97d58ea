"""Close the loop with measured data: fit the base model, decide whether the residual is noise
or structure, try the effects the model lacks, add the one that explains the residual, repeat.

Candidates are extensions of the jaxcell model (``fitting.model``): material ones (a parallel
spring, a second relaxation mode) and instrument ones (contact-point offset, force baseline
offset and tilt, viscous drag on the probe). Each is scored by the Bayesian information
criterion and by a block cross-validation error: the curve is cut into ``folds`` contiguous
blocks, and each block is predicted from a fit to the others (one Gauss-Newton step from the
full fit, which is exact for a linear model and close for a converged nonlinear one). An effect
is added when it lowers the BIC by more than ``bic_threshold`` (10: very strong evidence) and
the cross-validation error too; the loop stops when no candidate does. The residual
statistics (``fitting.residuals``) say whether what is left is noise or structure, and where
it sits. The diagnosis never sees a label: only the data decide.
"""

import dataclasses

import numpy as np

from jaxcell import ParameterError

from .data import ForceCurve
from .fit import FitResult, fit_least_squares, joint_residuals
from .model import EXTENSIONS, INSTRUMENT, IndentationModel
from .residuals import summarise

#: candidate effect -> (material extension or None, its free parameters)
CANDIDATES = {
    "long_term_modulus": ("long_term_modulus", ("G_inf",)),
    "second_relaxation_mode": ("second_mode", ("G_2", "mu_2")),
    "contact_offset": (None, ("contact_offset",)),
    "force_baseline": (None, ("force_offset", "force_tilt")),
    "probe_drag": (None, ("drag",)),
}


@dataclasses.dataclass(frozen=True)
class Candidate:
    name: str
    fit: FitResult | None
    bic: float
    cv_rmse: float
    error: str = ""


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    before: FitResult
    after: FitResult
    added: tuple
    rounds: tuple  # per round: (summary of the residual, tuple of Candidates)
    statement: str

    def to_json(self, scale: float = 1.0) -> dict:
        def fit_json(f):
            return {"rmse_pN": f.rmse, "rmse_relative": f.rmse / scale, "params": f.values, "ci95": {k: list(v) for k, v in f.ci95.items()}}

        rounds = []
        for summary, cands in self.rounds:
            rounds.append({"residual": summary.to_json(), "candidates": [
                {"name": c.name, "bic": c.bic, "cv_rmse_pN": c.cv_rmse, "rmse_pN": c.fit.rmse if c.fit else None, "error": c.error}
                for c in cands]})
        last = [c for _, cands in self.rounds for c in cands]
        return {
            "before": fit_json(self.before), "after": fit_json(self.after), "added": list(self.added),
            "candidates": [{"name": c.name, "score_bic": c.bic, "cv_rmse_pN": c.cv_rmse} for c in last],
            "rounds": rounds, "statement": self.statement,
        }


def bic(res: FitResult) -> float:
    n, k = res.residuals.size, len(res.free)
    return float(n * np.log(max(res.cost, 1e-300) / n) + k * np.log(n))


def cv_rmse(res: FitResult, folds: int = 4) -> float:
    """Block cross-validation RMSE (pN), each block predicted after one Gauss-Newton step of a
    fit to the other blocks, started from the full fit (``res.jacobian`` in the fitted
    coordinates)."""
    r, J = np.asarray(res.residuals), np.asarray(res.jacobian)
    n = r.size
    errors = []
    for block in np.array_split(np.arange(n), folds):
        keep = np.setdiff1d(np.arange(n), block)
        Jk, rk = J[keep], r[keep]
        step = -np.linalg.lstsq(Jk, rk, rcond=None)[0]
        errors.append(r[block] + J[block] @ step)
    e = np.concatenate(errors)
    return float(np.sqrt(np.mean(e * e)))


def diagnose(
    curves, *, model: IndentationModel | None = None, values: dict | None = None, free=("G", "mu"), candidates=None,
    folds: int = 4, alpha: float = 0.01, bic_threshold: float = 10.0, max_effects: int = 3, noise=None, max_steps: int = 40,
) -> Diagnosis:
    """Diagnose one or many force ``curves`` (fitted jointly, each scaled by its noise level)."""
    curves = [curves] if isinstance(curves, ForceCurve) else list(curves)
    if not curves:
        raise ParameterError("diagnose needs at least one force curve")
    model = IndentationModel() if model is None else model
    candidates = dict(CANDIDATES if candidates is None else {k: CANDIDATES[k] for k in candidates})
    values = {**model.defaults(), **(values or {})}
    depth = np.concatenate([c.depth_um for c in curves])
    scales = list(noise) if noise is not None else [1.0] * len(curves)

    def fit(extensions, free_names, start):
        m = dataclasses.replace(model, extensions=tuple(extensions))
        start = {**dataclasses.replace(model, extensions=()).defaults(), **start}
        for ext in extensions:  # a new extension starts relative to the current fit
            for name, (ref, factor) in EXTENSIONS[ext].items():
                start.setdefault(name, factor * start[ref])
        fns = [m.residuals(c, start) for c in curves]
        residual = joint_residuals(*fns, scales=scales) if len(fns) > 1 else fns[0]
        bounds = {n: (None, None) for n in free_names if n in INSTRUMENT}
        for ext in extensions:  # extension moduli and viscosities within 1e-3 ... 1e3 of their reference
            for name, (ref, _) in EXTENSIONS[ext].items():
                bounds[name] = (1e-3 * start[ref], 1e3 * start[ref])
        return fit_least_squares(residual, start, tuple(free_names), bounds=bounds, throw=False, max_steps=max_steps)

    extensions, free_now = [], list(free)
    current = fit(extensions, free_now, values)
    if not current.converged:
        raise ParameterError(f"diagnose: the base model's fit did not converge: {current.message}")
    before, added, rounds = current, [], []
    while True:
        summary = summarise(current.residuals, depth, alpha=alpha)
        if len(added) >= max_effects:
            rounds.append((summary, ()))
            break
        scored = []
        for name, (ext, params) in candidates.items():
            if name in added:
                continue
            ext_list = extensions + ([ext] if ext else [])
            try:
                res = fit(ext_list, free_now + list(params), {**current.values})
            except Exception as exc:  # a candidate the simulation cannot run is scored out
                scored.append(Candidate(name, None, np.inf, np.inf, str(exc).splitlines()[0]))
                continue
            if not res.converged:
                scored.append(Candidate(name, res, np.inf, np.inf, res.message))
                continue
            scored.append(Candidate(name, res, bic(res), cv_rmse(res, folds)))
        rounds.append((summary, tuple(scored)))
        best = min(scored, key=lambda c: c.bic) if scored else None
        if best is None or not (best.bic < bic(current) - bic_threshold and best.cv_rmse < cv_rmse(current, folds)):
            break
        added.append(best.name)
        ext, params = candidates[best.name]
        if ext:
            extensions.append(ext)
        free_now += list(params)
        current = best.fit
    final = summarise(current.residuals, depth, alpha=alpha)
    if not added:
        statement = ("the residual is noise and no candidate improves the fit: the base model is kept" if not final.structured
                     else "the residual has structure that no candidate explains: none is added")
    else:
        statement = f"added {', '.join(added)}; the residual is {'still structured' if final.structured else 'now noise'}"
    return Diagnosis(before, current, tuple(added), tuple(rounds), statement)
