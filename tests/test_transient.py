"""Transient (viscoelastic) finite-element solves against closed forms, and the suction term."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcell import rectangle
from jaxcell.fem import forms
from jaxcell.materials import maxwell
from jaxcell.problems import StaticProblem
from jaxcell.problems.aspiration import aspiration_problem
from jaxcell.problems.transient import LoadProgram, StepController, solve_transient

G, MU, LAM = 10.0, 5.0, 1.5


def _relaxation(scheme, controller, ts):
    mesh = rectangle(1.0, 1.0, 1, 1)
    top, bottom = mesh.nodes_tagged("top"), mesh.nodes_tagged("bottom")
    fixed = [(n, 1, 0.0) for n in bottom] + [(n, 1, LAM - 1.0) for n in top]
    problem = StaticProblem.build(mesh, maxwell(G, MU, scheme=scheme), fixed=fixed, surface_tags=("right",))
    top_rows = np.searchsorted(np.asarray(problem.dirichlet_dofs), 2 * top + 1)
    sol = solve_transient(problem, ts, load=LoadProgram.constant(1.0), dt0=0.01, controller=controller)
    force = np.asarray(sol.reactions)[:, top_rows].sum(axis=1)
    exact = 3.0 * G * np.log(LAM) * np.exp(-np.asarray(ts) * G / MU) * np.pi / LAM
    return force, exact, sol


def test_fe_maxwell_relaxation_after_a_50_percent_step_stretch():
    """Incompressible cylinder stretched 50% at t = 0 and held: the axial force follows the
    model's closed form 3 G ln(l) exp(-t/tau) * area (exact for the exponential update, 1e-10);
    backward Euler with steps dt converges at first order (measured from dt and dt/2)."""
    ts = jnp.array([0.25, 0.5, 1.0])
    force, exact, sol = _relaxation("exponential", StepController(rtol=1e-2), ts)
    assert np.max(np.abs(force / exact - 1.0)) < 1e-10
    errors = []
    for dt in (0.02, 0.01):
        ctrl = StepController(adaptive=False, dt_max=dt)
        force, exact, _ = _relaxation("backward_euler", ctrl, ts)
        errors.append(np.max(np.abs(force / exact - 1.0)))
    order = np.log2(errors[0] / errors[1])
    print("backward Euler errors", errors, "order", order)
    assert 0.9 < order < 1.1


def test_suction_potential_pulls_with_dp_times_mouth_area():
    """d/dz of the suction potential -dp V_beyond for a rigid axial translation of the
    undeformed sphere is -dp pi (R^2 - z_m^2) (the mouth cross-section), within 1% (the step at
    the mouth is smoothed over half a node spacing)."""
    problem, pipette = aspiration_problem(maxwell(14.25, 15.0, finite_strain=False), refinement=3)
    X = problem.reference_nodes

    def volume(dz):
        pos = X.at[:, 1].add(dz)[problem.surface_edges]
        return jnp.sum(jax.vmap(forms.edge_volume_beyond, in_axes=(0, None, None))(pos, problem.suction_plane, problem.suction_width))

    dV = float(jax.grad(volume)(0.0))
    R, zm = 4.27, float(problem.suction_plane)
    assert dV == pytest.approx(np.pi * (R**2 - zm**2), rel=0.01)
    assert float(volume(-10.0)) == pytest.approx(0.0, abs=1e-12)
