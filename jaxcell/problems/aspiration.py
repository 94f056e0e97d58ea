"""Micropipette aspiration (thesis sec. 3.1, 4.4; Table I): a cell pulled by a step suction into
a rigid pipette with a rounded tip, frictionless contact, cortical tension.

The pipette's axis is the cell's axis; it opens towards the cell (downwards) at z = tip_z and
extends along +z. Suction acts on the cell surface beyond the mouth plane (where the bore
starts, z = tip_z + h/2) as the potential -dp * V_inside.
"""

import equinox as eqx
import jax
import numpy as np

from .._validate import check_positive
from ..contact import Pipette
from ..materials import AbstractMaterial
from ..mesh import half_disc
from ..solvers.newton import Newton
from .static import StaticProblem
from .transient import LoadProgram, StepController, solve_transient


def aspiration_problem(
    material: AbstractMaterial,
    *,
    tension: float = 31.0,
    cell_radius: float = 4.27,
    pipette_radius: float = 2.14,
    wall_thickness: float = 0.43,
    refinement: int = 4,
    gap: float = 1e-3,
    contact_points: int = 8,
    contact_smoothing: float = 0.0,
):
    """The problem and its pipette: the tip's rounding touches the cell to within ``gap`` (um)."""
    check_positive("cell_radius", cell_radius, unit="um")
    check_positive("pipette_radius", pipette_radius, unit="um")
    check_positive("wall_thickness", wall_thickness, unit="um")
    half = 0.5 * wall_thickness
    rc = pipette_radius + half
    if rc >= cell_radius + half:
        raise ValueError(f"pipette_radius = {pipette_radius} um is too large for cell_radius = {cell_radius} um")
    zc = np.sqrt((cell_radius + half + gap) ** 2 - rc**2)
    pipette = Pipette(pipette_radius, wall_thickness, zc - half, 1.0)
    mesh = half_disc(cell_radius, refinement=refinement, pole_grading=2.0, surface_grading=2.0)
    bottom = int(np.argmin(mesh.nodes[:, 1]))
    problem = StaticProblem.build(
        mesh,
        material,
        tension=tension,
        obstacles=(pipette,),
        springs=[(bottom, 1, 1e-6)],
        suction_plane=zc,
        contact_points=contact_points,
        contact_smoothing=contact_smoothing,
    )
    return problem, pipette


class AspirationResult(eqx.Module):
    time_s: jax.Array
    length_um: jax.Array  # aspirated length: cell tip beyond the mouth plane
    displacement_um: jax.Array  # axial displacement of the far (bottom) pole
    volume_change: jax.Array  # relative to the undeformed mesh
    contact_force_pN: jax.Array  # axial force of the cell on the pipette
    accepted_steps: jax.Array
    rejected_steps: jax.Array


def aspirate(
    problem: StaticProblem,
    dp,
    times,
    *,
    dt0: float = 1e-3,
    controller: StepController = StepController(rtol=1e-3),
    solver: Newton = Newton(),
    max_steps: int = 4096,
    adjoint: str = "forward",
    seat: float = 0.02,
    throw: bool = True,
) -> AspirationResult:
    """Step suction ``dp`` (Pa) from t = 0; outputs at ``times`` (s).

    The suction alone would pull a sphere into a narrower hole unstably; only the contact with
    the tip holds it. Newton therefore starts from the cell translated by ``seat`` um into the
    pipette so that the tip contact is active from the first iteration.
    """
    check_positive("dp", dp, unit="Pa")
    x0 = problem.zeros().at[1 : 2 * problem.n_nodes : 2].set(seat)
    sol = solve_transient(
        problem,
        times,
        suction=LoadProgram.constant(dp),
        dt0=dt0,
        controller=controller,
        solver=solver,
        max_steps=max_steps,
        adjoint=adjoint,
        x0=x0,
        throw=throw,
    )
    top = int(np.argmax(np.asarray(problem.reference_nodes[:, 1])))
    bottom = int(np.argmin(np.asarray(problem.reference_nodes[:, 1])))

    def outputs(x):
        u, _ = problem.split(x)
        tip = problem.reference_nodes[top, 1] + u[top, 1]
        return tip - problem.suction_plane, u[bottom, 1], problem.volume(x), problem.contact_forces(x, 0.0)[0]

    L, d, V, Fc = jax.vmap(outputs)(sol.x)
    V0 = problem.volume(problem.zeros())
    L0 = problem.reference_nodes[top, 1] - problem.suction_plane
    return AspirationResult(sol.ts, L - L0, d, V / V0 - 1.0, Fc, sol.accepted_steps, sol.rejected_steps)
