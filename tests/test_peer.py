"""jaxcell against an independent implementation of the same discrete problem on scikit-fem
(``benchmarks/peers/skfem_compression.py``: hand-written residual and tangent, skfem assembly):
plates compressing an incompressible neo-Hookean sphere."""

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

import jaxcell

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.peers.skfem_compression import SkfemPlateCompression  # noqa: E402


def test_plate_compression_forces_match_the_skfem_peer():
    problem = jaxcell.plate_compression_problem(4.0, jaxcell.NeoHookean(G=100.0), tension=0.0, max_approach=1.6,
                                                refinement=2)
    loads = np.array([0.5, 1.0])
    sol = jaxcell.solve_static(problem, jnp.asarray(loads))
    force = np.asarray(jax.vmap(lambda x, l: problem.contact_forces(x, l)[1])(sol.x, jnp.asarray(loads)))

    peer = SkfemPlateCompression(np.asarray(problem.reference_nodes), np.asarray(problem.elements), G=100.0,
                                 radius=4.0, max_approach=1.6)
    assert np.isclose(peer.contact_stiffness, float(problem.contact_stiffness), rtol=1e-12)
    res = peer.solve(loads, keep_states=True)

    print("forces jaxcell", force, "peer", res.force_pN)
    assert np.all(force > 100.0)  # the plates are well in contact
    # The same discrete problem: agreement to the Newton tolerance, far inside the 0.5 % asked for.
    np.testing.assert_allclose(res.force_pN, force, rtol=1e-8)
    n_u = 2 * problem.n_nodes
    np.testing.assert_allclose(res.x[:, :n_u], np.asarray(sol.x)[:, :n_u], rtol=0, atol=1e-9)
    # the same Newton path (an iteration more or less only if a residual fell right at the tolerance)
    assert np.all(np.abs(res.iterations - np.asarray(sol.iterations)) <= 1)


def test_viscoelastic_relaxation_forces_match_the_skfem_peer():
    """Plates ramped over 4 steps and held on a small-strain standard solid (backward Euler,
    fixed steps): jaxcell's ``solve_transient`` and the skfem peer with hand-written
    incremental potential and internal-variable update take the same steps and agree to the
    Newton tolerance at every one."""
    from benchmarks.peers.skfem_relaxation import peer_from_jaxcell
    from jaxcell.materials import standard_solid
    from jaxcell.problems.transient import LoadProgram, StepController, solve_transient

    material = standard_solid(50.0, 50.0, 50.0, finite_strain=False)  # tau = 1 s
    problem = jaxcell.plate_compression_problem(4.0, material, tension=0.0, max_approach=1.6, refinement=2)
    dt = 0.125
    ts = dt * np.arange(1, 9)  # 4 ramp steps to D = 1.6 um, 4 hold steps
    program = LoadProgram.ramp_hold(1.0, 0.5)
    # the peer starts each step's Newton solve from the last state, so this run does too (no
    # predictor): the iteration counts then compare like with like
    sol = solve_transient(problem, jnp.asarray(ts), load=program, dt0=dt,
                          controller=StepController(adaptive=False, dt_max=dt), adjoint="forward", predictor=False)
    force = np.asarray(jax.vmap(lambda x, l: problem.contact_forces(x, l)[1])(sol.x, program(jnp.asarray(ts))))

    peer = peer_from_jaxcell(problem, radius=4.0, max_approach=1.6)
    assert np.isclose(peer.contact_stiffness, float(problem.contact_stiffness), rtol=1e-12)
    assert np.isclose(peer.tolerance, float(problem.residual_tolerance()), rtol=1e-12)
    res = peer.relax(ts, np.asarray(program.times), np.asarray(program.values), dt0=dt, dt_max=dt, keep_states=True)

    print("forces jaxcell", force, "peer", res.force_pN)
    assert force[3] > 500.0 and force[-1] < 0.95 * force[3]  # loaded, then relaxing during the hold
    assert (res.accepted_steps, res.rejected_steps) == (int(sol.accepted_steps), int(sol.rejected_steps)) == (8, 0)
    np.testing.assert_allclose(res.force_pN, force, rtol=1e-8)
    n_u = 2 * problem.n_nodes
    np.testing.assert_allclose(res.x[:, :n_u], np.asarray(sol.x)[:, :n_u], rtol=0, atol=1e-9)
    assert abs(res.newton_iterations - int(sol.newton_iterations)) <= 2
