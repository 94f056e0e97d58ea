"""The separating experiment: when a diagnosis cannot tell its rivals apart (an
``Ambiguity``), the follow-up measurement that would separate them best.

A protocol (``Protocol``) is a load program the instrument can run, given as a measured curve
is (times and probe depths, s and um); the model predicts its forces with the probe of the
diagnosis. ``default_protocols`` builds a small library from the measured curve: deeper cycles
at the same speed, a slower and a faster cycle, and a hold at constant height after the
approach.

The criterion (``misfit``, ``rank_protocols``). Suppose rival A is true: the new data are
A's prediction plus noise. Rival B, refitted to the measured curves and the new data
together, is left with a misfit that the Gauss-Newton linearisation about B's fit gives in
closed form,

    S(A->B) = || (I - Q_B Q_B^T) r ||^2,

with r = (y_A - y_B) / sigma stacked over the measured points and the protocol's, and Q_B an
orthonormal basis of the columns of B's Jacobian (its free parameters, forward-mode
derivatives of the fit's own simulation) on the same points. S is the Gauss-Newton estimate
of the expected increase of B's least-squares cost, in units of the noise variance, over what
the noise alone leaves it (the expected cost difference to A is S + k_A - k_B for k free
parameters); with the BIC's parameter-count term it is the expected BIC difference,
BIC_B - BIC_A = S + (k_B - k_A)(ln n - 1) for n points. For models linear in their
parameters S is exactly the cost of B refitted to A's noise-free predictions; for the cell
model it is first order in the change of B's parameters. A protocol's separation is the
smaller of the two directions, min(S(A->B), S(B->A)) (over every ordered pair, for more than
two rivals): the separation it guarantees whichever rival is true. The protocols are ranked
by it (``propose_protocol``).

``simulate_protocol`` gives a protocol's curve under a model (a rival's fitted values, or
the true model of a synthetic study) with seeded noise: the new data of the proposed
measurement, to diagnose jointly with the measured curves (``fitting.diagnose.diagnose``).
"""

import dataclasses
import math

import jax
import numpy as np

from jaxcell import ParameterError
from jaxcell.solvers.linear import run_compiled

from .data import ForceCurve
from .diagnose import Ambiguity, Diagnosis, DEFAULT_CANDIDATES, CANDIDATES, _absent, _num, superset_model
from .fit import CompiledResiduals, FitResult, joint_residuals
from .model import IndentationModel
from .residuals import difference_noise

#: relative singular value below which a direction of a rival's (column-normalised) Jacobian
#: counts as absent: the parameters that the points cannot tell apart span one direction
RANK_TOLERANCE = 1e-10


@dataclasses.dataclass(frozen=True, eq=False)
class Protocol:
    """A load program: the probe's depth ``depth_um`` (um, from the contact) at times
    ``time_s`` (s, strictly increasing), followed piecewise-linearly, and the force read at
    those times; ``name`` (short, unique in a library) and ``description`` (in words)."""

    name: str
    description: str
    time_s: np.ndarray
    depth_um: np.ndarray

    def __post_init__(self):
        if not (isinstance(self.name, str) and self.name.strip()):
            raise ParameterError(f"Protocol name = {self.name!r}; expected a non-empty string")
        object.__setattr__(self, "time_s", np.asarray(self.time_s, dtype=float))
        object.__setattr__(self, "depth_um", np.asarray(self.depth_um, dtype=float))
        self.curve()  # validates the times and depths as a curve's (ParameterError)

    def __len__(self):
        return self.time_s.size

    def curve(self) -> ForceCurve:
        """The program as a ``ForceCurve`` with zero forces (the model's template)."""
        return ForceCurve(self.time_s, self.depth_um, np.zeros_like(self.time_s), {"source": f"protocol {self.name}"})

    def to_json(self) -> dict:
        return {"name": self.name, "description": self.description, "points": len(self),
                "time_s": self.time_s.tolist(), "depth_um": self.depth_um.tolist()}


def _moving(depth: np.ndarray) -> np.ndarray:
    """Which intervals of a program move the probe (the others hold it)."""
    scale = max(float(np.max(np.abs(depth))), 1e-12)
    return np.abs(np.diff(depth)) > 1e-9 * scale


def retimed(curve, *, depth_factor: float = 1.0, speed_factor: float = 1.0):
    """(times s, depths um) of ``curve``'s program with every depth x ``depth_factor`` and the
    probe's speed x ``speed_factor``: each interval that moves the probe lasts
    depth_factor / speed_factor times as long, a hold as long as before. The points are the
    curve's, so the program's corners are kept."""
    t, d = np.asarray(curve.time_s, dtype=float), np.asarray(curve.depth_um, dtype=float)
    for name, v in (("depth_factor", depth_factor), ("speed_factor", speed_factor)):
        if not (isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v) and v > 0):
            raise ParameterError(f"{name} = {v!r}; expected a finite number > 0")
    dt = np.diff(t)
    dt = np.where(_moving(d), dt * depth_factor / speed_factor, dt)
    return t[0] + np.concatenate([[0.0], np.cumsum(dt)]), d * depth_factor


def with_hold(curve, hold_s: float):
    """(times s, depths um) of ``curve``'s program with the probe held at its deepest point
    for ``hold_s`` (s) more (at constant height: the program's depth stays, a compliant probe
    creeps into the cell as its force relaxes), sampled at the approach's mean interval (at
    least 2 and at most ``len(curve)`` new points), then the rest of the program as before."""
    t, d = np.asarray(curve.time_s, dtype=float), np.asarray(curve.depth_um, dtype=float)
    if not (isinstance(hold_s, (int, float, np.integer, np.floating)) and np.isfinite(hold_s) and hold_s > 0):
        raise ParameterError(f"hold_s = {hold_s!r}; expected a duration > 0 s")
    peak = int(np.argmax(d))
    if peak == 0:
        raise ParameterError("with_hold: the program starts at its deepest point; a hold after the approach needs an approach")
    end = peak  # the last point of a hold already there
    while end + 1 < t.size and not _moving(d[end:end + 2])[0]:
        end += 1
    n_hold = int(min(max(round(hold_s / ((t[peak] - t[0]) / peak)), 2), t.size))
    start = t[end]
    hold_t = start + hold_s * np.arange(1, n_hold + 1) / n_hold
    rest_t = t[end + 1:] - start + hold_t[-1]
    return np.concatenate([t[:end + 1], hold_t, rest_t]), np.concatenate([d[:end + 1], np.full(n_hold, d[end]), d[end + 1:]])


def default_protocols(curve, *, depth_factors=(1.5, 2.0), speed_factors=(0.25, 4.0), hold_factor: float | None = 4.0) -> tuple:
    """The default library built from a measured ``curve`` (``ForceCurve``): a cycle to each of
    ``depth_factors`` x its deepest point at the same speed, a cycle at each of
    ``speed_factors`` x its speed to the same depth, and (``hold_factor`` not None) its program
    with a hold at constant height after the approach, ``hold_factor`` x the approach's
    duration (longer than a hold already there by as much)."""
    depth, speed = float(np.max(curve.depth_um)), _speed(curve)
    out = []
    for k in depth_factors:
        t, d = retimed(curve, depth_factor=k)
        out.append(Protocol(f"deeper x{k:g}", f"a cycle to {_num(k * depth)} um ({k:g} x the deepest measured, {_num(depth)} um) "
                                             f"at the same speed ({_num(speed)} um/s)", t, d))
    for s in speed_factors:
        t, d = retimed(curve, speed_factor=s)
        out.append(Protocol(f"speed x{s:g}", f"a cycle to the same depth ({_num(depth)} um) at {s:g} x the speed "
                                            f"({_num(s * speed)} um/s)", t, d))
    if hold_factor is not None:
        if not (isinstance(hold_factor, (int, float, np.integer, np.floating)) and np.isfinite(hold_factor) and hold_factor > 0):
            raise ParameterError(f"hold_factor = {hold_factor!r}; expected a number > 0 or None")
        peak = int(np.argmax(curve.depth_um))
        if peak > 0:
            hold = float(hold_factor) * float(curve.time_s[peak] - curve.time_s[0])
            t, d = with_hold(curve, hold)
            out.append(Protocol("hold", f"the cycle with the depth held at {_num(depth)} um for {_num(hold)} s more after the "
                                        "approach (constant height)", t, d))
    return tuple(out)


def simulate_protocol(model: IndentationModel, values: dict, protocol, *, noise: float = 0.0, seed: int = 0) -> ForceCurve:
    """The force curve that ``protocol`` (a ``Protocol`` or a ``ForceCurve``: its times, s, and
    depths, um) gives under ``model`` (an ``IndentationModel`` with the extensions, and the
    compliant probe, that ``values`` set) at the parameters ``values`` (the model's defaults
    fill in the others; a rival's ``fit.values`` on the diagnosis's ``superset_model``), plus
    Gaussian noise of standard deviation ``noise`` (pN) drawn by
    ``numpy.random.default_rng(seed)``: forces = simulated + noise x standard_normal(points).
    The simulation is compiled for the program (``jax.jit``); one that fails raises a
    ``ParameterError``."""
    if not isinstance(model, IndentationModel):
        raise ParameterError(f"model = {type(model).__name__}; expected a fitting.model.IndentationModel")
    if isinstance(protocol, Protocol):
        curve, name = protocol.curve(), protocol.name
    elif isinstance(protocol, ForceCurve):
        curve, name = ForceCurve(protocol.time_s, protocol.depth_um, np.zeros_like(protocol.time_s), dict(protocol.meta)), "the curve"
    else:
        raise ParameterError(f"protocol = {type(protocol).__name__}; expected a fitting.propose.Protocol or a ForceCurve")
    if not (isinstance(noise, (int, float, np.integer, np.floating)) and np.isfinite(noise) and noise >= 0):
        raise ParameterError(f"noise = {noise!r}; expected a noise level >= 0 pN")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ParameterError(f"seed = {seed!r}; expected an integer >= 0")
    values = dict(values)
    simulate = model.simulator(curve, values)  # refuses parameters the model lacks (ParameterError)
    force, why = run_compiled(lambda: np.asarray(jax.jit(simulate)(values), dtype=float))
    if why or not np.all(np.isfinite(force)):
        raise ParameterError(f"simulate_protocol: the simulation of {name} fails at the given values ({why or 'non-finite forces'})")
    if noise > 0:
        force = force + float(noise) * np.random.default_rng(int(seed)).standard_normal(force.size)
    meta = {**curve.meta, "source": f"simulated {name}" + (f", noise {_num(noise)} pN (seed {int(seed)})" if noise > 0 else "")}
    return ForceCurve(curve.time_s, curve.depth_um, force, meta)


def _speed(curve) -> float:
    """The probe's fastest speed in the program (um/s)."""
    return float(np.max(np.abs(np.diff(curve.depth_um) / np.diff(curve.time_s))))


@dataclasses.dataclass(frozen=True)
class PairSeparation:
    """One direction of a pair of rivals: if ``true`` holds, ``refitted`` is left with an
    expected cost increase ``chi2`` (noise variances, ``separation``) and an expected BIC
    ``delta_bic`` above it."""

    true: str
    refitted: str
    chi2: float
    delta_bic: float

    def to_json(self) -> dict:
        num = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {"true": self.true, "refitted": self.refitted, "chi2": num(self.chi2), "delta_bic": num(self.delta_bic)}


@dataclasses.dataclass(frozen=True)
class ProtocolScore:
    """A protocol's expected separation of the rivals: ``separation`` the smallest ``chi2`` of
    its ``pairs`` (every ordered pair of rivals), ``delta_bic`` the smallest expected BIC
    difference; ``points`` the measured and the new points together; ``error`` why it could
    not be scored (the simulation fails; its separation is then nan)."""

    protocol: Protocol
    separation: float
    delta_bic: float
    pairs: tuple
    points: int
    error: str = ""

    def to_json(self) -> dict:
        num = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {**self.protocol.to_json(), "separation": num(self.separation), "delta_bic": num(self.delta_bic),
                "total_points": self.points, "pairs": [p.to_json() for p in self.pairs], "error": self.error}


@dataclasses.dataclass(frozen=True)
class Proposal:
    """The follow-up measurement for one ambiguity: the protocols ``ranked`` by their expected
    separation of the ``rivals`` (the best first, those that could not be scored last), the
    ``best`` one and its ``separation`` (noise variances, ``fitting.propose``), the separation
    the measured curves give alone (``measured_only``), and the noise levels used (pN: each
    measured curve's, then the new points')."""

    round: int
    rivals: tuple
    ranked: tuple
    measured_only: float
    noise: tuple
    protocol_noise: float

    @property
    def best(self) -> ProtocolScore:
        return self.ranked[0]

    @property
    def separation(self) -> float:
        """The best protocol's expected separation (noise variances)."""
        return self.best.separation

    def to_json(self) -> dict:
        num = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {"round": self.round, "rivals": list(self.rivals), "best": self.best.protocol.name,
                "expected_separation": num(self.separation), "expected_delta_bic": num(self.best.delta_bic),
                "measured_only": num(self.measured_only), "noise_pN": [num(v) for v in self.noise], "protocol_noise_pN": num(self.protocol_noise),
                "protocols": [s.to_json() for s in self.ranked]}

    def report_lines(self) -> list:
        """The proposal as lines of text: the best protocol and its expected separation, then
        the ranked table (each direction: S(A->B), A true and B refitted)."""
        best = self.best
        lines = [f"round {self.round}: to separate {' and '.join(self.rivals)}, measure {best.protocol.name} "
                 f"({best.protocol.description}): expected separation {_num(best.separation)} noise variances "
                 f"(expected BIC difference {_num(best.delta_bic)}; the measured curves alone: {_num(self.measured_only)}); "
                 "S(A->B): the expected misfit of B refitted when A is true"]
        pairs = [f"S({p.true}->{p.refitted})" for p in best.pairs]
        width = max([len(s.protocol.name) for s in self.ranked] + [8])
        lines.append(f"  {'protocol':<{width}}  {'points':>6}  {'separation':>10}  {'delta BIC':>9}  " + "  ".join(pairs))
        for s in self.ranked:
            text = f"  {s.protocol.name:<{width}}  {len(s.protocol):>6}  {_num(s.separation):>10}  {_num(s.delta_bic):>9}  "
            text += "  ".join(f"{_num(p.chi2):>{len(h)}}" for p, h in zip(s.pairs, pairs))
            lines.append(text.rstrip() + (f"  ({s.error})" if s.error else ""))
        return lines


class _Scaled:
    """Compiled residuals divided by a noise level ``scale`` (their derivatives too)."""

    def __init__(self, residual: CompiledResiduals, scale: float):
        self.residual, self.scale, self.values = residual, float(scale), residual.values

    def __call__(self, values):
        return np.asarray(self.residual(values)) / self.scale

    def value_and_directional(self, values, directions):
        r, d = self.residual.value_and_directional(values, directions)
        return np.asarray(r) / self.scale, np.asarray(d) / self.scale


def _linearised(residual: CompiledResiduals, fit: FitResult):
    """(residuals (m,), Jacobian (m, k)) of ``residual`` at ``fit.values``, in the directions of
    its free parameters that are not on a bound (``fit.at_bound``: held there, as in
    ``fitting.diagnose.cv_score``), from one forward-mode simulation; non-finite (nan) where
    the simulation fails."""
    moving = [n for n in fit.free if n not in set(fit.at_bound)]
    values = {n: v for n, v in fit.values.items() if n in residual.values}
    if moving:
        eye = np.eye(len(moving))
        out, why = run_compiled(lambda: tuple(np.asarray(a) for a in residual.value_and_directional(
            values, {n: eye[i] for i, n in enumerate(moving)})))
        if why:
            return None, None, why
        r, d = out
        return r, d.T, ""
    out, why = run_compiled(lambda: np.asarray(residual(values)))
    return (None, None, why) if why else (out, np.zeros((out.size, 0)), "")


def misfit(r, J) -> float:
    """|| (I - Q Q^T) r ||^2 for Q an orthonormal basis of the columns of ``J`` (m, k): the
    least-squares cost of ``r`` once the columns of J have taken what they can. The columns are
    scaled to unit length first, so that the rank (``RANK_TOLERANCE``) does not depend on the
    parameters' units or coordinates (which scale the columns, not the span)."""
    r, J = np.asarray(r, dtype=float), np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != r.size:
        raise ParameterError(f"misfit: the Jacobian has shape {J.shape} for {r.size} residuals")
    if J.shape[1] == 0:
        return float(r @ r)
    norms = np.linalg.norm(J, axis=0)
    J = J[:, norms > 0.0] / norms[norms > 0.0]
    if J.shape[1] == 0:
        return float(r @ r)
    U, s, _ = np.linalg.svd(J, full_matrices=False)
    Q = U[:, s > RANK_TOLERANCE * s[0]]
    e = r - Q @ (Q.T @ r)
    return float(e @ e)


def _names(rivals) -> list:
    return [getattr(r, "name", f"rival {i + 1}") for i, r in enumerate(rivals)]


def _check_rivals(rivals) -> tuple:
    rivals = tuple(rivals)
    if len(rivals) < 2:
        raise ParameterError(f"{len(rivals)} rival(s); a separating experiment needs at least 2")
    for c in rivals:
        fit = getattr(c, "fit", None)
        if not isinstance(fit, FitResult):
            raise ParameterError(f"rival {getattr(c, 'name', c)!r} has no fit (fit = {fit!r}); every rival needs its FitResult")
        bad = [n for n, v in fit.values.items() if not np.isfinite(float(v))]
        if bad:
            raise ParameterError(f"rival {c.name!r}: its fitted values are not finite ({', '.join(bad)})")
    names = _names(rivals)
    if len(set(names)) != len(names):
        raise ParameterError(f"rivals = {names}: each rival must be named once")
    return rivals


def rank_protocols(rivals, measured, protocols, residual_for, *, round_number: int = 1, noise=(), protocol_noise=float("nan"),
                   progress=None) -> Proposal:
    """The ``Proposal`` for ``rivals`` (``Candidate``-like: ``name`` and ``fit``, a
    ``FitResult``) from residual functions: ``measured`` (a ``CompiledResiduals`` over the
    measured points, each divided by its noise level) and ``residual_for(protocol)`` (the same
    over a protocol's points: its simulated forces over the noise). Every rival is linearised
    (``_linearised``) once on the measured points and once on each protocol's; S(A->B) is
    ``misfit`` of the stacked r = residual_A - residual_B (the measured forces cancel) against
    B's stacked Jacobian. ``progress(message)`` hears each protocol's score."""
    rivals = _check_rivals(rivals)
    protocols = _check_protocols(protocols)
    names = _names(rivals)
    say = progress or (lambda msg: None)
    base = [_linearised(measured, c.fit) for c in rivals]
    failed = [f"{n}: {b[2]}" for n, b in zip(names, base) if b[0] is None or not np.all(np.isfinite(b[0]))]
    if failed:
        raise ParameterError(f"the simulation of the measured curves fails at a rival's fitted values ({'; '.join(failed)})")
    m0 = base[0][0].size
    ks = [len(c.fit.free) for c in rivals]

    def pairs_of(parts, n):
        out = []
        for a in range(len(rivals)):
            for b in range(len(rivals)):
                if a == b:
                    continue
                r = np.concatenate([p[a][0] for p in parts]) - np.concatenate([p[b][0] for p in parts])
                J = np.concatenate([p[b][1] for p in parts])
                chi2 = misfit(r, J) if np.all(np.isfinite(r)) and np.all(np.isfinite(J)) else float("nan")
                out.append(PairSeparation(names[a], names[b], chi2, chi2 + (ks[b] - ks[a]) * (math.log(n) - 1.0)))
        return tuple(out)

    def smallest(pairs, key):
        values = [getattr(p, key) for p in pairs]
        return float(min(values)) if values and all(np.isfinite(values)) else float("nan")

    measured_only = smallest(pairs_of([base], m0), "chi2")
    scores = []
    for protocol in protocols:
        n = m0 + len(protocol)
        try:
            residual = residual_for(protocol)
            new = [_linearised(residual, c.fit) for c in rivals]
        except Exception as exc:  # a program the simulation cannot run (e.g. too deep for the mesh)
            text = str(exc).strip().splitlines()
            new = [(None, None, text[0] if text else type(exc).__name__)] * len(rivals)
        why = [f"{nm}: {x[2] or 'non-finite forces'}" for nm, x in zip(names, new) if x[0] is None or not np.all(np.isfinite(x[0]))]
        if why:
            nan = float("nan")
            pairs = tuple(PairSeparation(names[a], names[b], nan, nan) for a in range(len(rivals)) for b in range(len(rivals)) if a != b)
            scores.append(ProtocolScore(protocol, nan, nan, pairs, n, "the simulation fails: " + "; ".join(why)))
        else:
            pairs = pairs_of([base, new], n)
            scores.append(ProtocolScore(protocol, smallest(pairs, "chi2"), smallest(pairs, "delta_bic"), pairs, n))
        say(f"  protocol {protocol.name}: expected separation {_num(scores[-1].separation)}")
    order = sorted(range(len(scores)), key=lambda i: (not np.isfinite(scores[i].separation),
                                                      -scores[i].separation if np.isfinite(scores[i].separation) else 0.0, i))
    return Proposal(int(round_number), tuple(names), tuple(scores[i] for i in order), measured_only,
                    tuple(float(s) for s in noise), float(protocol_noise))


def _check_protocols(protocols) -> tuple:
    protocols = tuple(protocols)
    if not protocols:
        raise ParameterError("protocols = (): at least one protocol is needed")
    for p in protocols:
        if not isinstance(p, Protocol):
            raise ParameterError(f"protocols: {p!r} is not a Protocol (fitting.propose.Protocol)")
    names = [p.name for p in protocols]
    if len(set(names)) != len(names):
        raise ParameterError(f"protocols: the names {names} repeat; each protocol needs its own")
    return protocols


def _positive(name, v) -> float:
    if not (isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v) and v > 0):
        raise ParameterError(f"{name} = {v!r}; expected a noise level > 0 pN")
    return float(v)


def propose_protocol(ambiguity, curves, model: IndentationModel | None = None, *, candidates=None, protocols=None, noise=None,
                     protocol_noise=None, progress=None) -> Proposal:
    """The follow-up measurement that best separates the rivals of ``ambiguity`` (an
    ``Ambiguity``, or a ``Diagnosis``: its last one), fitted to the measured ``curves`` with
    ``model`` and ``candidates`` (those given to ``diagnose``: the rivals' fits are on its
    superset model, ``fitting.diagnose.superset_model``, which is rebuilt here).

    ``protocols``: the ``Protocol`` library (default ``default_protocols`` of the deepest
    measured curve). ``noise``: the measured curves' noise levels (pN; one number or one per
    curve, as given to ``diagnose``); by default each curve's is estimated from the best
    rival's residual there (``fitting.residuals.difference_noise``, in the residual's unit:
    pN for a diagnosis of unscaled curves). ``protocol_noise``: the new points' (pN; default
    that of the deepest curve). Each protocol is simulated on the fit mesh at each rival's
    fitted values (forward-mode Jacobians of ``CompiledResiduals``; the protocols of as many
    points share one compilation, ``IndentationModel.shared_residuals``) and scored by ``rank_protocols``: the expected separation S of the module's
    docstring, the Gauss-Newton estimate of the increase of the wrong rival's least-squares
    cost in noise variances (and with the BIC's parameter-count term, the expected BIC
    difference). The linearisation is about each rival's fit: a protocol on which the rivals'
    parameters would move far is scored to first order."""
    if isinstance(ambiguity, Diagnosis):
        if not ambiguity.ambiguous:
            raise ParameterError("the diagnosis has no ambiguity (Diagnosis.ambiguous is empty): there are no rivals to separate")
        ambiguity = ambiguity.ambiguous[-1]
    if not isinstance(ambiguity, Ambiguity):
        raise ParameterError(f"ambiguity = {type(ambiguity).__name__}; expected a fitting.diagnose.Ambiguity or Diagnosis")
    rivals = _check_rivals(ambiguity.rivals)
    curves = [curves] if isinstance(curves, ForceCurve) else list(curves)
    if not curves or not all(isinstance(c, ForceCurve) for c in curves):
        raise ParameterError("curves: expected one or more ForceCurves, the diagnosis's measured curves")
    m = sum(len(c) for c in curves)
    if rivals[0].fit.residuals.size != m:
        raise ParameterError(f"curves: {m} points, but the rivals were fitted to {rivals[0].fit.residuals.size}; "
                             "pass the curves of the diagnosis")
    if noise is None:
        bounds = np.cumsum([0] + [len(c) for c in curves])
        levels = [difference_noise(rivals[0].fit.residuals[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    else:
        levels = [noise] * len(curves) if np.ndim(noise) == 0 else list(noise)
        if len(levels) != len(curves):
            raise ParameterError(f"noise: {len(levels)} levels for {len(curves)} curves")
    levels = [_positive("noise", v) for v in levels]
    model = IndentationModel() if model is None else model
    unknown = sorted(set(candidates or ()) - set(CANDIDATES))
    if unknown:
        raise ParameterError(f"unknown candidate(s) {unknown}; expected some of {sorted(CANDIDATES)}")
    names = [n for n in (DEFAULT_CANDIDATES if candidates is None else candidates) if CANDIDATES[n][0] is None or model.supports(CANDIDATES[n][0])]
    compliant = any("probe_compliance" in c.fit.values for c in rivals)
    superset = superset_model(model, names, compliant_probe=compliant)
    defaults = superset.defaults()
    for c in rivals:
        extra = sorted(set(c.fit.values) - set(defaults))
        if extra:
            raise ParameterError(f"rival {c.name!r} has parameters {extra} that the model lacks; pass the model and candidates "
                                 "of the diagnosis")
    template = {**(_absent(defaults) if superset.model == "maxwell" else defaults), **rivals[0].fit.values}
    deepest = int(np.argmax([float(np.max(c.depth_um)) for c in curves]))
    protocol_noise = levels[deepest] if protocol_noise is None else _positive("protocol_noise", protocol_noise)
    protocols = default_protocols(curves[deepest]) if protocols is None else _check_protocols(protocols)
    measured = CompiledResiduals(joint_residuals(*[superset.residuals(c, template) for c in curves], scales=levels), template)
    # protocols of as many points (and, for a layer, one mesh) share one compiled simulation,
    # their programs an input of it (``IndentationModel.shared_residuals``)
    groups, compiled = {}, {}
    for p in protocols:
        key = (len(p), superset.mesh_key(p.curve()))
        groups[key] = max(groups.get(key, 0), superset.steps(p.curve()))

    def residual_for(protocol):
        curve = protocol.curve()
        key = (len(protocol), superset.mesh_key(curve))
        if key not in compiled:
            compiled[key] = superset.shared_residuals(curve, template, steps=groups[key])
        return _Scaled(compiled[key].with_data(superset.curve_data(curve)), protocol_noise)

    return rank_protocols(rivals, measured, protocols, residual_for, round_number=ambiguity.round, noise=levels,
                          protocol_noise=protocol_noise, progress=progress)
