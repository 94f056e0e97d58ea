"""Peer solver of a viscoelastic plate compression and relaxation, built on scikit-fem, with a
hand-written residual, tangent and internal-variable update (no automatic differentiation).

It solves the same discrete problem as ``jaxcell.problems.transient.solve_transient`` on
``jaxcell.plate_compression_problem(radius, prony(...finite_strain=False), tension=0.0, ...)``
driven by a ``LoadProgram`` of the plate approach (e.g. a ramp and hold) with fixed time steps
(``StepController(adaptive=False, dt_max=dt)``):

- mesh, element (Q9 displacements / discontinuous P1 pressure), 3 x 3 Gauss, contact penalty,
  boundary conditions, Newton and line search: those of ``SkfemPlateCompression`` (imported);
- material: jaxcell's generalised Maxwell solid in its small-strain form
  (``GeneralizedMaxwell(..., finite_strain=False)``: large rotations, a law linear in the
  Green-Lagrange strain E = (C - I)/2, i.e. a hereditary integral in the reference
  configuration). With D = dev E, per branch i the viscous strain A_i and the elastic strain
  e_i (both deviatoric, stored at every quadrature point), the incremental potential of a
  step dt is

      W = G_inf |D|^2 + sum_i [K1_i |D - dev A_i|^2 + 2 K2_i e_i,n : (D - dev A_i)]

  plus the mixed pressure term p (J - 1) - p^2 / (2 kappa). Backward Euler: K1 = 1 / (1/G_i
  + dt/mu_i), K2 = 0, update e = (K1/G_i) eps, A <- A + eps - e with eps = D - dev A;
  exponential: K1 = phi G_i, K2 = (exp(-h) - phi) G_i, e = phi eps + (exp(-h) - phi) e_n with
  h = dt G_i / mu_i, phi = (1 - exp(-h))/h. Stress S = dW/dE and its (constant) Hessian are
  written out in the four axisymmetric components (RR, RZ, ZZ, TT) of E and chained to the five
  components of F by hand (``point_state_viscoelastic``);
- time loop: jaxcell's ``_transient`` for a non-adaptive controller, step by step: the
  instantaneous (dt = 0) response to the load at t = 0 by continuation, then steps that land
  exactly on the output times, each one Newton solve from the previous state with the
  internal variables of the start of the step, accepted when Newton converges with det F > 0,
  cut to a quarter when not, grown by 5 (capped at dt_max) after success, the internal
  variables updated at the converged state.

Only rigid plates, no cortical tension and Maxwell branches with finite moduli (an
instantaneous elastic response; no dashpot branches) are covered, and only fixed steps: the
adaptive step-size control (embedded error estimate) is not reproduced. Forces agree with
jaxcell to ~1e-11: backward Euler in ``tests/test_peer.py`` and ``benchmarks/bench_peer.py``;
the exponential update was checked once, by hand, at refinement 2 (not in the tests).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .skfem_compression import (
    PeerSolverError,
    SkfemPlateCompression,
)

SCHEMES = ("backward_euler", "exponential")
# the four independent components (RR, RZ, ZZ, TT) of a symmetric axisymmetric tensor: the
# weights of its double contraction, and the identity
_WEIGHT = np.array([1.0, 2.0, 1.0, 1.0])
_EYE4 = np.array([1.0, 0.0, 1.0, 1.0])


def _expand(v, ndim):
    return v.reshape(v.shape + (1,) * ndim)


def dev4(T):
    """Deviatoric part of tensors in (RR, RZ, ZZ, TT) components along axis -len(points)."""
    tr = T[..., 0, :, :] + T[..., 2, :, :] + T[..., 3, :, :]
    return T - (tr / 3.0)[..., None, :, :] * _EYE4[:, None, None]


def maxwell_coefficients(compliance, mu, dt, scheme):
    """(K1, K2, a, b) per branch, as jaxcell's ``GeneralizedMaxwell._coefficients`` (numpy)."""
    c, mu = np.asarray(compliance, dtype=float), np.asarray(mu, dtype=float)
    dt = float(dt)
    if scheme == "backward_euler":
        with np.errstate(divide="ignore"):
            K1 = np.where(c > 0, 1.0 / (c + dt / mu), mu / max(dt, 1e-300))
        a = np.where(c > 0, c * K1, 0.0)
        return K1, np.zeros_like(K1), a, np.zeros_like(a)
    c_safe = np.where(c > 0, c, 1.0)
    h = np.where(c > 0, dt / (c_safe * mu), np.inf)
    small = h < 1e-6
    h_safe = np.where(small, 1.0, h)
    phi = np.where(small, 1.0 - 0.5 * h, -np.expm1(-h_safe) / h_safe)
    eh = np.exp(-h)
    K1 = np.where(c > 0, phi / c_safe, mu / max(dt, 1e-300))
    K2 = np.where(c > 0, (eh - phi) / c_safe, -mu / max(dt, 1e-300))
    return K1, K2, phi, eh - phi


def green_lagrange(f):
    """E in (RR, RZ, ZZ, TT) components from f = (F_rR, F_rZ, F_zR, F_zZ, F_tt), and dE/df
    (4, 5, ...)."""
    f0, f1, f2, f3, f4 = f
    E = np.stack([0.5 * (f0 * f0 + f2 * f2 - 1.0), 0.5 * (f0 * f1 + f2 * f3),
                  0.5 * (f1 * f1 + f3 * f3 - 1.0), 0.5 * (f4 * f4 - 1.0)])
    z = np.zeros_like(f0)
    dE = np.stack([
        np.stack([f0, z, f2, z, z]),
        np.stack([0.5 * f1, 0.5 * f0, 0.5 * f3, 0.5 * f2, z]),
        np.stack([z, f1, z, f3, z]),
        np.stack([z, z, z, z, f4]),
    ])
    return E, dE


def deformation_components(grad_u, u_r, R):
    return np.stack(
        [1.0 + grad_u[0, 0], grad_u[0, 1], grad_u[1, 0], 1.0 + grad_u[1, 1], 1.0 + u_r / R]
    )


def point_state_viscoelastic(grad_u, u_r, R, p, *, G_inf, K1, K2, A, e_n, inv_kappa, tangent=True):
    """Mixed small-strain generalised-Maxwell density at the quadrature points, by hand.

    A, e_n (n_branches, 4, ...): viscous and elastic strains of the branches at the start of
    the step; K1, K2 (n_branches,) the step's coefficients. Returns (S, c, jac, Hff, J) as
    ``skfem_compression.point_state``: S = dL/df (5, ...), c = dL/dp, jac = d2L/df dp = dJ/df,
    Hff = d2L/df df (5, 5, ...), J = det F.
    """
    f = deformation_components(grad_u, u_r, R)
    f0, f1, f2, f3, f4 = f
    nd = f0.ndim
    E, dE = green_lagrange(f)
    D = E - ((E[0] + E[2] + E[3]) / 3.0)[None] * _expand(_EYE4, nd)
    G_sum = G_inf + float(np.sum(K1))
    # S = dW/dE (tensor components): 2 (G_inf + sum K1) D - 2 sum K1 dev A + 2 sum K2 dev e_n
    S = 2.0 * G_sum * D
    if A.shape[0]:
        S = S - 2.0 * np.einsum("b,bk...->k...", K1, dev4(A)) + 2.0 * np.einsum("b,bk...->k...", K2, dev4(e_n))
    g = _expand(_WEIGHT, nd) * S  # dW/dE_k in the independent components
    J2 = f0 * f3 - f1 * f2
    J = J2 * f4
    jac = np.stack([f3 * f4, -f2 * f4, -f1 * f4, f0 * f4, J2])
    S_f = np.einsum("k...,ka...->a...", g, dE) + p * jac
    c = J - 1.0 - inv_kappa * p
    if not tangent:
        return S_f, c, None, None, J
    # d2W/dE dE = 2 G_sum (diag(w) - m m^T / 3), chained with dE/df, plus g . d2E/df2
    H = 2.0 * G_sum * (np.diag(_WEIGHT) - np.outer(_EYE4, _EYE4) / 3.0)
    Hff = np.einsum("ka...,kl,lb...->ab...", dE, H, dE)
    for (i, j), val in (((0, 0), g[0]), ((2, 2), g[0]), ((0, 1), 0.5 * g[1]), ((1, 0), 0.5 * g[1]),
                        ((2, 3), 0.5 * g[1]), ((3, 2), 0.5 * g[1]), ((1, 1), g[2]), ((3, 3), g[2]),
                        ((4, 4), g[3])):
        Hff[i, j] = Hff[i, j] + val
    for (i, j), val in (((0, 3), f4), ((1, 2), -f4), ((0, 4), f3), ((3, 4), f0), ((1, 4), -f2), ((2, 4), -f1)):
        Hff[i, j] = Hff[i, j] + p * val
        Hff[j, i] = Hff[j, i] + p * val
    return S_f, c, jac, Hff, J


@dataclass
class RelaxationResult:
    """At the output times ``ts`` (s): load (fraction of max_approach), force on the top plate
    (pN) and, when requested, the unknowns in jaxcell's layout; over the run: accepted and
    rejected steps, Newton iterations, the last residual norm; ``timings`` in seconds."""

    ts: np.ndarray
    loads: np.ndarray
    force_pN: np.ndarray
    accepted_steps: int
    rejected_steps: int
    newton_iterations: int
    residual_norm: float
    step_times: np.ndarray  # end times of all accepted steps
    x: np.ndarray | None = None
    timings: dict = field(default_factory=dict)


class SkfemPlateRelaxation(SkfemPlateCompression):
    """A small-strain generalised Maxwell sphere (``G_inf`` Pa, branch ``compliance`` 1/Pa and
    viscosities ``mu`` Pa s, Poisson ratio ``nu`` of the instantaneous response) between the
    plates of ``SkfemPlateCompression``. The contact stiffness and the Newton tolerance use
    jaxcell's ``modulus_scale`` G_inf + sum 1 / (1/G_i + 0.01 s / mu_i)."""

    def __init__(self, nodes, elements, *, G_inf, compliance, mu, radius, max_approach, nu=0.5,
                 scheme="backward_euler", **options):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme {scheme!r} is not one of {SCHEMES}")
        self.G_inf = float(G_inf)
        self.compliance = np.atleast_1d(np.asarray(compliance, dtype=float))
        self.mu = np.atleast_1d(np.asarray(mu, dtype=float))
        self.scheme = scheme
        if np.any(self.compliance <= 0.0):
            raise ValueError("dashpot branches (compliance 0) are not covered: they have no instantaneous response")
        modulus_scale = self.G_inf + float(np.sum(1.0 / (self.compliance + 0.01 / self.mu)))
        with np.errstate(divide="ignore"):
            shear = self.G_inf + float(np.sum(1.0 / self.compliance))
        inv_kappa = 3.0 * (1.0 - 2.0 * nu) / (2.0 * shear * (1.0 + nu))
        super().__init__(nodes, elements, G=modulus_scale, radius=radius, max_approach=max_approach,
                         inv_kappa=inv_kappa, **options)
        self.n_branches = self.compliance.size
        self._set_step(0.0, self.initial_history())

    # -- internal variables ----------------------------------------------------------------
    def initial_history(self):
        shape = (self.n_branches, 4) + self.R.shape
        return {"A": np.zeros(shape), "e": np.zeros(shape)}

    def _set_step(self, dt, history):
        self.dt = float(dt)
        self.history = history
        self.K1, self.K2, self.a, self.b = maxwell_coefficients(self.compliance, self.mu, dt, self.scheme)

    def updated_history(self, x):
        """Internal variables after the current step (``_set_step``) converged at ``x``."""
        grad_u, u_r, _ = self._fields(x)
        E, _ = green_lagrange(deformation_components(grad_u, u_r, self.R))
        D = dev4(E[None])[0]
        A, e_n = self.history["A"], self.history["e"]
        eps = D[None] - dev4(A)  # dev of the trial strain dev E - A
        e = _expand(self.a, 3) * eps + _expand(self.b, 3) * e_n
        return {"A": A + (eps - e), "e": e}

    def _state(self, x, tangent):
        grad_u, u_r, p = self._fields(x)
        return point_state_viscoelastic(
            grad_u, u_r, self.R, p, G_inf=self.G_inf, K1=self.K1, K2=self.K2, A=self.history["A"],
            e_n=self.history["e"], inv_kappa=self.inv_kappa, tangent=tangent,
        )

    # -- residual and tangent of the current step (same assembly as the elastic peer) --------
    def residual(self, x, load):
        t0 = time.perf_counter()
        S, c, _, _, _ = self._state(x, tangent=False)
        r = self._assemble_residual(x, load, S, c)
        self.timings["assembly"] += time.perf_counter() - t0
        return r

    def tangent(self, x, load):
        t0 = time.perf_counter()
        _, _, jac, A, _ = self._state(x, tangent=True)
        K_t = self._assemble_tangent(x, load, jac, A)
        self.timings["assembly"] += time.perf_counter() - t0
        return K_t

    # -- time stepping (jaxcell's _transient with a non-adaptive controller) -----------------
    def relax(self, save_at, load_times, load_values, *, dt0, dt_max=np.inf, dt_min=1e-7, max_steps=4096,
              keep_states=False) -> RelaxationResult:
        """Integrate from t = 0 with the plate approach ``np.interp(t, load_times, load_values)``
        (fraction of ``max_approach``) and return the forces at the times ``save_at``."""
        self.timings = {"assembly": 0.0, "solve": 0.0}
        t_start = time.perf_counter()
        ts = np.atleast_1d(np.asarray(save_at, dtype=float))

        def load(t):
            return float(np.interp(t, load_times, load_values))

        factor_ok = float(np.clip(0.9 * 1e-10 ** -0.5, 0.2, 5.0))  # err = 0: always the max factor

        # instantaneous (dt = 0) response to the load at t = 0
        history = self.initial_history()
        self._set_step(0.0, history)
        x, _, iters, norm = self.continuation(np.zeros(self.n), load(0.0), 0.0)
        history = self.updated_history(x)

        t, dt, k, acc, rej, n_body = 0.0, float(dt0), 0, 0, 0, 0
        forces, states, step_times = [], [], []
        while k < ts.size:
            if n_body >= max_steps:
                raise PeerSolverError(f"max_steps = {max_steps} reached at t = {t:.6g} s")
            n_body += 1
            t_target = ts[k]
            remaining = t_target - t
            lands = dt >= remaining * (1.0 - 1e-10)
            dt_step = remaining if lands else dt
            t_new = t_target if lands else t + dt_step
            if lands and remaining <= 0.0:  # output time already reached (t = 0)
                forces.append(self.top_force(x, load(t_new)))
                states.append(self.to_jaxcell(x) if keep_states else None)
                k += 1
                continue
            self._set_step(dt_step, history)
            x_new, ok, it, norm = self.newton(x, load(t_new))
            iters += it
            converged = ok and self.min_jacobian(x_new) > 0.0
            at_min = dt_step <= dt_min * (1.0 + 1e-9)
            dt = float(np.clip(dt_step * (factor_ok if converged else 0.25), dt_min, dt_max))
            if not converged:
                rej += 1
                if at_min:
                    raise PeerSolverError(f"step failed at t = {t:.6g} s with dt = {dt_step:.3g} s (minimum)")
                continue
            history = self.updated_history(x_new)
            x, t = x_new, t_new
            acc += 1
            step_times.append(t)
            if lands:
                forces.append(self.top_force(x, load(t)))
                states.append(self.to_jaxcell(x) if keep_states else None)
                k += 1
        timings = dict(self.timings, total=time.perf_counter() - t_start)
        return RelaxationResult(
            ts, np.array([load(v) for v in ts]), np.asarray(forces), acc, rej, int(iters), float(norm),
            np.asarray(step_times), np.asarray(states) if keep_states else None, timings,
        )


def peer_from_jaxcell(problem, *, radius, max_approach, **options) -> SkfemPlateRelaxation:
    """The peer of ``plate_compression_problem(radius, material, tension=0, max_approach=...)``
    with a small-strain ``GeneralizedMaxwell`` material (parameters read from the problem)."""
    m = problem.material
    if getattr(m, "finite_strain", True):
        raise ValueError("the peer covers the small-strain (finite_strain=False) generalised Maxwell solid only")
    if float(m.stiffening) != 0.0:
        raise ValueError("a strain-stiffening (Gent, stiffening > 0) long-term spring is not covered")
    return SkfemPlateRelaxation(
        np.asarray(problem.reference_nodes), np.asarray(problem.elements), G_inf=float(m.G_inf),
        compliance=np.asarray(m.compliance), mu=np.asarray(m.mu), nu=float(m.nu), scheme=m.scheme,
        radius=radius, max_approach=max_approach, **options,
    )
