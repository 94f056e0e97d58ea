"""Gradients through whole simulations: jax.grad of a force-curve loss over a full indentation
cycle, through the implicit time loop (implicit function theorem per step, checkpointed reverse
mode), against central finite differences."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcell.materials import maxwell
from jaxcell.problems.indentation import indent, indentation_problem, triangle_program, with_cell_radius
from jaxcell.problems.transient import StepController

TIMES = np.linspace(0.0, 2.0 * 1.0 / 5.1, 9)
FIXED_STEPS = StepController(adaptive=False)  # the same step sequence for every parameter value


def _loss_function():
    base = indentation_problem(maxwell(185.0, 31.0), tension=31.0, refinement=2, contact_smoothing=0.005)
    program = triangle_program(1.0, 5.1)
    target = jnp.linspace(0.0, 400.0, TIMES.size)

    def loss(params, adjoint="reverse"):
        G, mu, gamma, radius = params
        setup = with_cell_radius(base, radius)
        problem = eqx.tree_at(lambda p: (p.material, p.tension), setup.problem, (maxwell(G, mu), gamma))
        setup = eqx.tree_at(lambda s: s.problem, setup, problem)
        res = indent(setup, program, TIMES, controller=FIXED_STEPS, dt0=0.004, adjoint=adjoint, checkpoints=16, max_steps=400)
        return jnp.mean((res.force_pN - target) ** 2)

    return loss


def test_grad_of_a_cycle_loss_matches_central_differences():
    """d(loss)/d(G, mu, gamma, cell radius) by reverse mode through the whole cycle (16
    checkpoints) and by forward mode, against central differences: relative 1e-5. The
    differences use h = 1e-3 of each material parameter (truncation O(h^2) ~ 1e-6; at 1e-5 the
    Newton tolerance shows, the quotient for mu scattering by 4e-5) and h = 4e-5 um for the
    radius, which moves the contact geometry: its step must stay well inside the 0.005 um
    penalty onset (at h = 4e-3 um the quotient is off by 3e-3)."""
    loss = _loss_function()
    p0 = jnp.array([185.0, 31.0, 31.0, 4.0])
    value, grad = jax.value_and_grad(loss)(p0)
    fwd = jax.jacfwd(lambda p: loss(p, adjoint="forward"))(p0)
    f = jax.jit(lambda p: loss(p, adjoint="forward"))
    fd = []
    for i in range(4):
        h = (1e-3, 1e-3, 1e-3, 1e-5)[i] * float(p0[i])
        e = jnp.zeros(4).at[i].set(h)
        fd.append((float(f(p0 + e)) - float(f(p0 - e))) / (2.0 * h))
    fd = np.asarray(fd)
    print("loss", float(value), "\ngrad (reverse)", np.asarray(grad), "\ngrad (forward)", np.asarray(fwd), "\ncentral FD    ", fd)
    assert np.all(np.abs(np.asarray(grad) - fd) <= 1e-5 * np.abs(fd))
    assert np.all(np.abs(np.asarray(fwd) - fd) <= 1e-5 * np.abs(fd))


@pytest.mark.slow
def test_grad_wrt_solid_modulus_probe_radius_and_speed():
    """A standard solid (G1 parallel to a Maxwell branch) indented by a sphere: d(loss)/d(G1,
    sphere radius, indentation speed) by checkpointed reverse mode against central differences,
    relative 1e-5. The steps are fixed (dt_max 0.004 s, below the depth cap), so the step
    sequence does not depend on the speed. Relative steps h = 1e-3 for G1; 1e-5 for the radius
    and 1e-4 for the speed, which both move the contact geometry. For the speed the quotient
    converges slowly (the penalty onset of 0.005 um is resolved only at small h: off by 1.2% at
    h = 1e-3); it is asserted to 1e-3, and the reverse-mode derivative equals the forward-mode
    one to 1e-8."""
    from jaxcell.contact import Sphere
    from jaxcell.materials import standard_solid
    from jaxcell.problems.indentation import with_probe
    from jaxcell.problems.transient import LoadProgram

    base = indentation_problem(standard_solid(13.75, 36.85, 6.5), tension=31.0, refinement=2, probe=Sphere(2.0, 0.0), contact_smoothing=0.005)
    times = np.linspace(0.0, 0.36, 9)
    target = jnp.linspace(0.0, 100.0, times.size)
    ctrl = StepController(adaptive=False, dt_max=0.004)

    def loss(p, adjoint="reverse"):
        G1, a, v = p
        setup = with_probe(base, Sphere(a, 0.0))
        setup = eqx.tree_at(lambda s: s.problem.material, setup, standard_solid(G1, 36.85, 6.5))
        program = LoadProgram(jnp.stack([0.0, 1.0 / v, 2.0 / v]), jnp.array([0.0, 1.0, 0.0]))
        res = indent(setup, program, times, controller=ctrl, dt0=0.004, adjoint=adjoint, checkpoints=16, max_steps=400, max_depth_step=1.0)
        return jnp.mean((res.force_pN - target) ** 2)

    p0 = jnp.array([13.75, 2.0, 5.1])
    value, grad = jax.value_and_grad(loss)(p0)
    f = jax.jit(lambda p: loss(p, adjoint="forward"))
    fd = []
    for i in range(3):
        h = (1e-3, 1e-5, 1e-4)[i] * float(p0[i])
        e = jnp.zeros(3).at[i].set(h)
        fd.append((float(f(p0 + e)) - float(f(p0 - e))) / (2.0 * h))
    fd = np.asarray(fd)
    fwd = jax.jacfwd(lambda p: loss(p, adjoint="forward"))(p0)
    rel = np.abs(np.asarray(grad) - fd) / np.abs(fd)
    print("loss", float(value), "\ngrad (reverse)", np.asarray(grad), "\ngrad (forward)", np.asarray(fwd), "\ncentral FD    ", fd, "\nrel", rel)
    assert np.all(rel[:2] <= 1e-5)
    assert rel[2] <= 1e-3
    np.testing.assert_allclose(np.asarray(grad), np.asarray(fwd), rtol=1e-8)
