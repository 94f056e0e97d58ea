"""A drop with tension pushed into a narrower tube (issue 7: the threshold pressure against
Eq. 2.1/6.4): the Young-Laplace threshold of ``flow.entry`` checked on its own, and the
fluid-structure march holding a Newtonian drop below it and letting it in above."""

import numpy as np
import pytest

from jaxcell.validate import ParameterError
from jaxcell.flow.entry import _tangent_sphere, laplace_entry_equilibrium, laplace_entry_threshold, tube_entry
from jaxcell.materials import newtonian
from jaxcell.solvers.newton import SolverError

GEOMETRY = dict(capillary_radius=1.25, tube_radius=0.5, entrance_radius=2.0)


def _profile_volume(z_rear, z_front, Rt, ac, n=400001):
    """The drop's volume by brute force: its radius on a fine axial grid (the rear sphere, the
    arc, the front sphere), integrated as a solid of revolution."""
    c_r, rho = _tangent_sphere(z_rear, Rt, ac)
    c_f, rf = _tangent_sphere(z_front, Rt, ac)
    z = np.linspace(c_r - rho, c_f + rf, n)
    r = np.where(z < z_rear, np.sqrt(np.clip(rho**2 - (z - c_r) ** 2, 0, None)),
                 np.where(z > z_front, np.sqrt(np.clip(rf**2 - (z - c_f) ** 2, 0, None)),
                          Rt + ac - np.sqrt(np.clip(ac**2 - z**2, 0, None))))
    return np.trapezoid(np.pi * r * r, z)


def test_the_laplace_threshold_is_the_largest_pressure_a_drop_of_the_cells_volume_holds():
    """At the threshold the drop (rear sphere, arc, front sphere) has the cell's volume, found
    by brute-force quadrature (1e-6); no front position along the entrance arc holds more
    pressure (a 300-point scan of the whole path); the threshold lies below Eq. 2.1 (the rear is smaller than
    the cell) and tends to it as the tube narrows (the drop's share inside vanishes)."""
    res = laplace_entry_threshold(tension=1.0, cell_radius=1.0, **GEOMETRY)
    Rt, ac = GEOMETRY["tube_radius"], GEOMETRY["entrance_radius"]
    z_f = res["front_contact_z_um"]
    # the rear contact point from the rear radius: rho = (s - 1) a_c with s = (Rt + a_c) / sqrt(a_c^2 - z^2)
    s = res["rear_radius_um"] / ac + 1.0
    z_r = -np.sqrt(ac**2 - ((Rt + ac) / s) ** 2)
    assert _profile_volume(z_r, z_f, Rt, ac) == pytest.approx(4.0 * np.pi / 3.0, rel=1e-6)
    assert res["front_radius_um"] == pytest.approx(_tangent_sphere(z_f, Rt, ac)[1], rel=1e-12)
    assert 2.0 * (1.0 / res["front_radius_um"] - 1.0 / res["rear_radius_um"]) == pytest.approx(res["threshold_Pa"], rel=1e-12)
    # the tangent sphere on its own: its centre on the axis, its distance to the arc's centre
    # (Rt + a_c, 0) equal to a_c + its radius, and the arc's point between them on it
    for z in (-1.0, -0.3, 0.0):
        c, rad = _tangent_sphere(z, Rt, ac)
        assert np.hypot(Rt + ac, c) == pytest.approx(ac + rad, rel=1e-12)
        point = np.array([0.0, c]) + rad / (ac + rad) * np.array([Rt + ac, -c])
        assert point[1] == pytest.approx(z, abs=1e-12)
        assert point[0] == pytest.approx(Rt + ac - np.sqrt(ac**2 - z**2), rel=1e-12)
    # the scan: the pressure at every front position of the path, with the rear found by the
    # brute-force volume (the path starts where the sphere touching the arc is the cell's size)
    from scipy.optimize import brentq

    from jaxcell.contact import NarrowingTube

    l = float(NarrowingTube(Rt, ac, GEOMETRY["capillary_radius"], 0.0).taper_length)
    start = brentq(lambda z: _tangent_sphere(z, Rt, ac)[1] - 1.0, -l, 0.0)
    scan = []
    for z in np.linspace(start + 1e-6, 0.0, 300):
        z_rear = brentq(lambda zr: _profile_volume(zr, z, Rt, ac, 20001) - 4.0 * np.pi / 3.0, -l, z - 1e-9)
        scan.append(2.0 * (1.0 / _tangent_sphere(z, Rt, ac)[1] - 1.0 / _tangent_sphere(z_rear, Rt, ac)[1]))
    assert max(scan) <= res["threshold_Pa"] * (1 + 1e-6)
    assert max(scan) == pytest.approx(res["threshold_Pa"], rel=1e-4)
    assert res["threshold_Pa"] < res["eq_2_1_Pa"] == pytest.approx(2.0 * (1 / 0.5 - 1.0))
    ratios = [laplace_entry_threshold(tension=1.0, cell_radius=1.0, capillary_radius=1.25, tube_radius=Rt,
                                      entrance_radius=2.0)["threshold_Pa"] / (2.0 * (1.0 / Rt - 1.0))
              for Rt in (0.5, 0.25, 0.1)]
    assert ratios[0] < ratios[1] < ratios[2] < 1.0 and ratios[2] > 0.995
    # held below the threshold: the stable shape holds exactly the pressure, and creeps towards
    # the threshold's shape as the pressure rises to it
    shapes = [laplace_entry_equilibrium(pressure_drop=f * res["threshold_Pa"], tension=1.0, cell_radius=1.0, **GEOMETRY)
              for f in (0.85, 1.0 - 1e-9)]
    assert 2.0 * (1 / shapes[0]["front_radius_um"] - 1 / shapes[0]["rear_radius_um"]) == pytest.approx(
        0.85 * res["threshold_Pa"], rel=1e-10)
    assert shapes[1]["front_radius_um"] == pytest.approx(res["front_radius_um"], rel=1e-3)
    assert shapes[0]["front_z_um"] < shapes[1]["front_z_um"] < GEOMETRY["tube_radius"]


def test_bad_entry_geometry_is_named():
    with pytest.raises(ParameterError, match="capillary_radius = 2.5 um is outside the valid range"):
        laplace_entry_threshold(tension=1.0, cell_radius=1.0, capillary_radius=2.5, tube_radius=0.5, entrance_radius=1.0)
    with pytest.raises(ParameterError, match="tube_radius = -0.5"):
        laplace_entry_threshold(tension=1.0, cell_radius=1.0, capillary_radius=1.25, tube_radius=-0.5, entrance_radius=2.0)
    for a in (0.4, 1.6):  # narrower than the tube, wider than the capillary
        with pytest.raises(ParameterError, match=f"cell_radius = {a:g} um must lie between tube_radius"):
            laplace_entry_threshold(tension=1.0, cell_radius=a, **GEOMETRY)
    with pytest.raises(ParameterError, match="tension"):
        laplace_entry_threshold(tension=-1.0, cell_radius=1.0, **GEOMETRY)
    with pytest.raises(ParameterError, match="pressure_drop = 2 Pa must be below the entry threshold"):
        laplace_entry_equilibrium(pressure_drop=2.0, tension=1.0, cell_radius=1.0, **GEOMETRY)
    with pytest.raises(ParameterError, match="t_end"):
        tube_entry(newtonian(1.0), tension=1.0, pressure_drop=1.0, cell_radius=1.0, t_end=0.0, **GEOMETRY)


def _entry(fraction, delta):
    dp = fraction * laplace_entry_threshold(tension=1.0, cell_radius=1.0, **GEOMETRY)["threshold_Pa"]
    r = tube_entry(newtonian(1.0), tension=1.0, pressure_drop=dp, cell_radius=1.0, delta=delta, t_end=20.0,
                   refinement=3, **GEOMETRY)
    print("entry at", fraction, "delta", delta, "entered", r.entered, "front", r.front_z[-1], "t", r.times[-1],
          "steps", len(r.times))
    assert np.max(np.abs(r.volumes / r.volumes[0] - 1.0)) < 1e-9
    assert r.min_gap_um > -1e-3 * delta
    return r


@pytest.mark.slow
def test_a_newtonian_drop_held_at_the_entrance_takes_the_laplace_shape_as_the_film_thins():
    """A Newtonian drop (radius 1, 1 Pa s, tension 1 pN/um) driven by plasma flow towards a tube
    of half its radius at 0.85 of the Young-Laplace threshold settles with its front short of
    the tube's hemisphere; at 1.1 it enters. The plasma leaking past the held drop through the
    film (delta) pushes it in by its shear, so the held front lies beyond the Young-Laplace
    equilibrium by an amount first order in delta: halving the film from 0.025 to 0.0125 um
    divides the offset by 1.5 to 2.5 (1.61 measured), and the linear extrapolation to no film
    lands within 0.02 um of the Young-Laplace front (0.011 measured, 0.7% of the threshold in
    pressure). Volume to 1e-9; the contact surface crossed by less than 1e-3 of the film."""
    geo = dict(tension=1.0, cell_radius=1.0, **GEOMETRY)
    static = laplace_entry_equilibrium(pressure_drop=0.85 * laplace_entry_threshold(**geo)["threshold_Pa"], **geo)
    held = {delta: _entry(0.85, delta) for delta in (0.025, 0.0125)}
    for r in held.values():
        assert r.entered is False and r.front_z[-1] < GEOMETRY["tube_radius"]
    offsets = {d: r.front_z[-1] - static["front_z_um"] for d, r in held.items()}
    print("Laplace front", static["front_z_um"], "offsets", offsets)
    assert offsets[0.0125] > 0.0
    assert 1.5 < offsets[0.025] / offsets[0.0125] < 2.5
    extrapolated = 2.0 * held[0.0125].front_z[-1] - held[0.025].front_z[-1]
    assert extrapolated == pytest.approx(static["front_z_um"], abs=0.02)
    entered = _entry(1.1, 0.025)
    assert entered.entered is True and entered.times[-1] < 20.0


def test_a_march_that_runs_out_of_steps_says_so():
    """Out of steps before t_end and short of the tube: an error that names max_steps and the
    time reached, raised, or returned with throw=False (entered None), never a silent result."""
    kw = dict(tension=1.0, pressure_drop=1.0, cell_radius=1.0, t_end=20.0, refinement=2, max_steps=2, **GEOMETRY)
    with pytest.raises(SolverError, match="max_steps = 2 reached at t = "):
        tube_entry(newtonian(1.0), **kw)
    r = tube_entry(newtonian(1.0), throw=False, **kw)
    assert r.entered is None and "max_steps = 2" in r.error and len(r.times) == 3
