"""Adhesion between a rigid obstacle and the cell (StaticProblem's ``adhesion``; the
diagnosis candidate ``adhesion``): a work of adhesion W per unit current area in contact,
released over a cohesive zone of gaps 0 to ``adhesion_range``.

Closed form (Archimedes' hat-box theorem): the area of a sphere's zone is 2 pi R times its
height, so a rigid sphere of radius R at gap g0 below a plane holds the adhesive energy
-2 pi R W int_{g0} phi(g) dg, and the plane is pulled towards it by exactly 2 pi R W phi(g0),
whatever the profile phi and the reach.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcell import ParameterError, StaticProblem, half_disc
from jaxcell.contact import Plane
from jaxcell.fem import forms
from jaxcell.materials import maxwell

R, W, REACH = 4.0, 3.0, 0.2


def _sphere_under_plane(refinement, gap, contact_points=128, **kwargs):
    mesh = half_disc(R, refinement=refinement, pole_grading=4.0, surface_grading=2.0)
    top = float(np.max(mesh.nodes[:, 1]))
    return StaticProblem.build(mesh, maxwell(185.0, 31.0), tension=31.0, obstacles=(Plane(top + gap, -1.0),), travel=(0.0,),
                               adhesion=(W,), adhesion_range=REACH, contact_points=contact_points, **kwargs)


def test_profile_is_one_in_contact_zero_beyond_the_reach_and_twice_differentiable():
    g = jnp.array([-0.1, 0.0, REACH, 2 * REACH])
    assert np.allclose(forms.adhesion_profile(g, REACH), [1.0, 1.0, 0.0, 0.0])
    d1 = jax.vmap(jax.grad(lambda x: forms.adhesion_profile(x, REACH)))
    d2 = jax.vmap(jax.grad(jax.grad(lambda x: forms.adhesion_profile(x, REACH))))
    ends = jnp.array([0.0, REACH])
    assert np.max(np.abs(d1(ends))) < 1e-12 and np.max(np.abs(d2(ends))) < 1e-9
    # the peak traction 1.875 W / reach at mid-reach; the released work is W
    assert float(-d1(jnp.array([0.5 * REACH]))[0]) * REACH == pytest.approx(1.875, rel=1e-12)


@pytest.mark.parametrize("gap", [0.0, 0.05, 0.1])
def test_sphere_under_a_plane_is_pulled_by_the_hat_box_closed_form(gap):
    """The force on the plane equals 2 pi R W phi(g0) to 5e-6 on the refinement-4 sphere
    (128 Gauss points per edge, so the surface's geometry dominates the error), and the
    error falls at least as h^3 from refinement 2 to 4 (quadratic edges: the area error is
    O(h^4); measured rates 3.5 to 8)."""
    exact = 2.0 * np.pi * R * W * float(forms.adhesion_profile(jnp.asarray(gap), REACH))
    errors = []
    for refinement in (2, 3, 4):
        problem = _sphere_under_plane(refinement, gap)
        pull = -float(problem.contact_forces(problem.zeros(), 0.0)[0])  # force on the plane is -z
        errors.append(abs(pull / exact - 1.0))
    assert errors[-1] < 5e-6
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > 3.0), (errors, rates)


@pytest.mark.slow
def test_adhesive_tangent_is_the_derivative_of_its_residual():
    """With the surface inside the cohesive zone, the assembled tangent (edge Hessians by
    autodiff) equals the forward-mode derivative of the residual (relative 1e-10)."""
    problem = _sphere_under_plane(2, 0.05, contact_points=8)
    x = 0.02 * jnp.asarray(np.random.default_rng(1).standard_normal(problem.n_dofs))
    x = x.at[problem.dirichlet_dofs].set(0.0)
    assert float(jnp.min(problem.gaps(x, 0.0))) < REACH  # some points are in the zone
    K = problem.pattern.to_scipy(problem.full_jacobian(x, 0.0)).toarray()
    dense = np.asarray(jax.jacfwd(lambda y: problem.full_residual(y, 0.0))(x))
    assert np.max(np.abs(K - dense)) / np.max(np.abs(dense)) < 1e-10


def test_bad_adhesion_is_named():
    with pytest.raises(ParameterError, match=r"adhesion\[0\] = -1"):
        StaticProblem.build(half_disc(R, refinement=1), maxwell(185.0, 31.0), obstacles=(Plane(R + 0.1, -1.0),), adhesion=(-1.0,))
    with pytest.raises(ParameterError, match="one work of adhesion per obstacle"):
        StaticProblem.build(half_disc(R, refinement=1), maxwell(185.0, 31.0), obstacles=(Plane(R + 0.1, -1.0),), adhesion=(1.0, 2.0))
    with pytest.raises(ParameterError, match="adhesion_range"):
        StaticProblem.build(half_disc(R, refinement=1), maxwell(185.0, 31.0), obstacles=(Plane(R + 0.1, -1.0),), adhesion=(1.0,),
                            adhesion_range=0.0)


@pytest.mark.slow
def test_an_adhesive_probe_holds_the_cell_back_on_the_retract():
    """The ``adhesion`` extension of the indentation model: with W = 0 it is the base model
    (to 1e-10 of the peak); with W > 0 the probe is pulled in at first contact and held back
    on the retract, where the force turns tensile once the probe is back at the contact
    depth, while the base model's force there is zero (the cell has let go). The
    ``bonded_adhesion`` extension is not pulled in at first contact and is held back too."""
    from fitting import ForceCurve
    from fitting.model import IndentationModel

    t = np.linspace(0.0, 2.0 / 5.1, 11)
    curve = ForceCurve(t, 1.0 - np.abs(5.1 * t - 1.0), np.zeros_like(t))
    base = IndentationModel(refinement=2, max_depth_step=0.05)
    sticky = IndentationModel(refinement=2, max_depth_step=0.05, extensions=("adhesion",))
    f_base = np.asarray(base.simulator(curve, base.defaults())(base.defaults()))
    v0 = {**sticky.defaults(), "adhesion_work": 0.0}
    f_zero = np.asarray(sticky.simulator(curve, v0)(v0))
    assert np.max(np.abs(f_zero - f_base)) < 1e-10 * np.max(f_base)
    v = {**sticky.defaults(), "adhesion_work": 5.0}
    f = np.asarray(sticky.simulator(curve, v)(v))
    assert np.all(np.isfinite(f))
    assert f[0] < 0.0 and abs(f_base[0]) < 1e-9 * np.max(f_base)
    assert f[-1] < -0.01 * np.max(f_base) and abs(f_base[-1]) < 1e-3 * np.max(f_base)
    # bonded_adhesion: no pull at first contact, held back on the retract
    bonded = IndentationModel(refinement=2, max_depth_step=0.05, extensions=("bonded_adhesion",))
    vb = {**bonded.defaults(), "adhesion_work": 5.0}
    fb = np.asarray(bonded.simulator(curve, vb)(vb))
    assert abs(fb[0]) < 1e-9 * np.max(f_base) and fb[-1] < -0.01 * np.max(f_base)
    with pytest.raises(ParameterError, match="two forms of one effect"):
        IndentationModel(extensions=("adhesion", "bonded_adhesion"))
    from fitting.diagnose import diagnose

    with pytest.raises(ParameterError, match="candidates = .*two forms of one effect"):
        diagnose([curve], model=base, candidates=["adhesion", "bonded_adhesion"])


def test_bonds_mask_the_adhesion_and_all_bonds_give_the_hat_box_pull():
    """``adhesion_bonds``: the surface is pulled only where it has bonded. With no bonds the
    sphere inside the cohesive zone feels no pull; with every contact point bonded the pull
    is the reversible one, 2 pi R W phi(g0) to 5e-6 (refinement 4, as above); with half of
    the edges bonded it is between the two."""
    gap = 0.05
    exact = 2.0 * np.pi * R * W * float(forms.adhesion_profile(jnp.asarray(gap), REACH))
    problem = _sphere_under_plane(4, gap, adhesion_bonds=True)
    bonds = problem.initial_history()["bonds"]
    assert bonds.shape == (problem.surface_edges.shape[0], 128, 1) and float(jnp.max(bonds)) == 0.0
    pull = lambda b: -float(problem.contact_forces(problem.zeros(), 0.0, b)[0])  # noqa: E731
    assert pull(bonds) == 0.0
    assert abs(pull(jnp.ones_like(bonds)) / exact - 1.0) < 5e-6
    half = bonds.at[::2].set(1.0)
    assert 0.0 < pull(half) < exact
    with pytest.raises(ParameterError, match="need the history's bonds"):
        problem.contact_forces(problem.zeros(), 0.0)
    with pytest.raises(ParameterError, match=r"adhesion_bonds needs .*contact_points = 0"):
        _sphere_under_plane(1, gap, contact_points=0, adhesion_bonds=True)


def test_bonds_form_where_the_surface_touches_hold_inside_the_reach_and_break_beyond_it():
    """The history update: a contact point bonds when its gap is <= 0, keeps its bond while the
    surface moves away by less than the reach, and loses it beyond the reach."""
    from jaxcell.problems.static import Step

    problem = _sphere_under_plane(2, 0.0, contact_points=8, adhesion_bonds=True)
    h0 = problem.initial_history()
    # push the top pole 0.01 um into the plane: the points near the pole touch
    u = problem.zeros().at[2 * int(jnp.argmax(problem.reference_nodes[:, 1])) + 1].set(0.01)
    pts, _ = jax.vmap(problem._contact_points)(problem.reference_nodes[problem.surface_edges] + problem.split(u)[0][problem.surface_edges],
                                               problem.reference_nodes[problem.surface_edges])
    touching = np.asarray(jax.vmap(jax.vmap(problem.obstacles[0].signed_distance))(pts) <= 0.0)
    h1 = problem.updated_history(u, Step(0.0, 0.0, h0))
    assert touching.any() and not touching.all()
    assert np.array_equal(np.asarray(h1["bonds"][..., 0]) == 1.0, touching)
    h2 = problem.updated_history(-u, Step(0.0, 0.0, h1))  # the pole 0.01 um away from the plane
    assert float(jnp.min(problem.gaps(-u, 0.0))) > 0.0
    assert np.array_equal(np.asarray(h2["bonds"]), np.asarray(h1["bonds"]))
    away = jnp.tile(jnp.array([0.0, -2.0 * REACH]), problem.n_nodes)  # the whole cell moved 2 reaches down
    away = jnp.concatenate([away, jnp.zeros(problem.n_dofs - away.shape[0])])
    assert float(jnp.min(problem.gaps(away, 0.0))) > REACH
    h3 = problem.updated_history(away, Step(0.0, 0.0, h1))
    assert float(jnp.max(h3["bonds"])) == 0.0
    # and the bonds need a time-stepped solve and a boolean switch
    from jaxcell.problems.static import solve_static

    with pytest.raises(ParameterError, match="solve_static has no history"):
        solve_static(problem, [0.0])
    with pytest.raises(ParameterError, match="adhesion_bonds = 'yes'"):
        _sphere_under_plane(1, 0.0, contact_points=8, adhesion_bonds="yes")


def test_bonded_adhesive_tangent_is_the_derivative_of_its_residual():
    """As the reversible tangent test, with a random half of the contact points bonded."""
    from jaxcell.problems.static import Step

    problem = _sphere_under_plane(2, 0.05, contact_points=8, adhesion_bonds=True)
    h = problem.initial_history()
    rng = np.random.default_rng(2)
    h = {**h, "bonds": jnp.asarray((rng.random(h["bonds"].shape) < 0.5).astype(float))}
    args = Step(jnp.asarray(0.0), jnp.asarray(0.0), h)
    x = 0.02 * jnp.asarray(rng.standard_normal(problem.n_dofs))
    x = x.at[problem.dirichlet_dofs].set(0.0)
    K = problem.pattern.to_scipy(problem.full_jacobian(x, args)).toarray()
    dense = np.asarray(jax.jacfwd(lambda y: problem.full_residual(y, args))(x))
    assert np.max(np.abs(K - dense)) / np.max(np.abs(dense)) < 1e-10


def test_a_bonded_probe_is_not_pulled_in_but_is_held_back_on_the_retract():
    """``indentation_problem(..., adhesion_bonds=True)`` on a 1 um flat-punch cycle: at first
    contact the reversible adhesion pulls the probe in and the bonded one does not (nothing
    has touched yet); on the retract both hold it back, so the force at the end is tensile.
    The bonded run reports the probe's force as the substrate's, which equals the probe's own
    in the reversible run (no inertia) up to the sum of the residual's entries that Newton
    leaves, at most sqrt(n) times its tolerance on the residual norm."""
    from jaxcell.problems.indentation import indent, indentation_problem, triangle_program

    t = np.linspace(0.0, 2.0 / 5.1, 11)
    runs, setups = {}, {}
    for bonds in (False, True):
        setups[bonds] = indentation_problem(maxwell(185.0, 31.0, scheme="exponential"), tension=31.0, refinement=2,
                                            contact_points=8, contact_smoothing=0.005, adhesion=5.0, adhesion_bonds=bonds)
        runs[bonds] = indent(setups[bonds], triangle_program(1.0, 5.1), t, max_depth_step=0.05)
    free, bonded = (np.asarray(runs[b].force_pN) for b in (False, True))
    peak = np.max(free)
    assert int(runs[True].result) == 0 and int(runs[False].result) == 0
    problem = setups[False].problem
    newton_bound = np.sqrt(problem.n_dofs) * float(problem.residual_tolerance())
    assert newton_bound < 1e-7 * peak  # the bound is itself tight
    assert np.max(np.abs(free - np.asarray(runs[False].substrate_force_pN))) < newton_bound
    assert free[0] < -0.005 * peak and abs(bonded[0]) < 1e-9 * peak
    assert bonded[-1] < -0.05 * peak and free[-1] < -0.05 * peak
