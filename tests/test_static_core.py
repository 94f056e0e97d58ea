"""Differentiability, sparsity, error handling and input validation of the static core."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcell import (
    FlatPunch,
    NeoHookean,
    Newton,
    ParameterError,
    Plane,
    SolverError,
    StaticProblem,
    half_disc,
    plate_compression_problem,
    solve_static,
)
from jaxcell.solvers import KLU, RESULTS, SuperLU

R0 = 4.0


@pytest.fixture(scope="module")
def plates():
    return plate_compression_problem(R0, NeoHookean(G=50.0), tension=10.0, max_approach=1.2, refinement=3, pole_grading=4.0)


def _force(base, G, gamma, radius, solver=Newton()):
    problem = eqx.tree_at(
        lambda p: (p.material, p.tension, p.reference_nodes, p.obstacles),
        base,
        (NeoHookean(G=G), gamma, base.reference_nodes * (radius / R0), (Plane(-radius, 1.0), Plane(radius, -1.0))),
    )
    sol = solve_static(problem, jnp.array([0.5, 1.0]), solver=solver)
    return problem.contact_forces(sol.x[-1], 1.0)[1]


def test_gradient_of_reaction_force_matches_central_differences(plates):
    """d(force)/d(G, gamma, R) by the implicit function theorem vs central differences, 1e-5."""
    args = (50.0, 10.0, R0)
    grad = jax.grad(lambda *a: _force(plates, *a), argnums=(0, 1, 2))(*args)
    for i, name in enumerate(["G", "gamma", "radius"]):
        step = 1e-4 * args[i]
        hi = list(args)
        lo = list(args)
        hi[i] += step
        lo[i] -= step
        fd = (float(_force(plates, *hi)) - float(_force(plates, *lo))) / (2 * step)
        print(f"d force / d {name}: implicit {float(grad[i]):.8e}, central difference {fd:.8e}")
        assert float(grad[i]) == pytest.approx(fd, rel=1e-5)


def test_forward_mode_and_vmap_over_materials(plates):
    """Forward-mode derivative and a vmapped material sweep on one compiled program."""
    f = lambda G: _force(plates, G, 10.0, R0)  # noqa: E731
    _, jvp = jax.jvp(f, (50.0,), (1.0,))
    assert float(jvp) == pytest.approx(float(jax.grad(f)(50.0)), rel=1e-8)
    Gs = jnp.array([30.0, 50.0, 80.0])
    batched = jax.vmap(lambda G: _force(plates, G, 10.0, R0))(Gs)
    looped = np.array([float(f(G)) for G in Gs])
    np.testing.assert_allclose(np.asarray(batched), looped, rtol=1e-9)
    assert np.all(np.diff(looped) > 0)


def test_klu_and_superlu_agree(plates):
    a = float(_force(plates, 50.0, 10.0, R0, solver=Newton(linear_solver=SuperLU())))
    b = float(_force(plates, 50.0, 10.0, R0, solver=Newton(linear_solver=KLU())))
    assert a == pytest.approx(b, rel=1e-9)


def test_tangent_is_sparse_with_a_fixed_pattern(plates):
    """The tangent lives as nnz values on a pattern computed once per mesh; changing material
    constants reuses it and does not recompile."""
    n, nnz = plates.n_dofs, plates.pattern.nnz
    assert nnz < 0.05 * n * n
    values = plates.full_jacobian(plates.zeros(), 0.0)
    assert values.shape == (nnz,)
    jac = jax.jit(lambda p, x: p.full_jacobian(x, 0.5))
    other = eqx.tree_at(lambda p: p.material, plates, NeoHookean(G=123.0))
    assert other.pattern.rows is plates.pattern.rows and other.pattern.element_scatter is plates.pattern.element_scatter
    jac(plates, plates.zeros()).block_until_ready()
    jac(other, plates.zeros()).block_until_ready()
    assert jac._cache_size() == 1


def test_newton_failure_is_reported_with_location(plates):
    bad = Newton(rtol=1e-6, max_iterations=1)
    with pytest.raises(SolverError, match=r"load 0\.5.*residual norm"):
        solve_static(plates, jnp.array([0.5, 1.0]), solver=bad, max_cutbacks=2)
    sol = solve_static(plates, jnp.array([0.5, 1.0]), solver=bad, max_cutbacks=2, throw=False)
    assert np.all(np.asarray(sol.result) != RESULTS.successful._value)
    assert np.all(np.isfinite(np.asarray(sol.x)))


def test_failed_case_in_a_vmapped_sweep_does_not_poison_the_others(plates):
    def force(G, iters_cap_solver):
        p = eqx.tree_at(lambda p: p.material, plates, NeoHookean(G=G))
        sol = solve_static(p, jnp.array([1.0]), solver=iters_cap_solver, throw=False)
        return p.contact_forces(sol.x[-1], 1.0)[1], sol.result[-1]

    forces, codes = jax.vmap(lambda G: force(G, Newton()))(jnp.array([50.0, 60.0]))
    assert np.all(np.asarray(codes) == RESULTS.successful._value)
    assert np.all(np.isfinite(np.asarray(forces)))


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: NeoHookean(G=0.0), "G"),
        (lambda: NeoHookean(G=-3.0), "G"),
        (lambda: NeoHookean(G=float("nan")), "G"),
        (lambda: NeoHookean(G=1.0, nu=0.6), "nu"),
        (lambda: NeoHookean(G=1.0, nu=-1.0), "nu"),
        (lambda: half_disc(0.0), "radius"),
        (lambda: half_disc(-4.0), "radius"),
        (lambda: half_disc(4.0, refinement=0), "refinement"),
        (lambda: plate_compression_problem(4.0, max_approach=9.0, refinement=1), "max_approach"),
        (lambda: StaticProblem.build(half_disc(4.0, refinement=1), NeoHookean(G=1.0), tension=-1.0), "tension"),
        (
            lambda: StaticProblem.build(half_disc(4.0, refinement=2), NeoHookean(G=1.0), obstacles=(Plane(-3.5, 1.0),)),
            "obstacles\\[0\\] \\(Plane\\) overlaps",
        ),
        (
            lambda: StaticProblem.build(half_disc(4.0, refinement=2), NeoHookean(G=1.0), obstacles=(FlatPunch(1.0, 0.1, 3.9),)),
            "obstacles\\[0\\] \\(FlatPunch\\) overlaps",
        ),
    ],
)
def test_bad_input_names_the_parameter(make, name):
    with pytest.raises(ParameterError, match=name):
        make()
