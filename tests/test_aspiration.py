"""Micropipette aspiration (thesis Table I geometry): equilibrium of the outputs, volume, time-step
convergence, the Newtonian threshold of Eq. 2.1, and the command line."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcell.cli import main
from jaxcell.fem import forms
from jaxcell.materials import maxwell, newtonian
from jaxcell.problems.aspiration import aspirate, aspiration_problem, flows_continuously
from jaxcell.problems.transient import StepController

DONG = dict(G=14.25, mu=15.0, gamma=31.0, dp=19.6)
R_CELL, R_PIPETTE = 4.27, 2.14


def _suction_force(problem, x, dp):
    """Axial resultant (pN) of the suction on the surface beyond the mouth: dp d(V_beyond)/dz
    under a rigid axial translation of the current surface."""
    u, _ = problem.split(x)
    pos = problem.reference_nodes + u

    def volume(dz):
        edges = pos.at[:, 1].add(dz)[problem.surface_edges]
        return jnp.sum(jax.vmap(forms.edge_volume_beyond, in_axes=(0, None))(edges, problem.suction_plane))

    return dp * jax.grad(volume)(0.0)


@pytest.fixture(scope="module")
def dong():
    setup = aspiration_problem(maxwell(DONG["G"], DONG["mu"], finite_strain=False), tension=DONG["gamma"], refinement=3)
    times = np.linspace(0.0, 0.4, 5)
    fine = aspirate(setup, DONG["dp"], times, controller=StepController(rtol=1e-4))
    coarse = aspirate(setup, DONG["dp"], times, controller=StepController(rtol=1e-2))
    return setup, times, fine, coarse


def test_dong_jump_then_flow_with_exact_volume_and_force_balance(dong):
    """Dong's case: an instantaneous jump into the pipette, then a growing aspirated length; the
    volume is conserved to 1e-10; and at every output the force on the pipette balances the
    suction resultant dp d(V_beyond)/dz to 1e-6 (no inertia, a negligible holding spring)."""
    setup, times, fine, _ = dong
    L = np.asarray(fine.length_um)
    print("Dong refinement 3: L(t) =", np.round(L, 4), "d(t) =", np.round(np.asarray(fine.displacement_um), 4))
    assert 0.3 < L[0] < 1.0  # um; the refinement-4 value is 0.596
    assert np.all(np.diff(L) > 0.0)
    assert np.max(np.abs(np.asarray(fine.volume_change))) < 1e-10
    for x, reported in zip(fine.x, np.asarray(fine.contact_force_pN)):
        contact = float(setup.problem.contact_forces(x, 0.0)[0])
        suction = float(_suction_force(setup.problem, x, DONG["dp"]))
        assert contact == pytest.approx(suction, rel=1e-6)
        assert contact == pytest.approx(reported, rel=1e-12)
    print("contact force", contact, "pN; suction resultant", suction, "pN")


def test_dong_time_step_convergence(dong):
    """L(t) with error tolerances 1e-2 and 1e-4 agrees within 0.2% of the aspirated length."""
    _, _, fine, coarse = dong
    Lf, Lc = np.asarray(fine.length_um), np.asarray(coarse.length_um)
    print("rtol 1e-4:", np.round(Lf, 5), "rtol 1e-2:", np.round(Lc, 5), "steps", int(fine.accepted_steps), int(coarse.accepted_steps))
    assert np.max(np.abs(Lf - Lc)) < 2e-3 * Lf[-1]
    assert int(coarse.accepted_steps) < int(fine.accepted_steps)


def test_newtonian_cell_stops_below_and_flows_above_the_threshold():
    """A Newtonian cell with tension (mu 1 Pa s) settles short of L = R_p at 0.8 dp_crit and
    flows past it at 1.2 dp_crit, dp_crit = 2 gamma (1/R_p - 1/R_c) (Eq. 2.1, 14.45 Pa)."""
    dp_crit = 2.0 * DONG["gamma"] * (1.0 / R_PIPETTE - 1.0 / R_CELL)
    setup = aspiration_problem(newtonian(1.0), tension=DONG["gamma"], refinement=3)
    kw = dict(t_end=6.0, settle_tol=1e-2, max_steps=150, controller=StepController(rtol=1e-3, dt_max=0.2), dt0=1e-2)
    below, L_below = flows_continuously(setup, 0.8 * dp_crit, **kw)
    above, L_above = flows_continuously(setup, 1.2 * dp_crit, **kw)
    print("0.8 dp_crit:", np.round(L_below, 4), "\n1.2 dp_crit:", np.round(L_above, 4))
    assert below is False and L_below[-1] < R_PIPETTE
    assert above is True


def test_command_line_json_and_csv(tmp_path, capsys):
    out = tmp_path / "asp.csv"
    png = tmp_path / "asp.png"
    code = main(["aspirate", "--t-end", "0.1", "--outputs", "2", "--refinement", "3", "--json", "--out", str(out),
                 "--plot", str(png)])
    assert code == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(capsys.readouterr().out)
    assert len(data["time_s"]) == len(data["length_um"]) == 3
    assert data["time_s"][-1] == pytest.approx(0.1)
    assert 0.0 < data["length_um"][0] < data["length_um"][-1]
    assert out.read_text().splitlines()[0].startswith("time_s,length_um")


def test_command_line_bad_input_is_one_line(capsys):
    assert main(["aspirate", "--pipette-radius", "5", "--refinement", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pipette_radius = 5" in err[0]
    with pytest.raises(SystemExit) as exc:
        main(["aspirate", "--dp", "-1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "dp = -1 must be > 0" in err and len(err.strip().splitlines()) == 1  # no usage block
