"""Verification of the static core against closed forms (patch test, uniaxial stretch, flat
punch, Hertz, plates, Laplace pressure), with stated tolerances and measured rates."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from jaxcell import (
    FlatPunch,
    MooneyRivlin,
    NeoHookean,
    Sphere,
    StaticProblem,
    compress_between_plates,
    graded_edges,
    half_disc,
    plate_compression_problem,
    rectangle,
    solve_static,
    tensor_grid,
)


def _block_problem(mesh, material, fixed, **kw):
    return StaticProblem.build(mesh, material, fixed=fixed, surface_tags=("top",), **kw)


@pytest.mark.parametrize("r0", [0.0, 0.5])
def test_patch_test_homogeneous_deformation_is_exact(r0):
    """Prescribing x = diag(l_r, l_z) X on the boundary of a distorted-free block must give the
    same homogeneous field inside, to round-off, with a uniform element pressure (the only
    homogeneous axisymmetric states in equilibrium have equal radial and hoop stretch)."""
    mesh = rectangle(1.0, 1.5, 3, 3, r0=r0, z0=-0.7, r_grading=2.0, z_grading=1.5)
    A = np.diag([1.08, 0.9])
    boundary = np.unique(np.concatenate([mesh.edges_tagged(t).ravel() for t in mesh.tag_names]))
    fixed = [(n, c, ((A - np.eye(2)) @ mesh.nodes[n])[c]) for n in boundary for c in (0, 1)]
    problem = StaticProblem.build(mesh, NeoHookean(G=10.0, nu=0.45), fixed=fixed, symmetry_axis=False, surface_tags=("top",))
    sol = solve_static(problem, jnp.array([0.5, 1.0]))
    u, p = problem.split(sol.x[-1])
    exact = mesh.nodes @ (A - np.eye(2)).T
    assert np.abs(np.asarray(u) - exact).max() < 1e-12
    assert np.ptp(np.asarray(p[:, 0])) < 1e-9 * np.abs(np.asarray(p[:, 0])).max()
    assert np.abs(np.asarray(p[:, 1:])).max() < 1e-9 * np.abs(np.asarray(p[:, 0])).max()


def test_tangent_matches_finite_differences_of_residual():
    mesh = rectangle(1.0, 1.0, 2, 2, z0=-1.0)
    bottom = mesh.nodes_tagged("bottom")
    problem = StaticProblem.build(
        mesh,
        MooneyRivlin(C10=3.0, C01=1.0, nu=0.4),
        tension=2.0,
        obstacles=(Sphere(0.6, 0.6),),
        travel=(-0.2,),
        fixed=[(n, 1, 0.0) for n in bottom],
        surface_tags=("top", "right"),
    )
    x = 0.02 * jax.random.normal(jax.random.PRNGKey(0), (problem.n_dofs,))
    K = problem.pattern.to_scipy(problem.full_jacobian(x, 0.7)).toarray()
    eps = 1e-6
    res = jax.jit(lambda x_, l_: problem.full_residual(x_, l_))
    cols = [(res(x.at[i].add(eps), 0.7) - res(x.at[i].add(-eps), 0.7)) / (2 * eps) for i in range(problem.n_dofs)]
    K_fd = np.stack([np.asarray(c) for c in cols], axis=1)
    assert np.abs(K - K_fd).max() < 1e-7 * np.abs(K).max()
    free = ~np.isin(np.arange(K.shape[0]), np.asarray(problem.dirichlet_dofs))
    K_ff = K[np.ix_(free, free)]
    assert np.abs(K_ff - K_ff.T).max() < 1e-9 * np.abs(K).max()  # energy-based: symmetric


@pytest.mark.parametrize(
    "material, nominal",
    [
        (NeoHookean(G=12.0), lambda l: 12.0 * (l - l**-2)),
        (MooneyRivlin(C10=4.0, C01=1.5), lambda l: 2.0 * (4.0 + 1.5 / l) * (l - l**-2)),
    ],
)
def test_incompressible_uniaxial_stretch_closed_form(material, nominal):
    """A cylinder stretched between frictionless ends: homogeneous uniaxial stress, nominal
    stress against the closed form to round-off, volume exactly preserved."""
    mesh = rectangle(1.0, 2.0, 2, 3)
    top, bottom = mesh.nodes_tagged("top"), mesh.nodes_tagged("bottom")
    stretch = 1.6
    fixed = [(n, 1, 0.0) for n in bottom] + [(n, 1, (stretch - 1.0) * 2.0) for n in top]
    problem = StaticProblem.build(mesh, material, fixed=fixed, surface_tags=("right",))
    sol = solve_static(problem, jnp.linspace(0.25, 1.0, 4))
    x = sol.x[-1]
    reaction = jax.grad(problem.energy)(x, 1.0)[2 * top + 1].sum()
    assert float(reaction) == pytest.approx(nominal(stretch) * np.pi * 1.0**2, rel=1e-10)
    assert float(problem.volume(x)) == pytest.approx(float(problem.volume(problem.zeros())), rel=1e-12)


def _punch_force(h, L=100.0, a=1.0, d=0.01, G=1.0):
    mesh = tensor_grid(graded_edges(L, h, 1.25 * a, 1.3), -graded_edges(L, h, 0.5 * a, 1.3)[::-1], max_aspect_ratio=1e3)
    fixed = [(n, c, 0.0) for n in mesh.nodes_tagged("bottom") for c in (0, 1)]
    problem = _block_problem(mesh, NeoHookean(G=G), fixed, obstacles=(FlatPunch(a, 0.0, 0.0),), travel=(-d,))
    sol = solve_static(problem, jnp.array([1.0]))
    gaps = problem.gaps(sol.x[-1], 1.0)
    return float(problem.contact_forces(sol.x[-1], 1.0)[0]), float(-gaps.min()) / mesh.min_edge_length()


def test_flat_punch_on_half_space_converges_to_8Gad():
    """Rigid frictionless flat punch (a = 1 um, d = 0.01 um) on an incompressible block of
    100 a: F = 8 G a d within 3% on the finest mesh; the edge singularity limits the
    force's convergence to first order, which is asserted."""
    hs = [0.2, 0.1, 0.05]
    out = [_punch_force(h) for h in hs]
    F = np.array([f for f, _ in out])
    exact = 8.0 * 1.0 * 1.0 * 0.01
    err = np.abs(F / exact - 1.0)
    print("flat punch F/8Gad:", F / exact, "errors", err)
    rate = np.log2((F[1] - F[0]) / (F[2] - F[1]))
    print("observed convergence rate of F:", rate)
    assert err[-1] < 0.03
    assert 0.8 < rate < 1.3
    richardson = F[2] + (F[2] - F[1]) / (2.0**rate - 1.0)
    assert abs(richardson / exact - 1.0) < 0.015
    assert max(p for _, p in out) < 0.01  # penetration below 1% of the smallest spacing


def test_hertz_sphere_on_half_space():
    """Rigid sphere (R = 1 um) pressed 0.01 um into an incompressible block: Hertz
    F = 16/3 G sqrt(R) d^1.5 within 3%, exact Sneddon within 1%, on meshes with 2.5 to 10
    Q9 nodes across the contact radius c. With node-to-surface contact the force does not
    converge monotonically (the contact edge crosses nodes as h changes: at h/c = 1.6, 0.8 the
    error is +7% and -4%); from h/c = 0.4 on it is mesh-converged: the three meshes agree to
    0.2%, and the remaining 0.2% below Sneddon is the finite 20 um block."""
    G, Rs, d = 1.0, 1.0, 0.01
    c = np.sqrt(Rs * d)
    forces = []
    for h in [0.4, 0.2, 0.1]:
        mesh = tensor_grid(graded_edges(20.0, h * c, 1.5 * c, 1.3), -graded_edges(20.0, h * c, 0.75 * c, 1.3)[::-1], max_aspect_ratio=1e3)
        fixed = [(n, k, 0.0) for n in mesh.nodes_tagged("bottom") for k in (0, 1)]
        problem = _block_problem(mesh, NeoHookean(G=G), fixed, obstacles=(Sphere(Rs, Rs),), travel=(-d,))
        sol = solve_static(problem, jnp.array([0.5, 1.0]))
        forces.append(float(problem.contact_forces(sol.x[-1], 1.0)[0]))
        assert float(-problem.gaps(sol.x[-1], 1.0).min()) < 0.01 * mesh.min_edge_length()
    F = np.array(forces)
    hertz = 16.0 / 3.0 * G * np.sqrt(Rs) * d**1.5
    cc = brentq(lambda c: c / 2 * np.log((Rs + c) / (Rs - c)) - d, 1e-9, 0.999 * Rs)
    sneddon = 4.0 * G * ((Rs**2 + cc**2) / 2 * np.log((Rs + cc) / (Rs - cc)) - cc * Rs)
    print("Hertz ratio", F / hertz, "Sneddon ratio", F / sneddon)
    assert abs(F[-1] / hertz - 1.0) < 0.03
    assert abs(F[-1] / sneddon - 1.0) < 0.01
    assert np.ptp(F / sneddon) < 0.002


def test_sphere_between_plates_hertz_volume_and_penetration():
    """Incompressible neo-Hookean sphere between plates: two-contact Hertz within 3% at small
    approach (D/2R <= 0.006), the large-strain departure reported at 20-30%, volume preserved
    within 0.5% at 30% compression, penetration below 1% of the smallest node spacing."""
    R = 4.0
    problem = plate_compression_problem(R, NeoHookean(G=100.0), max_approach=0.6 * R * 2, refinement=5)
    loads = jnp.array([0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.667, 0.833, 1.0]) * 0.5
    res = compress_between_plates(problem, loads)
    ratio = np.asarray(res.force_pN / res.hertz_pN)
    strain = np.asarray(res.approach_um) / (2 * R)
    for s, r in zip(strain, ratio):
        print(f"D/2R = {s:.4f}: F / F_Hertz = {r:.4f}")
    small = strain <= 0.006
    assert np.all(np.abs(ratio[small] - 1.0) < 0.03)
    assert np.all(np.abs(np.asarray(res.volume_change)) < 0.005)
    mesh = half_disc(R, refinement=5, pole_grading=8.0, surface_grading=2.0)
    assert float(res.max_penetration_um.max()) < 0.01 * mesh.min_edge_length()
    # Large strain: the neo-Hookean sphere is stiffer than small-strain Hertz at 20-30%.
    assert np.all(ratio[strain >= 0.2] > 1.1)


def test_cortical_tension_gives_laplace_pressure_and_keeps_sphere():
    """A liquid-like cell (G << gamma / R) with tension only: internal pressure 2 gamma / R
    within 1%, surface radius uniform to 1e-4 R."""
    R, gamma = 4.0, 31.0
    mesh = half_disc(R, refinement=3)
    centre = int(np.argmin(np.linalg.norm(mesh.nodes, axis=1)))
    problem = StaticProblem.build(mesh, NeoHookean(G=1e-3 * gamma / R), tension=gamma, fixed=[(centre, 1, 0.0)])
    sol = solve_static(problem, jnp.array([1.0]))
    u, p = problem.split(sol.x[-1])
    pressure = -np.asarray(p[:, 0])
    assert np.mean(pressure) == pytest.approx(2 * gamma / R, rel=0.01)
    assert np.ptp(pressure) < 0.01 * 2 * gamma / R
    surf = mesh.nodes_tagged("surface")
    radii = np.linalg.norm(mesh.nodes[surf] + np.asarray(u)[surf], axis=1)
    assert np.ptp(radii) < 1e-4 * R
