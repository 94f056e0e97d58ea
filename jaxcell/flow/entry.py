"""A cell driven by plasma flow from a capillary into a long narrower tube: whether it enters,
and the Laplace threshold pressure it must overcome (thesis Eqs. 2.1 and 6.4).

``tube_entry`` runs the same monolithic fluid-structure march as a transit (``flow.fsi``, the
plasma mesh rebuilt around the cell each step) against a ``contact.NarrowingTube``.
``laplace_entry_threshold`` is the static threshold of a drop with constant tension in that
geometry, from the Young-Laplace law alone (no finite elements): the closed form of Eq. 2.1,
2 gamma (1/R_tube - 1/R_rear), with the rear radius taken from the drop's volume.
"""

from __future__ import annotations

import equinox as eqx
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from ..validate import ParameterError, check_nonnegative, check_positive, check_range
from ..contact.obstacles import NarrowingTube
from ..mesh.capillary import check_plasma_quality
from ..solvers.newton import SolverError
from .drop import region_integral
from .fsi import simulate_cell_in_flow
from .stokes import PLASMA_VISCOSITY
from .transit import _case, recorded_surface_ids


def _tube(tube_radius, entrance_radius, capillary_radius, delta, cell_radius) -> NarrowingTube:
    """The ``NarrowingTube`` of these radii (um), checked under the names of ``tube_entry``."""
    Rt = float(check_positive("tube_radius", tube_radius, unit="um"))
    ac = float(check_positive("entrance_radius", entrance_radius, unit="um"))
    check_range("capillary_radius", capillary_radius, Rt, Rt + ac, low_open=True, high_open=True, unit="um")
    d = float(check_nonnegative("delta", delta, unit="um"))
    if not ac > d:
        raise ParameterError(f"entrance_radius = {ac:g} um must exceed delta = {d:g} um")
    a = float(check_positive("cell_radius", cell_radius, unit="um"))
    if not Rt < a < float(capillary_radius):
        raise ParameterError(f"cell_radius = {a:g} um must lie between tube_radius = {Rt:g} and capillary_radius = "
                             f"{float(capillary_radius):g} um (wider than the tube it is to enter, narrower than the capillary it comes from)")
    return NarrowingTube(Rt, ac, float(capillary_radius), d)


class _MeshFailure(Exception):
    """The moving mesh degenerated (a result of the march, not of the input)."""


class EntryResult(eqx.Module):
    """Times (s), the leading and trailing edges' z (um), the tip velocity (um/s) and the
    volumes (um^3) at the start and after each step; ``entered``: True once the leading edge is
    more than a quarter tube radius beyond the furthest static front (a hemisphere of the tube's
    radius at the entrance), False if the cell settled short of it (its front moved less than
    ``settle_tol`` cell radii over the last tenth of the run), None if undecided by ``t_end``.
    (The hemisphere bounds the static fronts of a drop of constant tension; an elastic cell
    can be held with its front further in.)"""

    times: np.ndarray
    front_z: np.ndarray
    rear_z: np.ndarray
    tip_velocity: np.ndarray
    volumes: np.ndarray
    min_gap_um: float  # smallest gap of a surface node to the contact surface (< 0: penetration)
    entrance_z: float
    entered: bool | None
    error: str | None = None  # why the march stopped early (``throw=False``); None otherwise


def tube_entry(
    material, *, tension: float, pressure_drop: float, capillary_radius: float, tube_radius: float,
    entrance_radius: float, cell_radius: float, t_end: float, viscosity: float = PLASMA_VISCOSITY,
    delta: float = 0.1, start_gap: float | None = None, tube_length: float | None = None, refinement: int = 2,
    target_displacement: float | None = None, settle_tol: float = 2e-3, max_steps: int = 3000,
    tension_law: str = "isotropic", throw: bool = True,
) -> EntryResult:
    """A spherical cell (``material``, cortical ``tension`` pN/um, ``cell_radius`` um) carried
    by ``pressure_drop`` (Pa) along a capillary (contact-surface radius ``capillary_radius``)
    that narrows through an arc of ``entrance_radius`` into a tube of contact-surface radius
    ``tube_radius`` beginning at z = 0 (the wall ``delta`` further out; all um). The cell's
    leading edge starts ``start_gap`` (default half a cell radius) before the narrowing; the
    tube runs ``tube_length`` (default room for the whole cell and four tube radii) past the
    entrance. The march stops when the cell has entered (see ``EntryResult``) or at ``t_end``
    (s). A march that fails (a Newton failure after its cut-backs; the moving mesh
    degenerating: a Newtonian drop held at the entrance circulates, driven by the shear of the
    plasma leaking past it, and its Lagrangian mesh shears without end; ``max_steps`` reached
    short of both ends) raises ``SolverError``, or with ``throw=False`` returns the steps before
    the failure with ``error`` set and ``entered`` None. Bad input always raises."""
    t_end = float(check_positive("t_end", t_end, unit="s"))
    settle_tol = float(check_positive("settle_tol", settle_tol))
    surface = _tube(tube_radius, entrance_radius, capillary_radius, delta, cell_radius)
    a, Rt = float(cell_radius), float(tube_radius)
    gap = 0.5 * a if start_gap is None else float(check_positive("start_gap", start_gap, unit="um"))
    length = 4.0 * a**3 / (3.0 * Rt**2) + 4.0 * Rt if tube_length is None else float(
        check_positive("tube_length", tube_length, unit="um"))
    if length <= 2.0 * Rt:
        raise ParameterError(f"tube_length = {length:g} um must exceed twice tube_radius = {2.0 * Rt:g} um "
                             "(room for the front to pass the static hemisphere)")
    case = _case(surface, material, tension=tension, pressure_drop=pressure_drop, capillary_radius=capillary_radius,
                 cell_radius=a, front_z=-float(surface.taper_length) - gap, z1=length, viscosity=viscosity, upstream=None,
                 refinement=refinement, target_displacement=target_displacement, dt=None, tension_law=tension_law)
    mesh, layout = case.mesh, case.layout
    cell_elements = np.asarray(mesh.elements)[case.inside]
    passed = 1.25 * Rt  # a static front reaches at most the hemisphere's pole, z = R_tube
    start = np.asarray(mesh.nodes, dtype=float)

    def motion(x):
        try:
            out = layout.nodes(x)
            check_plasma_quality(mesh, out)
        except ParameterError as exc:
            raise _MeshFailure(str(exc)) from None
        return out

    def stop(t, x):
        return t >= t_end or float(np.max(x[layout.surface, 1])) > passed

    error = None
    try:
        h = simulate_cell_in_flow(mesh, case.inside, material, n_steps=max_steps, mesh_motion=motion, stop=stop,
                                  target_displacement=case.step, max_dt=0.05 * t_end, **case.setup_args)
    except (_MeshFailure, SolverError) as exc:
        h = exc.history  # the steps accepted before the failure
        t_last = float(h.times[-1]) if h.times.size else 0.0
        error = f"tube_entry: at t = {t_last:.4g} s (step {h.times.size}): {exc}"
    times = np.concatenate([[0.0], h.times])
    recorded = recorded_surface_ids(layout.surface, h.surface, "tube_entry")
    outline = np.concatenate([start[None, recorded], h.surface])
    volumes = np.concatenate([[region_integral(start, cell_elements)], h.volumes])
    front, rear = outline[:, :, 1].max(axis=1), outline[:, :, 1].min(axis=1)
    if error is None and times[-1] < t_end and front[-1] <= passed:
        error = f"tube_entry: max_steps = {max_steps} reached at t = {times[-1]:.4g} s, before t_end = {t_end:g} s"
    if error is not None and throw:
        raise SolverError(error)
    entered = None
    if front[-1] > passed:
        entered = True
    elif error is None and times[-1] >= t_end:
        earlier = np.interp(0.9 * times[-1], times, front)
        if abs(front[-1] - earlier) <= settle_tol * a:
            entered = False
    return EntryResult(times=times, front_z=front, rear_z=rear,
                       tip_velocity=np.gradient(front, times) if times.size > 1 else np.zeros(1),
                       volumes=volumes, min_gap_um=float(np.min(np.asarray(surface.signed_distance(outline)))),
                       entrance_z=0.0, entered=entered, error=error)


def _tangent_sphere(z, tube_radius, entrance_radius):
    """The sphere centred on the axis that touches the entrance arc at axial position z <= 0:
    (centre z, radius), um."""
    w = np.sqrt(entrance_radius**2 - z * z)
    s = (tube_radius + entrance_radius) / w
    return s * z, (s - 1.0) * entrance_radius


def _drop_volume(z_rear, z_front, tube_radius, entrance_radius):
    """Volume (um^3) of a drop that lies on the entrance arc from z_rear to z_front, bounded
    behind and ahead by the spheres that touch the arc there."""
    c_r, rho = _tangent_sphere(z_rear, tube_radius, entrance_radius)
    c_f, rf = _tangent_sphere(z_front, tube_radius, entrance_radius)
    h_r, h_f = z_rear - (c_r - rho), (c_f + rf) - z_front
    rear = np.pi * h_r**2 * (3.0 * rho - h_r) / 3.0
    front = np.pi * h_f**2 * (3.0 * rf - h_f) / 3.0
    z = np.linspace(z_rear, z_front, 2001)
    r = tube_radius + entrance_radius - np.sqrt(entrance_radius**2 - z * z)
    return rear + np.trapezoid(np.pi * r * r, z) + front


def _laplace_path(tension, cell_radius, tube_radius, entrance_radius, capillary_radius):
    """The quasi-static entry path of a drop of constant tension: (pressure(z_front) -> (dp Pa,
    front radius, rear radius, rear contact z), the first front contact z of the path). The
    path is parametrised by where the front cap touches the entrance arc (z <= 0, um)."""
    gamma = float(check_positive("tension", tension, unit="pN/um"))
    surface = _tube(tube_radius, entrance_radius, capillary_radius, 0.0, cell_radius)
    a, Rt, ac, l = float(cell_radius), float(tube_radius), float(entrance_radius), float(surface.taper_length)
    Rc = float(capillary_radius)
    v0 = 4.0 * np.pi * a**3 / 3.0

    def rear_at(z_front):
        vol = lambda z: _drop_volume(z, z_front, Rt, ac) - v0  # noqa: E731
        if vol(-l) < 0.0:
            raise ParameterError(f"cell_radius = {a:g} um is too large for capillary_radius = {Rc:g} um: the rear of "
                                 "the held drop would reach past the entrance arc")
        return brentq(vol, -l, z_front, xtol=1e-14)

    def pressure(z_front):
        _, rf = _tangent_sphere(z_front, Rt, ac)
        z_rear = rear_at(z_front)
        _, rho = _tangent_sphere(z_rear, Rt, ac)  # rho <= a < capillary_radius: the rear stays clear of the wall
        return 2.0 * gamma * (1.0 / rf - 1.0 / rho), rf, rho, z_rear

    # the drop touches the arc with its front where the sphere touching it there is smaller than the cell
    front_radius = lambda z: _tangent_sphere(z, Rt, ac)[1] - a  # noqa: E731
    lo = -l if front_radius(-l) < 0.0 else brentq(front_radius, -l, 0.0, xtol=1e-14)
    return pressure, lo + 1e-9 * l


def _path_maximum(pressure, lo):
    """(the largest pressure along the path from front contact ``lo`` to 0, its front contact z)."""
    best = minimize_scalar(lambda z: -pressure(z)[0], bounds=(lo, 0.0), method="bounded", options=dict(xatol=-1e-10 * lo))
    return max((pressure(z)[0], z) for z in (best.x, 0.0))


def laplace_threshold(tension: float, narrow_radius: float, cell_radius: float) -> float:
    """Thesis Eq. 2.1: the pressure drop (Pa) below which a cell of cortical ``tension``
    (pN/um) and radius ``cell_radius`` (um) does not enter a pipette or a throat of radius
    ``narrow_radius`` (um), 2 gamma (1/R_narrow - 1/R_cell), with the rear kept at the cell's
    radius (``laplace_entry_threshold`` corrects it for the volume)."""
    return 2.0 * tension * (1.0 / narrow_radius - 1.0 / cell_radius)


def laplace_entry_threshold(*, tension: float, cell_radius: float, tube_radius: float, entrance_radius: float,
                            capillary_radius: float) -> dict:
    """The smallest pressure drop (Pa) that pushes a drop of constant ``tension`` (pN/um) and
    volume 4/3 pi cell_radius^3 into the ``NarrowingTube`` of the same radii (contact surface,
    um), by the Young-Laplace law: along the quasi-static path the drop lies on the entrance arc
    between two spherical caps, and the pressure it holds is 2 gamma (1/R_front - 1/R_rear); the
    threshold is its largest value, reached where the front becomes a hemisphere of the tube's
    radius or just before. Eq. 2.1 is the same with the rear radius taken as the cell's.

    Returns ``threshold_Pa``, ``rear_radius_um`` and ``front_radius_um`` there, where the front
    touches the arc (``front_contact_z_um``), and ``eq_2_1_Pa`` = 2 gamma (1/R_tube - 1/R_cell)."""
    pressure, lo = _laplace_path(tension, cell_radius, tube_radius, entrance_radius, capillary_radius)
    dp, z = _path_maximum(pressure, lo)
    _, rf, rho, _ = pressure(z)
    return dict(threshold_Pa=float(dp), rear_radius_um=float(rho), front_radius_um=float(rf), front_contact_z_um=float(z),
                eq_2_1_Pa=float(laplace_threshold(float(tension), float(tube_radius), float(cell_radius))))


def laplace_entry_equilibrium(*, pressure_drop: float, tension: float, cell_radius: float, tube_radius: float,
                              entrance_radius: float, capillary_radius: float) -> dict:
    """The static shape of a drop held at the entrance of the ``NarrowingTube`` by a
    ``pressure_drop`` (Pa) below ``laplace_entry_threshold``: on the path's stable branch, where
    2 gamma (1/R_front - 1/R_rear) equals it. Returns the front pole's and rear pole's z
    (``front_z_um``, ``rear_z_um``) and the two radii (um)."""
    dp = float(check_positive("pressure_drop", pressure_drop, unit="Pa"))
    pressure, lo = _laplace_path(tension, cell_radius, tube_radius, entrance_radius, capillary_radius)
    limit, z_max = _path_maximum(pressure, lo)
    if not dp < limit:
        raise ParameterError(f"pressure_drop = {dp:g} Pa must be below the entry threshold {limit:.6g} Pa "
                             "(above it no static shape holds the drop)")
    first = pressure(lo)[0]
    if first > dp:
        raise ParameterError(f"pressure_drop = {dp:g} Pa is below {first:.6g} Pa, where the drop first "
                             "touches the entrance arc with its front")
    z = brentq(lambda z: pressure(z)[0] - dp, lo, z_max, xtol=1e-14)
    _, rf, rho, z_rear = pressure(z)
    Rt, ac = float(tube_radius), float(entrance_radius)
    c_f, _ = _tangent_sphere(z, Rt, ac)
    c_r, _ = _tangent_sphere(z_rear, Rt, ac)
    return dict(front_z_um=float(c_f + rf), rear_z_um=float(c_r - rho), front_radius_um=float(rf), rear_radius_um=float(rho))
