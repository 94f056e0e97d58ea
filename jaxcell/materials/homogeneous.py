"""Material-point drivers: homogeneous deformation histories for a single quadrature point.

Deformation gradients are 3x3 axisymmetric tensors in the (r, z, theta) basis. A step from
t_{n-1} to t_n evaluates the Kirchhoff stress tau = dW/dF F^T (Pa) of the incremental potential
at F(t_n) with the history of t_{n-1}, then updates the history. The first entry of ``ts`` is the
instantaneous (elastic) step with dt = 0; for a material with a dashpot branch (no
instantaneous elasticity) that step leaves the history at its initial state, as in
``solve_transient``. Times in s, stresses in Pa. All drivers are jitted (``equinox.filter_jit``)
and use ``lax.scan`` over the steps.
"""

import equinox as eqx
import jax
import jax.numpy as jnp


def uniaxial_F(stretch):
    """Incompressible uniaxial deformation along z: diag(stretch^-1/2, stretch, stretch^-1/2)
    in (r, z, theta); ``stretch`` is dimensionless (> 0)."""
    stretch = jnp.asarray(stretch, dtype=float)
    lat = stretch ** -0.5
    return jnp.diag(jnp.stack([lat, stretch, lat]))


def uniaxial_stress(tau):
    """Axial Cauchy stress (Pa) of an incompressible uniaxial state with free lateral faces:
    tau_zz - tau_rr (the pressure cancels, J = 1)."""
    return tau[..., 1, 1] - tau[..., 0, 0]


def _instantaneous(material):
    """Whether the material has an instantaneous elastic response (no dashpot branch)."""
    compliance = getattr(material, "compliance", None)
    return jnp.asarray(True) if compliance is None else jnp.all(compliance > 0)


def _steps(ts):
    """Times, step sizes (dt = 0 first) and a flag for the instantaneous step."""
    ts = jnp.asarray(ts, dtype=float)
    dts = jnp.concatenate([jnp.zeros(1, ts.dtype), jnp.diff(ts)])
    first = jnp.arange(ts.shape[0]) == 0
    return ts, dts, first


def _advance(material, F, history, dt, first):
    """History after a step; the dt = 0 step of a material with a dashpot (no instantaneous
    response) leaves it at the initial state, as in ``solve_transient``."""
    new = material.updated_history(F, history, dt)
    keep = first & ~_instantaneous(material)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(keep, b, a), new, history)


@eqx.filter_jit
def drive_deformation(material, F_of_t, ts):
    """Prescribed deformation F(t) (a JAX function of t in s) at the times ``ts`` (s, ts[0] = 0
    is the instantaneous step with dt = 0). Returns the Kirchhoff stresses (n, 3, 3) in Pa at
    the ends of the steps."""

    def step(history, xs):
        t, dt, first = xs
        F = F_of_t(t)
        tau = material.kirchhoff_stress(F, history, dt)
        return _advance(material, F, history, dt, first), tau

    _, taus = jax.lax.scan(step, material.initial_history(), _steps(ts))
    return taus


@eqx.filter_jit
def drive_uniaxial_stress(material, sigma_of_t, ts, n_newton=30):
    """Stress-controlled incompressible uniaxial test: at each time of ``ts`` (s, ts[0] = 0 with
    dt = 0) find the stretch whose axial Cauchy stress tau_zz - tau_rr equals sigma_of_t(t) (Pa),
    by ``n_newton`` Newton iterations on the log-stretch (derivative by jax.grad, steps limited
    to 0.5). Returns the stretches (n,) (dimensionless); a material without instantaneous
    elasticity has stretch 1 at t = 0."""

    def solve(history, dt, sigma, x0):
        def residual(x):
            tau = material.kirchhoff_stress(uniaxial_F(jnp.exp(x)), history, dt)
            return uniaxial_stress(tau) - sigma

        def newton(_, x):
            r, drdx = jax.value_and_grad(residual)(x)
            ok = jnp.isfinite(drdx) & (drdx != 0.0)
            dx = jnp.where(ok, -r / jnp.where(ok, drdx, 1.0), 0.0)
            return x + jnp.clip(dx, -0.5, 0.5)

        return jax.lax.fori_loop(0, n_newton, newton, x0)

    def step(carry, xs):
        history, x_prev = carry
        t, dt, first = xs
        x = solve(history, dt, sigma_of_t(t), x_prev)
        x = jnp.where(first & ~_instantaneous(material), 0.0, x)
        F = uniaxial_F(jnp.exp(x))
        return (_advance(material, F, history, dt, first), x), jnp.exp(x)

    ts = jnp.asarray(ts, dtype=float)
    init = (material.initial_history(), jnp.zeros((), ts.dtype))
    _, stretches = jax.lax.scan(step, init, _steps(ts))
    return stretches
