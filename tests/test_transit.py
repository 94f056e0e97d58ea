"""Capillary transit through a constriction (thesis Eq. 3.1) by the monolithic fluid-structure
march on a plasma mesh rebuilt around the cell each step; checked against a quasi-steady
estimate for a small, stiff cell in a mild constriction."""

import numpy as np
import pytest

from jaxcell.validate import ParameterError
from jaxcell.flow.transit import transit
from jaxcell.materials import maxwell, newtonian
from jaxcell.contact.obstacles import Constriction
from jaxcell.mesh.capillary import capillary_with_cell, check_plasma_quality
from jaxcell.mesh.quality import element_areas


def test_the_capillary_mesh_follows_the_wall_and_rebuilds_around_a_moved_cell():
    surface = Constriction(0.8, 20.0, 1.0, 0.0)

    def wall(z):
        return surface.wall_radius(z)

    assert float(wall(0.0)) == pytest.approx(0.8) and float(wall(5.0)) == pytest.approx(1.0)
    mesh, layout = capillary_with_cell(wall, -12.0, 12.0, 0.4, -6.0, refinement=2)
    z = np.linspace(-12.0, 12.0, 200001)
    # the wall edges are quadratic interpolants of the arc: 1e-3 relative
    assert element_areas(mesh).sum() == pytest.approx(np.trapezoid(wall(z), z), rel=1e-3)
    # the rebuild (jit-compiled) reproduces the built mesh to rounding
    np.testing.assert_allclose(layout.nodes(np.asarray(mesh.nodes)), np.asarray(mesh.nodes), rtol=0, atol=1e-13)
    moved = np.asarray(mesh.nodes).copy()
    cell = np.unique(np.asarray(mesh.elements)[: layout.n_cell_elements])
    moved[cell, 1] += 5.5  # into the constriction
    rebuilt = layout.nodes(moved)
    assert np.array_equal(rebuilt[cell], moved[cell])
    assert check_plasma_quality(mesh, rebuilt).min_jacobian_ratio > 0.3
    wall_nodes = mesh.nodes_tagged("wall")
    assert np.max(np.abs(rebuilt[wall_nodes, 0] - wall(rebuilt[wall_nodes, 1]))) < 1e-12


def test_a_small_stiff_cell_transits_in_the_quasi_steady_time():
    """A cell of radius 0.3 (Maxwell 1000 Pa, 1000 Pa s: rigid against the plasma's stresses) in
    a capillary of radius 1 narrowing to 0.8 (curvature radius 20), 1 Pa. Quasi-steady estimate:
    T = int dz / U(z) over the centre's path from front-at-inlet to rear-at-outlet, with
    U = 2 Q / (pi R^2) (1 - (2/3)(a/R)^2) (local Poiseuille flow of the lubrication flow rate Q,
    Faxen's correction). It neglects the wall slope (dR/dz up to 0.14) and the sphere's finite
    size in a varying tube: 1.5% asserted, measured 0.34% (0.28% at refinement 3; a step of
    0.02 or 0.04 um changes T by 1e-5)."""
    Rc, Rm, curvature, a, mu, dp = 1.0, 0.8, 20.0, 0.3, 1e-3, 1.0
    r = transit(maxwell(1e3, 1e3), tension=1.0, pressure_drop=dp, capillary_radius=Rc, min_radius=Rm,
                curvature_radius=curvature, cell_radius=a, viscosity=mu, delta=0.0, refinement=2, target_displacement=0.04)
    surface = Constriction(Rm, curvature, Rc, 0.0)
    half = float(surface.half_length)

    def wall(z):
        return np.asarray(surface.contact_radius(z))

    z = np.linspace(-half - 0.5 * a - 2 * a - 4 * Rc, half + 2 * a + 4 * Rc, 200001)
    Q = dp / np.trapezoid(8 * mu / (np.pi * wall(z) ** 4), z)
    zc = np.linspace(-half - a, half + a, 20001)
    R = wall(zc)
    expected = np.trapezoid(1.0 / (2 * Q / (np.pi * R**2) * (1 - (2 / 3) * (a / R) ** 2)), zc)
    print("transit", r.transit_time_s, "quasi-steady", expected, "steps", len(r.times))
    assert r.completed
    assert r.transit_time_s == pytest.approx(expected, rel=1.5e-2)
    assert 0.0 < r.entry_time_s < r.exit_time_s <= r.times[-1]
    assert np.all(r.tip_velocity > 0.0)
    # faster in the constriction's throat: the same flow rate through a narrower section
    middle = np.argmin(np.abs(0.5 * (r.front_z + r.rear_z)))
    assert r.tip_velocity[middle] > r.tip_velocity[0]
    assert np.max(np.abs(r.volumes / r.volumes[0] - 1.0)) < 1e-9


def test_a_cell_wider_than_the_throat_squeezes_through_in_contact():
    """A Newtonian cell (1 Pa s, tension 1 pN/um, radius 1) through a throat of radius 0.75 with
    a 0.05 um film under the contact surface, at 1.5 x 2 gamma (1/R_min - 1/R_cell): it passes,
    slowing down in the throat, keeping its volume and not crossing the contact surface by more
    than 1e-3 of the film. (No closed form is checked here: see the closing note on the
    threshold pressure.)"""
    crit = 2.0 * (1.0 / 0.75 - 1.0)
    r = transit(newtonian(1.0), tension=1.0, pressure_drop=1.5 * crit, capillary_radius=1.25, min_radius=0.75,
                curvature_radius=3.0, cell_radius=1.0, delta=0.05, refinement=2, target_displacement=0.05)
    print("transit", r.transit_time_s, "min gap", r.min_gap_um, "steps", len(r.times))
    assert r.completed and r.transit_time_s > 0.0
    assert r.min_gap_um > -0.05e-3
    assert np.max(np.abs(r.volumes / r.volumes[0] - 1.0)) < 1e-9
    in_throat = np.abs(r.front_z) < 0.5
    assert r.tip_velocity[in_throat].min() < 0.3 * r.tip_velocity[0]
    # the outline runs from the rear pole to the front pole, both on the axis, at every step
    assert r.outline.shape[:1] == r.times.shape
    assert np.max(np.abs(r.outline[:, [0, -1], 0])) < 1e-12
    r_o, z_o = r.outline[-1, :, 0], r.outline[-1, :, 1]  # frusta between consecutive outline nodes
    chain_volume = abs(np.sum(np.pi / 3.0 * (r_o[:-1] ** 2 + r_o[:-1] * r_o[1:] + r_o[1:] ** 2) * np.diff(z_o)))
    assert chain_volume == pytest.approx(r.volumes[-1], rel=0.05)


@pytest.mark.slow
def test_the_thesis_tension_law_holds_back_a_cell_drawn_into_the_throat():
    """The cell of the contact test with the tension as a constant second Piola-Kirchhoff
    stress (``tension_law="initial_stress"``, the thesis's shell). Drawn out along the axis in
    the throat, its meridional tension gamma lambda_m / lambda_h exceeds gamma, so it passes more
    slowly than with the isotropic tension; the host and the compiled march take the same steps
    and give the same time (1e-9); volume kept to 1e-9, the contact surface respected."""
    crit = 2.0 * (1.0 / 0.75 - 1.0)
    kw = dict(tension=1.0, pressure_drop=1.5 * crit, capillary_radius=1.25, min_radius=0.75, curvature_radius=3.0,
              cell_radius=1.0, delta=0.05, refinement=2, target_displacement=0.05)
    iso = transit(newtonian(1.0), march="compiled", **kw)
    host = transit(newtonian(1.0), tension_law="initial_stress", **kw)
    compiled = transit(newtonian(1.0), tension_law="initial_stress", march="compiled", **kw)
    print("transit: isotropic", iso.transit_time_s, "initial stress", host.transit_time_s, compiled.transit_time_s)
    assert iso.completed and host.completed and compiled.completed
    assert host.transit_time_s > 1.2 * iso.transit_time_s
    assert len(compiled.times) == len(host.times)
    assert compiled.transit_time_s == pytest.approx(host.transit_time_s, rel=1e-9)
    assert np.max(np.abs(host.volumes / host.volumes[0] - 1.0)) < 1e-9
    assert host.min_gap_um > -0.05e-3


@pytest.mark.slow
def test_beyond_the_thesis_a_cell_passes_a_throat_of_half_its_radius():
    """R* = 0.5, below the thesis's 0.625: a Maxwell cell (100 Pa, 10 Pa s, tension 1 pN/um,
    radius 1) through a throat of radius 0.5 (a* 2, capillary 1.5, a 0.05 um film) at twice
    2 gamma (1/R_min - 1/R_cell). It passes, stretched in the throat to more than twice its
    diameter, keeping its volume (1e-8) and not crossing the contact surface by more than a
    tenth of the film. (The thesis-scale case, R_min 2 um for a 4 um cell at 28 Pa, is in the
    closing note: 14.4 s.)"""
    crit = 2.0 * (1.0 / 0.5 - 1.0)
    r = transit(maxwell(100.0, 10.0), tension=1.0, pressure_drop=2.0 * crit, capillary_radius=1.5, min_radius=0.5,
                curvature_radius=2.0, cell_radius=1.0, delta=0.05, refinement=2, target_displacement=0.1)
    length = np.max(r.outline[:, :, 1], axis=1) - np.min(r.outline[:, :, 1], axis=1)
    print("R* 0.5: transit", r.transit_time_s, "steps", len(r.times), "longest", length.max(), "min gap", r.min_gap_um)
    assert r.completed and r.transit_time_s > 0.0
    assert length.max() > 2.0 * 2.0
    assert np.max(np.abs(r.volumes / r.volumes[0] - 1.0)) < 1e-8
    assert r.min_gap_um > -0.1 * 0.05


@pytest.mark.slow
def test_the_plasma_viscosity_hardly_changes_a_squeeze_limited_transit():
    """Thesis Appendix C: while the cell squeezes through, the plasma's shear in the film is
    negligible, so a ten times less viscous plasma gives nearly the same transit time (here the
    cell is 1e4 and 1e5 times as viscous as the plasma). The film's drag relative to the driving
    force is about (mu_p / mu_cell) 2 L_travel L_contact / (delta R_min T*), 3.7% at 1e4 here
    (3 um of travel, 1 um of contact, T* 0.43), and it falls tenfold at 1e5: so the times may
    differ by about 4%, not more (5% asserted; at 1e3 against 1e4 they differ by 33%). A regression test: the cell, stuck
    at the throat, grew its steps and then jumped past the throat in one implicit step (the
    obstacle is seen only at a step's end); such steps are now retried shorter, so no step
    moves the cell more than 3 x the target."""
    crit = 2.0 * (1.0 / 0.75 - 1.0)
    times = []
    for viscosity in (1e-3, 1e-4):
        r = transit(newtonian(10.0), tension=1.0, pressure_drop=1.5 * crit, capillary_radius=1.25, min_radius=0.75,
                    curvature_radius=3.0, cell_radius=1.0, delta=0.05, refinement=1, target_displacement=0.1,
                    viscosity=viscosity)
        assert r.completed
        assert np.max(np.abs(np.diff(r.front_z))) <= 3.0 * 0.1 * (1 + 1e-9)
        times.append(r.transit_time_s)
    print("transit times at plasma viscosity 1e-3, 1e-4 Pa s:", times)
    assert abs(times[1] / times[0] - 1.0) < 0.05


def test_transit_inputs_are_checked():
    with pytest.raises(ParameterError, match="cell_radius"):
        transit(maxwell(100.0, 10.0), tension=1.0, pressure_drop=1.0, capillary_radius=1.0, min_radius=0.5,
                curvature_radius=5.0, cell_radius=0.95)
    with pytest.raises(ParameterError, match="capillary_radius"):
        transit(maxwell(100.0, 10.0), tension=1.0, pressure_drop=1.0, capillary_radius=1.0, min_radius=1.2,
                curvature_radius=5.0, cell_radius=0.5)
    with pytest.raises(ParameterError, match="march = 'gpu'"):
        transit(maxwell(100.0, 10.0), tension=1.0, pressure_drop=1.0, capillary_radius=1.0, min_radius=0.5,
                curvature_radius=5.0, cell_radius=0.5, march="gpu")


def test_the_transit_command_prints_one_json_object_and_rejects_bad_input(capsys, tmp_path):
    import json

    from PIL import Image

    from jaxcell.cli import main

    rc = main(["transit", "--G", "1000", "--mu", "1000", "--gamma", "1", "--dp", "1", "--rmin", "0.8", "--a", "20",
               "--cell-radius", "0.3", "--capillary-radius", "1", "--delta", "0", "--refinement", "1", "--step", "0.06",
               "--json", "--snapshots", str(tmp_path / "s.png"), "--animate", str(tmp_path / "t.gif")])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["completed"]
    with Image.open(tmp_path / "s.png") as im:
        assert im.format == "PNG"
    with Image.open(tmp_path / "t.gif") as im:
        assert im.format == "GIF" and im.n_frames > 10
    for key in ("transit_time_s", "T_star", "G_star", "R_star", "a_star", "dp_eff_Pa"):
        assert key in out
    assert out["T_star"] == pytest.approx(out["transit_time_s"] * out["dp_eff_Pa"] / 1000.0, rel=1e-12)
    assert out["R_star"] == pytest.approx(0.8 / 0.3) and out["a_star"] == pytest.approx(20 / 0.3)
    # the whole march as one compiled loop: the same steps and transit time
    rc = main(["transit", "--G", "1000", "--mu", "1000", "--gamma", "1", "--dp", "1", "--rmin", "0.8", "--a", "20",
               "--cell-radius", "0.3", "--capillary-radius", "1", "--delta", "0", "--refinement", "1", "--step", "0.06",
               "--json", "--march", "compiled"])
    compiled = json.loads(capsys.readouterr().out)
    assert rc == 0 and compiled["steps"] == out["steps"]
    assert compiled["transit_time_s"] == pytest.approx(out["transit_time_s"], rel=1e-9)
    rc = main(["transit", "--snapshots", str(tmp_path / "missing" / "s.png")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--snapshots" in err[0] and "does not exist" in err[0]
    rc = main(["transit", "--rmin", "5", "--cell-radius", "4", "--capillary-radius", "4.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "min_radius" in err[0]


def test_a_transit_cut_short_reports_no_times_rather_than_a_number():
    """Stopped after 3 steps, long before the front reaches the inlet: not completed, and the
    crossing and transit times are None (no sentinel number, no NaN)."""
    r = transit(maxwell(1e3, 1e3), tension=1.0, pressure_drop=1.0, capillary_radius=1.0, min_radius=0.8,
                curvature_radius=20.0, cell_radius=0.3, viscosity=1e-3, delta=0.0, refinement=1, target_displacement=0.04,
                max_steps=3)
    assert not r.completed and len(r.times) == 4
    assert r.entry_time_s is None and r.exit_time_s is None and r.transit_time_s is None


def test_a_batch_of_transits_checks_its_cases_and_raises_on_a_failed_one():
    """``transit_batch`` rejects a case that sets a shared (topology) argument, and with
    ``throw=True`` a failed case raises ``SolverError`` naming the case, the step and the cause
    (the throat of half the cell's radius degenerates the plasma mesh at refinement 1)."""
    from jaxcell.flow.transit import transit_batch
    from jaxcell.solvers.newton import SolverError

    common = dict(capillary_radius=1.5, cell_radius=1.0, refinement=1, target_displacement=0.1)
    case = dict(material=maxwell(100.0, 10.0), tension=1.0, pressure_drop=4.0, min_radius=0.5, curvature_radius=2.0,
                delta=0.05)
    with pytest.raises(ParameterError, match="refinement"):
        transit_batch([dict(case, refinement=2)], **common)
    with pytest.raises(ParameterError, match="empty"):
        transit_batch([], **common)
    with pytest.raises(SolverError, match=r"case 0: coupled step \d+ at t = .*degenerated: element \d+"):
        transit_batch([case], **common)


_SHARDED_TRANSITS = r"""
import jax
jax.config.update("jax_enable_x64", True)
from jaxcell._config import enable_compilation_cache
enable_compilation_cache()
import jaxcell.flow.transit as tr
from jaxcell.materials import maxwell

seen = []
march = tr._batched_march
def spy(*args):
    out = march(*args)
    seen.append(len(out.times.sharding.device_set))
    return out
tr._batched_march = spy
common = dict(capillary_radius=1.5, cell_radius=1.0, refinement=1, target_displacement=0.1)
cases = [dict(material=maxwell(100.0, 10.0), tension=1.0, pressure_drop=1.0 + 0.5 * i, min_radius=0.75,
              curvature_radius=3.0, delta=0.05) for i in range(2)]
batch = [r.transit_time_s for r in tr.transit_batch(cases, **common)]
loop = [tr.transit(**c, **common).transit_time_s for c in cases]
assert len(jax.local_devices()) == 2 and seen == [2], seen
assert all(abs(b / l - 1.0) < 1e-9 for b, l in zip(batch, loop)), (batch, loop)
print("ok")
"""


@pytest.mark.slow
def test_a_batch_of_transits_is_sharded_over_several_local_devices():
    """Two transits on two (forced) host devices: the march's record lies on both, and the
    transit times are the host march's to 1e-9 relative."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", _SHARDED_TRANSITS], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]


def test_a_failed_host_transit_with_throw_false_keeps_its_steps():
    """The host march's failure with ``throw=False``: the result carries the error (the plasma
    mesh degenerates in the throat of half the cell's radius at refinement 1) and the steps
    accepted before it, the same steps and times as the compiled march's failed case (to 1e-9);
    with ``throw=True`` the same case raises ``SolverError`` saying when, and bad input raises
    ``ParameterError`` whatever ``throw`` is."""
    from jaxcell.flow.transit import transit_batch
    from jaxcell.solvers.newton import SolverError

    common = dict(capillary_radius=1.5, cell_radius=1.0, refinement=1, target_displacement=0.1)
    case = dict(material=maxwell(100.0, 10.0), tension=1.0, pressure_drop=4.0, min_radius=0.5, curvature_radius=2.0,
                delta=0.05)
    host = transit(**case, **common, throw=False)
    (compiled,) = transit_batch([case], **common, throw=False)
    assert host.error is not None and "degenerated" in host.error and "element" in host.error
    assert compiled.error is not None and "degenerated" in compiled.error
    assert not host.completed and host.transit_time_s is None
    assert len(host.times) > 2 and len(host.times) == len(compiled.times)
    np.testing.assert_allclose(host.times, compiled.times, rtol=1e-9)
    np.testing.assert_allclose(host.front_z, compiled.front_z, rtol=1e-9, atol=1e-12)
    with pytest.raises(SolverError, match=r"coupled step \d+ at t = .* s \(dt .* s\): the moving mesh degenerated: element \d+"):
        transit(**case, **common)
    with pytest.raises(ParameterError, match="min_radius"):
        transit(**dict(case, min_radius=-1.0), **common, throw=False)
