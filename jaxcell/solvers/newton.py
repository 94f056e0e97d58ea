"""Newton's method with a backtracking line search, inside ``jit`` (``lax.while_loop`` with a
fixed iteration cap), and the implicit-function-theorem derivative of its root.

A *system* is any object with

- ``full_residual(x, load) -> (n,)``: the residual (Dirichlet rows read x - x_prescribed),
- ``full_jacobian(x, load) -> (nnz,)``: the values of its Jacobian on ``system.pattern``,
- ``residual_tolerance() -> scalar``: the absolute residual norm (pN) counted as converged.

``root_solve`` is differentiable in every floating-point leaf of the system (materials,
geometry, obstacles) and in the load; the guess carries no derivative. Gradients cost one
extra (transposed) sparse solve at the root; Newton is never unrolled.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .linear import AbstractLinearSolver, AutoLinearSolver


class RESULTS(eqx.Enumeration):
    """Outcome of a solve."""

    successful = ""
    max_iterations = "Newton's method did not converge within its iteration limit"
    nonfinite = "the residual became non-finite (NaN or inf)"
    inverted_element = "an element is inverted (det F <= 0 at a quadrature point)"
    cutback_exhausted = "the load step was cut back to its minimum and Newton still failed"


class SolverError(RuntimeError):
    """A solve failed; the message says where (load or time, step, residual) and why."""


class Newton(eqx.Module):
    """Newton strategy. ``rtol`` scales the system's tolerance; caps are static."""

    rtol: float = 1.0
    max_step: float = float("inf")  # cap on the largest displacement increment per iteration, um
    step_tolerance: float = 1e-10  # um: an increment this small with residual < 100 tol is converged
    max_iterations: int = eqx.field(static=True, default=30)
    max_backtracks: int = eqx.field(static=True, default=10)
    linear_solver: AbstractLinearSolver = AutoLinearSolver()
    # Modified Newton: the tangent of an earlier iteration is kept while each iteration still
    # divides the residual norm by at least 1 / tangent_reuse (0: a fresh tangent every
    # iteration). A kept tangent that does not reduce the residual is replaced at once.
    tangent_reuse: float = eqx.field(static=True, default=0.0)


def _merit(r):
    m = jnp.sum(r * r)
    return jnp.where(jnp.isfinite(m), m, jnp.inf)


def newton_iterate(system, x0, load, solver: Newton):
    """Run Newton from ``x0``; returns (x, result, iterations, residual_norm). No derivatives."""
    tol = solver.rtol * system.residual_tolerance()
    r0 = system.full_residual(x0, load)

    reuse = solver.tangent_reuse > 0.0

    def cond(state):
        _, r, k, done, failed, _, _ = state
        return (~done) & (~failed) & (k < solver.max_iterations)

    def body(state):
        x, r, k, _, _, kept, fresh = state
        if reuse:
            values = jax.lax.cond(fresh, lambda: system.full_jacobian(x, load), lambda: kept)
        else:
            values = system.full_jacobian(x, load)
        dx = -solver.linear_solver.solve(system.pattern, values, r)
        # A trust-region-like cap: a nearly free rigid mode (a cell held only by unilateral
        # contact) must not be thrown far away before the contact engages.
        biggest = system.max_displacement(dx)
        dx = dx * jnp.minimum(1.0, solver.max_step / jnp.maximum(biggest, 1e-300))
        m0 = _merit(r)

        # a kept tangent gets the full step only (no backtracking: a fresh tangent is cheaper)
        backtracks = jnp.where(fresh, solver.max_backtracks, 1) if reuse else solver.max_backtracks

        def ls_cond(ls):
            alpha, m_new, _, j = ls
            return (m_new > (1.0 - 1e-4 * alpha) * m0) & (j < backtracks)

        def ls_body(ls):
            alpha, _, _, j = ls
            alpha = jnp.where(j == 0, 1.0, 0.5 * alpha)
            r_new = system.full_residual(x + alpha * dx, load)
            return alpha, _merit(r_new), r_new, j + 1

        alpha, m_new, r_new, _ = jax.lax.while_loop(
            ls_cond, ls_body, (jnp.array(1.0), jnp.array(jnp.inf), r, jnp.array(0))
        )
        accepted = jnp.isfinite(m_new)
        if reuse:
            # a kept tangent earns its keep only by a full step that contracts fast enough;
            # otherwise the step is redone from x with a fresh one
            fast = (alpha == 1.0) & (m_new <= solver.tangent_reuse**2 * m0)
            accepted = accepted & (fresh | fast)
            fresh_next = ~fast
        else:
            fresh_next = jnp.asarray(True)
        # Near round-off the merit may stall; accept the full step only if it is finite.
        x_new = jnp.where(accepted, x + alpha * dx, x)
        r_new = jnp.where(accepted, r_new, r)
        norm = jnp.sqrt(_merit(r_new))
        # At the round-off floor of stiff penalties the residual stalls slightly above tol
        # while the increments vanish: that is convergence too.
        tiny_step = system.max_displacement(alpha * dx) <= solver.step_tolerance
        if reuse:
            tiny_step = tiny_step & accepted  # a rejected kept-tangent step proves nothing
        done = (norm <= tol) | (tiny_step & (norm <= 100.0 * tol))
        failed = fresh & (~accepted | ~jnp.all(jnp.isfinite(dx)))
        return x_new, r_new, k + 1, done, failed, values if reuse else kept, fresh_next

    norm0 = jnp.sqrt(_merit(r0))
    kept0 = jnp.zeros(system.pattern.nnz) if reuse else jnp.zeros(0)
    state = (x0, r0, jnp.array(0), norm0 <= tol, ~jnp.isfinite(norm0), kept0, jnp.asarray(True))
    x, r, k, done, failed, _, _ = jax.lax.while_loop(cond, body, state)
    norm = jnp.sqrt(_merit(r))
    result = RESULTS.where(
        done,
        RESULTS.successful,
        RESULTS.where(failed | ~jnp.isfinite(norm), RESULTS.nonfinite, RESULTS.max_iterations),
    )
    return x, result, k, norm


def implicit_tangent(system, x, load, t_system, t_load, linear_solver):
    """dx*/d(system, load) applied to tangents, at a root x*: solve J dx = -dR (IFT)."""
    x = jax.lax.stop_gradient(x)
    _, dres = eqx.filter_jvp(lambda s, l: s.full_residual(x, l), (system, load), (t_system, t_load))
    values = system.full_jacobian(x, load)
    return -linear_solver.solve(system.pattern, values, dres)


def _float0_like(a):
    return np.zeros(np.shape(a), dtype=jax.dtypes.float0)


@eqx.filter_custom_jvp
def root_solve(system, load, x0, *, solver: Newton):
    """Root x* of ``system.full_residual(., load)`` from the guess ``x0``.

    Returns (x*, result code, iterations, residual_norm); x* is differentiable by the implicit
    function theorem with respect to ``system`` and ``load``.
    """
    x, result, k, norm = newton_iterate(system, jax.lax.stop_gradient(x0), load, solver)
    return x, result._value, k, norm


@root_solve.def_jvp
def _root_solve_jvp(primals, tangents, *, solver):
    system, load, x0 = primals
    t_system, t_load, _ = tangents
    x, code, k, norm = root_solve(system, load, x0, solver=solver)
    dx = implicit_tangent(system, x, load, t_system, t_load, solver.linear_solver)
    return (x, code, k, norm), (dx, _float0_like(code), _float0_like(k), jnp.zeros_like(norm))


@eqx.filter_custom_jvp
def at_root(system, load, x, *, solver: Newton):
    """``x``, a root of ``system.full_residual(., load)`` found without derivatives, carried
    with the implicit-function-theorem derivative in ``system`` and ``load`` (as
    ``root_solve`` would give it, without running Newton again)."""
    return x


@at_root.def_jvp
def _at_root_jvp(primals, tangents, *, solver):
    system, load, x = primals
    t_system, t_load, _ = tangents
    return x, implicit_tangent(system, x, load, t_system, t_load, solver.linear_solver)


@eqx.filter_custom_jvp
def continuation_solve(system, load, x_start, load_start, *, solver: Newton, max_cutbacks: int, min_fraction: float):
    """Root at ``load`` reached from a root ``x_start`` at ``load_start`` by adaptive sub-steps.

    A failed Newton solve halves the sub-step (cut-back); a success doubles it again. Returns
    (x, result code, accepted sub-steps, Newton iterations, residual norm). Only the final root
    is differentiated (implicit function theorem), never the path to it.
    """
    system = jax.lax.stop_gradient(system)
    load = jax.lax.stop_gradient(load)
    # Loads may be pytrees (a ``Step``): every float leaf is interpolated linearly.
    at = lambda lam: jax.tree.map(lambda a, b: b + lam * (a - b), load, load_start)  # noqa: E731
    ok_code = RESULTS.successful._value

    def cond(s):
        _, lam, _, _, code, _, _, _ = s
        return ((lam < 1.0) & (code == ok_code)) | (code == -1)

    def body(s):
        x, lam, dlam, cuts, _, steps, iters, _ = s
        dlam = jnp.minimum(dlam, 1.0 - lam)
        x_new, res, k, norm = newton_iterate(system, x, at(lam + dlam), solver)
        res = res._value
        valid = system.min_jacobian(x_new) > 0.0
        ok = (res == ok_code) & valid
        cuts_new = jnp.where(ok, cuts, cuts + 1)
        dlam_new = jnp.where(ok, jnp.minimum(2.0 * dlam, 1.0), 0.5 * dlam)
        exhausted = (~ok) & ((cuts_new > max_cutbacks) | (dlam_new < min_fraction))
        fail_code = jnp.where(res == ok_code, RESULTS.inverted_element._value, RESULTS.cutback_exhausted._value)
        code = jnp.where(exhausted, fail_code, ok_code)
        return (
            jnp.where(ok, x_new, x),
            jnp.where(ok, lam + dlam, lam),
            dlam_new,
            cuts_new,
            code,
            steps + ok,
            iters + k,
            norm,
        )

    init = (x_start, jnp.array(0.0), jnp.array(1.0), jnp.array(0), jnp.array(-1), jnp.array(0), jnp.array(0), jnp.array(0.0))
    x, _, _, _, code, steps, iters, norm = jax.lax.while_loop(cond, body, init)
    return x, code, steps, iters, norm


@continuation_solve.def_jvp
def _continuation_jvp(primals, tangents, *, solver, max_cutbacks, min_fraction):
    system, load, x_start, load_start = primals
    t_system, t_load, _, _ = tangents
    out = continuation_solve(system, load, x_start, load_start, solver=solver, max_cutbacks=max_cutbacks, min_fraction=min_fraction)
    x, code, steps, iters, norm = out
    dx = implicit_tangent(system, x, load, t_system, t_load, solver.linear_solver)
    return out, (dx, _float0_like(code), _float0_like(steps), _float0_like(iters), jnp.zeros_like(norm))
