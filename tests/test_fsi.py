"""Monolithic fluid-structure interaction: a cell (the indentation kernels: mixed viscoelastic
element, cortical tension) carried by plasma Stokes flow on a moving mesh, against the force-free
sphere and drop of ``jaxcell.flow.bodies`` (independent constraint formulations)."""

import math

import numpy as np
import pytest

from jaxcell.flow.bodies import body_in_poiseuille
from jaxcell.flow.fsi import simulate_cell_in_flow
from jaxcell.materials import maxwell, newtonian
from jaxcell.mesh.tube import elements_inside, tube

R0, A, MU, L, DP = 1.0, 0.3, 1e-3, 10.0, 1.0
U_MAX = DP * R0**2 / (4 * MU * L)
GAMMA = MU * U_MAX / 0.01  # capillary number 0.01


@pytest.mark.parametrize(
    "material, viscosity_ratio, tolerance",
    [
        # a Newtonian cell of the plasma's viscosity is a drop: measured 2e-4 from it after 10 steps
        (newtonian(MU), 1.0, 1e-3),
        # a Maxwell cell 10^6 times stiffer than the viscous stresses is a rigid sphere: measured 1e-7
        (maxwell(1e3, 1e3), math.inf, 1e-5),
    ],
    ids=["newtonian-cell-is-a-drop", "stiff-cell-is-rigid"],
)
def test_a_cell_carried_by_poiseuille_flow_moves_at_the_force_free_speed(material, viscosity_ratio, tolerance):
    mesh = tube(R0, 0.5 * L, 0.5 * L, body_radius=A, refinement=3, include_body=True)
    inside = elements_inside(mesh, 0.0, A)
    h = simulate_cell_in_flow(mesh, inside, material, tension=GAMMA, dt=0.2 * MU * A / GAMMA, n_steps=10,
                              end_pressures={"inlet": DP, "outlet": 0.0}, viscosity=MU)
    steady = body_in_poiseuille(R0, A, viscosity_ratio, pressure_drop=DP, length=L, viscosity=MU, refinement=3)
    print(h.centroid_velocity / U_MAX, steady.speed_ratio)
    assert h.centroid_velocity[-1] / U_MAX == pytest.approx(steady.speed_ratio, rel=tolerance)
    assert abs(h.volumes[-1] / h.volumes[0] - 1.0) < 1e-9  # the mixed element keeps J = 1
    travelled = float(np.mean(h.surface[-1][:, 1]) - np.mean(h.surface[0][:, 1]))
    assert travelled > 0.0  # downstream: inlet pressure above the outlet's


def test_the_cells_tension_relaxes_a_deformed_newtonian_cell_at_the_small_deformation_rate():
    """The cell's tension and viscosity through the solid kernels (Lagrangian, no elasticity):
    a Newtonian cell of the plasma's viscosity, deformed into rho = a (1 + 0.02 P2), relaxes at
    Rallison's rate (see test_drop); first order in dt: measured 0.943 and 0.965 of it at 10
    and 20 steps per time constant (0.977 at 40). Asserted: within 5% at 20 and closer than at 10."""
    from jaxcell.flow.drop import deformed, p2_amplitude, relaxation_rate
    from jaxcell.mesh import Mesh

    base = tube(10.0, 30.0, 30.0, body_radius=1.0, refinement=3, include_body=True)
    inside = elements_inside(base, 0.0, 1.0)
    mesh = Mesh(deformed(base, 0.0, 1.0, 0.02, 3.0), base.elements, base.boundary_edges, base.edge_tags, base.tag_names)
    rate = relaxation_rate(1.0)
    ratios = []
    for n in (10, 20):
        h = simulate_cell_in_flow(mesh, inside, newtonian(1.0), tension=1.0, dt=1.0 / (rate * n), n_steps=2 * n, viscosity=1.0)
        eps = np.array([p2_amplitude(p)[1] for p in h.surface])
        ratios.append(-np.polyfit(h.times, np.log(eps), 1)[0] / rate)
    print("rate / theory", ratios)
    assert abs(ratios[1] - 1.0) < 0.05
    assert abs(ratios[1] - 1.0) < abs(ratios[0] - 1.0)


def test_a_step_whose_linear_solve_raises_is_cut_back(monkeypatch):
    """The sparse factorisations raise on a singular matrix (inside XLA) instead of returning a
    result code. A coupled step that raises is cut back like one whose Newton solve fails: here
    the first try of the first step raises (a host callback standing in for the factorisation),
    so the march goes on from half the step, and its times are the halved step's multiples;
    when every try raises, the error names the step, the time and the reason, and carries the
    steps accepted before it (``err.history``)."""
    import jax
    import jax.numpy as jnp

    from jaxcell.flow import fsi
    from jaxcell.solvers import SolverError

    def host(_):
        raise RuntimeError("factorisation failed (singular matrix?)")

    raising = jax.jit(lambda x: jax.pure_callback(host, jax.ShapeDtypeStruct((), jnp.float64), x))
    real, calls = fsi._coupled_step, []

    def first_raises(system, x0):
        calls.append(float(system.dt))
        if len(calls) == 1:
            raising(jnp.asarray(0.0)).block_until_ready()
        return real(system, x0)

    monkeypatch.setattr(fsi, "_coupled_step", first_raises)
    mesh = tube(R0, 0.5 * L, 0.5 * L, body_radius=A, refinement=1, include_body=True)
    inside = elements_inside(mesh, 0.0, A)
    dt = 0.2 * MU * A / GAMMA
    h = simulate_cell_in_flow(mesh, inside, maxwell(1e3, 1e3), tension=GAMMA, dt=dt, n_steps=2,
                              end_pressures={"inlet": DP, "outlet": 0.0}, viscosity=MU)
    assert calls[:2] == [pytest.approx(dt), pytest.approx(0.5 * dt)]
    np.testing.assert_allclose(h.times, [0.5 * dt, dt], rtol=1e-12)
    monkeypatch.setattr(fsi, "_coupled_step", lambda system, x0: raising(jnp.asarray(0.0)).block_until_ready())
    with pytest.raises(SolverError, match=r"coupled step 0 at t = 0 s .*the linear solve failed \(RuntimeError: factorisation failed") as failed:
        simulate_cell_in_flow(mesh, inside, maxwell(1e3, 1e3), tension=GAMMA, dt=dt, n_steps=2,
                              end_pressures={"inlet": DP, "outlet": 0.0}, viscosity=MU, max_cutbacks=1)
    assert failed.value.history.times.size == 0 and failed.value.history.surface.shape[0] == 0

    # the first step is accepted, every try of the second raises: the error keeps the first
    calls.clear()

    def only_first_succeeds(system, x0):
        calls.append(float(system.dt))
        if len(calls) > 1:
            raising(jnp.asarray(0.0)).block_until_ready()
        return real(system, x0)

    monkeypatch.setattr(fsi, "_coupled_step", only_first_succeeds)
    with pytest.raises(SolverError, match=r"coupled step 1 at t = ") as failed:
        simulate_cell_in_flow(mesh, inside, maxwell(1e3, 1e3), tension=GAMMA, dt=dt, n_steps=3,
                              end_pressures={"inlet": DP, "outlet": 0.0}, viscosity=MU, max_cutbacks=1)
    kept = failed.value.history
    np.testing.assert_allclose(kept.times, [dt], rtol=1e-12)
    assert kept.surface.shape[0] == kept.volumes.size == kept.centroid_velocity.size == 1
    np.testing.assert_allclose(kept.volumes[0], h.volumes[0], rtol=1e-3)  # the same cell, a step on
    assert np.all(np.isfinite(kept.final_nodes)) and not np.allclose(kept.final_nodes, np.asarray(mesh.nodes))
