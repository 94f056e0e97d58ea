"""Capillary transit: a cell carried by plasma flow through a constriction (thesis sec. 3.4,
Eq. 3.1), by the monolithic fluid-structure march of ``flow.fsi`` on a plasma mesh rebuilt
around the cell at every step (``mesh.capillary``).

The transit time runs from the leading edge crossing the constriction inlet (z = -l) to the
trailing edge crossing its outlet (z = +l); both crossings are found by linear interpolation
between steps. The pressure drop enters as the normal traction -dp n on the inlet and 0 on
the outlet (n outward), which drives the plasma from the inlet to the outlet. (The thesis
states the tractions as 0 at the inlet and -dp at the outlet, which with an outward normal
would drive the flow backwards; the direction of the flow is what matters here.)

The cell is in frictionless contact with the contact surface (``contact.Constriction``),
which lies ``delta`` inside the wall, so a plasma film of at least about ``delta`` stays
between the cell and the wall. The march stops with a clear error when the plasma mesh
between the cell and the wall degenerates.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._validate import ParameterError, check_positive
from ..contact.obstacles import Constriction
from ..mesh.capillary import capillary_with_cell, check_plasma_quality
from .fsi import simulate_cell_in_flow
from .stokes import PLASMA_VISCOSITY


class TransitResult(eqx.Module):
    """Times (s), the leading and trailing edges' z (um), the tip velocity (um/s) and the
    cell's outline at the start and after each step; the crossing times and the transit time (s):
    None where the front never reached the inlet or the rear never left the outlet (never NaN,
    never a sentinel number). ``completed``: the trailing edge left the constriction."""

    times: np.ndarray
    front_z: np.ndarray
    rear_z: np.ndarray
    tip_velocity: np.ndarray
    volumes: np.ndarray
    outline: np.ndarray  # (n_t, s, 2) the cell's surface nodes (r, z), rear pole to front pole, um
    min_gap_um: float  # smallest gap of a surface node to the contact surface over the march (< 0: penetration)
    entry_time_s: float | None
    exit_time_s: float | None
    transit_time_s: float | None
    completed: bool
    inlet_z: float
    outlet_z: float


def _crossing(times, values, level) -> float | None:
    above = np.flatnonzero(values >= level)
    if above.size == 0:
        return None
    k = int(above[0])
    if k == 0:
        return float(times[0])
    t0, t1, v0, v1 = times[k - 1], times[k], values[k - 1], values[k]
    return float(t0 + (level - v0) * (t1 - t0) / (v1 - v0))


def transit(
    material, *, tension: float, pressure_drop: float, capillary_radius: float, min_radius: float,
    curvature_radius: float, cell_radius: float, viscosity: float = PLASMA_VISCOSITY, delta: float = 0.1,
    start_gap: float | None = None,
    upstream: float | None = None, downstream: float | None = None, refinement: int = 3,
    target_displacement: float | None = None, dt: float | None = None, max_steps: int = 5000, progress=None,
) -> TransitResult:
    """Transit of a spherical cell (``material``, cortical ``tension`` pN/um, radius um)
    through the constriction R(z) = (R_min + a) - sqrt(a^2 - z^2) of a capillary, driven by
    ``pressure_drop`` (Pa) over the segment, in frictionless contact with the contact surface
    ``delta`` (um) inside the wall. The cell starts with its leading edge
    ``start_gap`` (default half a cell radius) upstream of the constriction inlet; the segment
    extends ``upstream`` and ``downstream`` (default 4 capillary radii beyond the cell's
    start and the constriction's outlet plus a cell diameter). Steps adapt so that the cell
    moves about ``target_displacement`` um per step (default a fortieth of its radius)."""
    dp = float(check_positive("pressure_drop", pressure_drop, unit="Pa"))
    a = float(check_positive("cell_radius", cell_radius, unit="um"))
    surface = Constriction(min_radius, curvature_radius, capillary_radius, delta)
    l = float(surface.half_length)
    Rc = float(capillary_radius)

    def wall(z):
        return np.asarray(surface.wall_radius(jnp.asarray(z, dtype=float)))

    if not a < 0.9 * Rc:
        raise ParameterError(f"cell_radius = {a:g} um must be below 0.9 x capillary_radius = {0.9 * Rc:g} um "
                             "(the cell starts in the straight capillary with a plasma gap)")
    gap = 0.5 * a if start_gap is None else float(check_positive("start_gap", start_gap, unit="um"))
    zc = -l - gap - a
    z0 = zc - a - (4.0 * Rc if upstream is None else float(upstream))
    z1 = l + 2.0 * a + (4.0 * Rc if downstream is None else float(downstream))
    mesh, layout = capillary_with_cell(wall, z0, z1, a, zc, refinement=refinement)
    inside = np.zeros(mesh.n_elements, dtype=bool)
    inside[: layout.n_cell_elements] = True
    surface_nodes = layout.surface

    def motion(x):
        out = layout.nodes(x)
        check_plasma_quality(mesh, out)
        return out

    def stop(t, x):
        return float(np.min(x[surface_nodes, 1])) > l

    u_mean = dp * Rc**2 / (8.0 * float(viscosity) * (z1 - z0))  # Poiseuille, a straight capillary
    step = a / 40.0 if target_displacement is None else float(check_positive("target_displacement", target_displacement, unit="um"))
    dt0 = step / (2.0 * u_mean) if dt is None else float(check_positive("dt", dt, unit="s"))
    h = simulate_cell_in_flow(mesh, inside, material, tension=tension, dt=dt0, n_steps=max_steps,
                              end_pressures={"inlet": dp, "outlet": 0.0}, viscosity=viscosity, mesh_motion=motion,
                              stop=stop, target_displacement=step, obstacle=surface, progress=progress)
    # the march records the surface nodes in increasing id order; the outline follows the chain
    recorded = np.unique(surface_nodes)
    if h.surface.shape[1] != recorded.size:
        raise RuntimeError(f"transit: the march recorded {h.surface.shape[1]} surface nodes, the layout has {recorded.size}")
    chain = np.searchsorted(recorded, surface_nodes)
    front = h.surface[:, :, 1].max(axis=1)
    rear = h.surface[:, :, 1].min(axis=1)
    times = np.concatenate([[0.0], h.times])
    first = mesh.nodes[surface_nodes, 1]
    front = np.concatenate([[first.max()], front])
    rear = np.concatenate([[first.min()], rear])
    t_in, t_out = _crossing(times, front, -l), _crossing(times, rear, l)
    done = t_in is not None and t_out is not None
    return TransitResult(
        times=times, front_z=front, rear_z=rear, tip_velocity=np.gradient(front, times), volumes=h.volumes,
        outline=np.concatenate([np.asarray(mesh.nodes)[surface_nodes][None], np.asarray(h.surface)[:, chain]]),
        min_gap_um=float(np.min(np.asarray(surface.signed_distance(jnp.asarray(h.surface))))),
        entry_time_s=t_in, exit_time_s=t_out, transit_time_s=(t_out - t_in) if done else None, completed=done,
        inlet_z=-l, outlet_z=l,
    )
