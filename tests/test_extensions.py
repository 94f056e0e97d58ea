"""The model extensions that the diagnosis tries (fitting.diagnose), each against a closed form
or an exact identity: cortical tension rising with area dilation, a two-region cell (nucleus),
a strain-stiffening (Gent) spring, probe compliance; and the fits compiled once over a
superset of parameters (CompiledResiduals)."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcell import ParameterError, StaticProblem, half_disc
from jaxcell.fem import forms
from jaxcell.materials import NeoHookean, maxwell, prony
from jaxcell.materials.homogeneous import uniaxial_F
from jaxcell.problems.indentation import indent, indentation_problem, nucleus_fraction, triangle_program, with_nucleus
from jaxcell.problems.transient import StepController

R0 = 4.0


@pytest.fixture(scope="module")
def cell_mesh():
    return half_disc(R0, refinement=2)


# -- cortical tension that rises with the surface dilation -----------------------------------
def test_area_dilation_energy_under_uniform_dilation_matches_the_closed_form(cell_mesh):
    """x = lambda X dilates every surface element by lambda^2: the surface energy is
    gamma_0 lambda^2 A_0 + K_A/2 A_0 (lambda^2 - 1)^2, and its lambda-derivative is
    2 lambda A_0 gamma with gamma = gamma_0 + K_A (lambda^2 - 1) (relative 1e-12)."""
    gamma0, K = 31.0, 250.0
    problem = StaticProblem.build(cell_mesh, NeoHookean(G=100.0), tension=gamma0, area_modulus=K)
    X = problem.reference_nodes
    A0 = float(jnp.sum(jax.vmap(forms.edge_area)(X[problem.surface_edges])))
    assert A0 == pytest.approx(4.0 * np.pi * R0**2, rel=1e-3)  # the mesh's sphere

    def surface_energy(lam):
        x = lam * X
        return jnp.sum(jax.vmap(problem._edge_energy, in_axes=(0, 0, None))(x[problem.surface_edges], X[problem.surface_edges], 0.0))

    for lam in (0.9, 1.0, 1.07, 1.3):
        expected = gamma0 * lam**2 * A0 + 0.5 * K * A0 * (lam**2 - 1.0) ** 2
        assert float(surface_energy(lam)) == pytest.approx(expected, rel=1e-12)
        tension = gamma0 + K * (lam**2 - 1.0)
        assert float(jax.grad(surface_energy)(lam)) == pytest.approx(2.0 * lam * A0 * tension, rel=1e-12)


def test_area_modulus_is_validated(cell_mesh):
    with pytest.raises(ParameterError, match=r"area_modulus = -1.*pN/um"):
        StaticProblem.build(cell_mesh, NeoHookean(G=100.0), area_modulus=-1.0)


# -- a two-region cell -------------------------------------------------------------------------
def test_nucleus_volume_fraction_integrates_to_the_sphere_volume():
    """sum_e f_e V_e = 4/3 pi (0.6 R)^3 within 1%; halving the sub-grid spacing does not
    change it by more than that (the staircase of partially covered elements converges)."""
    setup = indentation_problem(maxwell(185.0, 31.0), cell_radius=R0, refinement=3)
    X = setup.problem.reference_nodes
    V = np.asarray(jax.vmap(lambda X_e: jnp.sum(forms.reference_volumes(X_e)))(X[setup.problem.elements]))
    exact = 4.0 / 3.0 * np.pi * (0.6 * R0) ** 3
    coarse = float(np.sum(nucleus_fraction(setup, 0.6, samples=12) * V))
    fine = float(np.sum(nucleus_fraction(setup, 0.6, samples=24) * V))
    assert coarse == pytest.approx(exact, rel=0.01)
    assert fine == pytest.approx(exact, rel=0.01)
    assert abs(fine - coarse) < 0.01 * exact
    with pytest.raises(ParameterError, match="radius_fraction"):
        nucleus_fraction(setup, 1.5)


def test_region_scale_tangent_is_the_derivative_of_its_residual(cell_mesh):
    """Element energies scaled per element: the assembled tangent equals the forward-mode
    derivative of the residual (relative 1e-10) at a deformed state."""
    problem = StaticProblem.build(cell_mesh, NeoHookean(G=100.0), tension=20.0)
    scale = 1.0 + 4.0 * np.random.default_rng(0).random(problem.elements.shape[0])
    problem = problem.with_region_scale(scale)
    x = 0.05 * jnp.asarray(np.random.default_rng(1).standard_normal(problem.n_dofs))
    x = x.at[problem.dirichlet_dofs].set(0.0)
    K = problem.pattern.to_scipy(problem.full_jacobian(x, 0.0)).toarray()
    dense = np.asarray(jax.jacfwd(lambda y: problem.full_residual(y, 0.0))(x))
    err = np.max(np.abs(K - dense)) / np.max(np.abs(dense))
    assert err < 1e-10


def test_a_nucleus_filling_the_cell_equals_the_scaled_material():
    """Scaling every element's energy by s is the material (s G, s mu) on the same mesh and
    penalty: forces equal to 1e-8 relative; a real nucleus (0.6 R, 3x) stiffens the cell, more
    at 1 um than at 0.25 um (the deeper probe feels more of the nucleus)."""
    mat = maxwell(185.0, 31.0, scheme="exponential")
    base = indentation_problem(mat, tension=31.0, cell_radius=R0, refinement=2)
    program = triangle_program(depth=1.0, speed=5.1)
    times = jnp.linspace(0.0, 2.0 / 5.1, 9)
    kw = dict(controller=StepController(adaptive=False), dt0=1.0, max_steps=200, max_depth_step=0.05)
    s = 2.5
    whole = with_nucleus(base, s, fraction=np.ones(base.problem.elements.shape[0]))
    scaled = eqx.tree_at(lambda p: p.problem.material, base, maxwell(s * 185.0, s * 31.0, scheme="exponential"))
    f_whole = np.asarray(indent(whole, program, times, **kw).force_pN)
    f_scaled = np.asarray(indent(scaled, program, times, **kw).force_pN)
    assert np.max(np.abs(f_whole - f_scaled)) < 1e-8 * np.max(np.abs(f_scaled))
    f_base = np.asarray(indent(base, program, times, **kw).force_pN)
    f_nucleus = np.asarray(indent(with_nucleus(base, 3.0), program, times, **kw).force_pN)
    gain = f_nucleus[1:5] / f_base[1:5]  # depths 0.25, 0.5, 0.75, 1 um
    assert np.all(gain > 1.0) and gain[3] > gain[0] + 0.05


# -- strain stiffening --------------------------------------------------------------------------
@pytest.mark.parametrize("b", [0.0, 0.5, 2.0])
def test_gent_spring_uniaxial_stress_matches_the_closed_form(b):
    """Incompressible uniaxial stretch of a Gent spring (1/J_m = b): the Cauchy stress
    difference is G (lambda^2 - 1/lambda) / (1 - b (I1 - 3)), I1 = lambda^2 + 2/lambda
    (relative 1e-10); b = 0 is neo-Hookean."""
    G = 40.0
    mat = prony(G, [1e-12], [1.0], stiffening=b)  # a negligible Maxwell branch
    hist = mat.initial_history()
    for lam in (0.8, 1.2, 1.4):  # b (I1 - 3) < 1: below locking
        F = uniaxial_F(lam)
        tau = np.asarray(mat.kirchhoff_stress(F, hist, 0.0))
        i1 = lam**2 + 2.0 / lam
        expected = G * (lam**2 - 1.0 / lam) / (1.0 - b * (i1 - 3.0))
        assert tau[1, 1] - tau[0, 0] == pytest.approx(expected, rel=1e-10)  # z is the stretched axis


def test_stiffening_is_validated():
    with pytest.raises(ParameterError, match="stiffening"):
        prony(10.0, [10.0], [1.0], stiffening=-0.1)


# -- probe compliance -------------------------------------------------------------------------
def test_probe_compliance_indents_by_the_programmed_depth_minus_the_deflection_under_its_own_force():
    """With compliance c (um/pN) the cell is indented by the programmed depth less c x the force
    it carries, solved within each step. Independent check: the rigid probe run on the depths the
    compliant run reached (outputs at every step, so both runs take the same steps) gives the
    same forces to 1e-6 of the peak, the give is c x the force to 1e-7 of the peak (Newton's tolerance),
    and the fitting model's simulator passes the same check (its force is its own, whatever
    the measured one)."""
    import jax.numpy as jnp

    from fitting import ForceCurve
    from fitting.model import IndentationModel, material
    from jaxcell.problems.indentation import flat_punch, indent, indentation_problem
    from jaxcell.problems.transient import LoadProgram, StepController

    t = np.linspace(0.0, 2.0 / 5.1, 41)  # every 0.0098 s, the step cap of 0.05 um at 5.1 um/s
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    c = 4e-4
    setup = indentation_problem(material("maxwell", {"G": 185.0, "mu": 31.0}), tension=31.0, probe=flat_punch(), refinement=1)
    run = dict(controller=StepController(adaptive=False), dt0=1.0, max_depth_step=0.05, adjoint="forward")
    given = indent(setup, LoadProgram(jnp.asarray(t), jnp.asarray(depth)), t, probe_compliance=c, **run)
    force = np.asarray(given.force_pN)
    assert np.max(np.abs(np.asarray(given.programmed_depth_um - given.depth_um) / c - force)) < 1e-7 * np.max(force)
    assert np.max(force) > 400.0 and np.max(np.asarray(given.programmed_depth_um - given.depth_um)) > 0.15
    rigid = indent(setup, LoadProgram(jnp.asarray(t), given.depth_um), t, **run)
    assert int(rigid.accepted_steps) == int(given.accepted_steps) == t.size - 1
    assert np.max(np.abs(np.asarray(rigid.force_pN) - force)) < 1e-6 * np.max(force)
    # the fitting model's simulator (its own defaults), checked the same way
    model = IndentationModel(refinement=1, max_depth_step=0.05, adjoint="forward", compliant_probe=True)
    v = model.defaults()
    measured = 30.0 * np.random.default_rng(3).standard_normal(t.size)
    fitted = np.asarray(model.simulator(ForceCurve(t, depth, measured), v)({**v, "probe_compliance": c}))
    rigid_model = dataclasses.replace(model, compliant_probe=False)
    v = rigid_model.defaults()
    shifted = np.asarray(rigid_model.simulator(ForceCurve(t, depth - c * fitted, measured), v)(v))
    assert np.max(np.abs(shifted - fitted)) < 1e-6 * np.max(fitted)


@pytest.mark.slow
def test_probe_compliance_derivatives_follow_the_coupled_root():
    """d(loss)/d(G, mu, c) at c = 2e-4 um/pN, through the compliant steps (each one Newton
    correction from the coupled root, so the implicit-function-theorem derivative), by forward
    mode and by reverse mode (checkpointed), against central differences (1e-3 of G and mu,
    1e-7 um/pN of c): relative 1e-5. The two modes agree to 1e-8. At c = 0 (where a
    diagnosis starts its compliance screen) the forward derivative in c matches a one-sided
    second-order difference (steps 2e-7 and 4e-7 um/pN) to 1e-5 too: it is not the rigid
    step's 0. A model without ``compliant_probe`` has no compliance parameter."""
    import jax
    import jax.numpy as jnp

    from fitting import ForceCurve
    from fitting.model import IndentationModel

    t = np.linspace(0.0, 2.0 / 5.1, 9)
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    measured = 300.0 * np.sin(np.pi * t / t[-1])
    curve = ForceCurve(t, depth, measured)

    def forces_of(adjoint):
        model = IndentationModel(refinement=1, max_depth_step=0.05, adjoint=adjoint, compliant_probe=True)
        v, simulate = model.defaults(), model.simulator(curve, model.defaults())
        return lambda p: simulate({**v, "G": p[0], "mu": p[1], "probe_compliance": p[2]})

    forces = jax.jit(forces_of("forward"))
    jacobian = jax.jit(jax.jacfwd(forces))
    loss = lambda p: float(np.sum((np.asarray(forces(p)) - measured) ** 2))  # noqa: E731
    p = jnp.array([185.0, 31.0, 2e-4])
    forward = 2.0 * (np.asarray(forces(p)) - measured) @ np.asarray(jacobian(p))
    reverse_loss = forces_of("reverse")
    reverse = np.asarray(jax.jit(jax.grad(lambda p: jnp.sum((reverse_loss(p) - measured) ** 2)))(p))
    fd = []
    for i, h in enumerate((0.185, 0.031, 1e-7)):
        e = np.zeros(3)
        e[i] = h
        fd.append((loss(p + e) - loss(p - e)) / (2.0 * h))
    assert np.max(np.abs(forward / np.array(fd) - 1.0)) < 1e-5
    assert np.max(np.abs(reverse / forward - 1.0)) < 1e-8
    # at c = 0 (c >= 0 only), each force's derivative in c: 2 D(h) - D(2h), D the forward difference
    p0 = jnp.array([185.0, 31.0, 0.0])
    d_forward = np.asarray(jacobian(p0))[:, 2]
    f0, f1, f2 = (np.asarray(forces(p0.at[2].set(c))) for c in (0.0, 2e-7, 4e-7))
    d_fd = (4.0 * (f1 - f0) - (f2 - f0)) / 4e-7
    assert np.max(np.abs(d_forward - d_fd)) < 1e-5 * np.max(np.abs(d_fd)) and np.max(np.abs(d_fd)) > 1e5
    with pytest.raises(ParameterError, match="compliant_probe"):
        IndentationModel(refinement=1).simulator(ForceCurve(t, depth, measured), {"probe_compliance": 1e-4})


def test_a_very_soft_probe_still_has_a_root_in_every_step():
    """With c x the cell's instantaneous stiffness far above 1 (c = 0.05 um/pN) the give is most
    of the programmed depth, yet each step's scalar equation d = program - c f(d) keeps its
    unique root (f grows with d): a finite curve with the give c x f (to 1e-7 of the peak force,
    Newton's tolerance) and a cell depth that stays non-negative. A negative compliance is refused, naming itself."""
    import jax.numpy as jnp

    from fitting.model import material
    from jaxcell import ParameterError
    from jaxcell.problems.indentation import flat_punch, indent, indentation_problem
    from jaxcell.problems.transient import LoadProgram, StepController

    t = np.linspace(0.0, 2.0 / 5.1, 9)
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    setup = indentation_problem(material("maxwell", {"G": 185.0, "mu": 31.0}), tension=31.0, probe=flat_punch(), refinement=1)
    run = dict(controller=StepController(adaptive=False), dt0=1.0, max_depth_step=0.05, adjoint="forward")
    program = LoadProgram(jnp.asarray(t), jnp.asarray(depth))
    soft = indent(setup, program, t, probe_compliance=0.05, **run)
    force, give = np.asarray(soft.force_pN), np.asarray(soft.programmed_depth_um - soft.depth_um)
    assert int(soft.result) == 0 and np.all(np.isfinite(force))
    assert np.max(np.abs(give / 0.05 - force)) < 1e-7 * np.max(force)
    assert np.max(give) > 0.5 and np.min(np.asarray(soft.depth_um)) >= -1e-12
    with pytest.raises(ParameterError, match="probe_compliance"):
        indent(setup, program, t, probe_compliance=-1e-4, **run)


# -- fits compiled once over a superset of parameters -----------------------------------------
def test_compiled_residuals_fit_like_plain_residuals_and_compile_once():
    """A fit of a damped sine through CompiledResiduals gives the plain fit's values (1e-8)
    for different free sets, bounds and ties, while the residual function is traced once for
    the values and once per number of free parameters for the Jacobian."""
    from fitting import CompiledResiduals, fit_least_squares

    t = jnp.linspace(0.0, 3.0, 40)
    data = 2.0 * jnp.exp(-0.7 * t) * jnp.sin(3.0 * t) + 0.01 * jnp.asarray(np.random.default_rng(0).standard_normal(40))
    traces = []

    def residuals(v):
        traces.append(1)
        return v["a"] * jnp.exp(-v["k"] * t) * jnp.sin(v["w"] * t) + v["b"] - data

    start = {"a": 1.5, "k": 1.0, "w": 2.8, "b": 0.0}
    compiled = CompiledResiduals(residuals, start)
    cases = [
        dict(free=("a", "k")),
        dict(free=("a", "w")),
        dict(free=("a", "k", "w", "b"), bounds={"b": (None, None)}),
        dict(free=("a", "w"), tied={"k": lambda v: 0.25 * v["w"]}),
    ]
    for case in cases:
        plain = fit_least_squares(residuals, start, **case)
        fast = fit_least_squares(compiled, start, **case)
        for name in case["free"]:
            assert fast.values[name] == pytest.approx(plain.values[name], rel=1e-8)
            assert fast.stderr[name] == pytest.approx(plain.stderr[name], rel=1e-6)
    traces.clear()
    for case in cases:
        fit_least_squares(compiled, {**start, "a": 1.4}, **case)
    assert len(traces) == 0  # everything compiled already
    with pytest.raises(ParameterError, match="unknown parameter"):
        compiled({"q": 1.0})


def test_the_superset_model_with_every_effect_absent_is_the_base_model():
    """The diagnosis fits everything on one superset model (every extension present, held at
    its absent value: no spring, no stiffening, nucleus ratio 1, K_A = 0, a second mode of
    1e-9 G, instrument effects 0; adhesion is tried only on request): its forces equal the base model's to 1e-8 of the peak."""
    from fitting import ForceCurve
    from fitting.diagnose import _absent, superset_model
    from fitting.model import IndentationModel

    t = np.linspace(0.0, 2.0 / 5.1, 9)
    curve = ForceCurve(t, 1.0 - np.abs(5.1 * t - 1.0), np.zeros_like(t))
    base = IndentationModel(refinement=2, max_depth_step=0.05)
    superset = superset_model(base)
    assert set(superset.extensions) == {"long_term_modulus", "second_mode", "strain_stiffening", "nucleus", "area_dilation"}
    assert superset.compliant_probe and not superset_model(base, ["long_term_modulus"]).compliant_probe
    assert superset_model(base, ["long_term_modulus"], compliant_probe=True).compliant_probe
    v = _absent(superset.defaults())
    f_base = np.asarray(base.simulator(curve, base.defaults())(base.defaults()))
    f_super = np.asarray(superset.simulator(curve, v)(v))
    assert np.max(np.abs(f_super - f_base)) < 1e-8 * np.max(f_base)
    layer = superset_model(IndentationModel(layer_thickness=20.0))
    assert "nucleus" not in layer.extensions
    with pytest.raises(ParameterError, match="nucleus"):
        IndentationModel(layer_thickness=20.0, extensions=("nucleus",))


def test_mesh_correction_is_the_finer_minus_the_fit_mesh_forces():
    """The diagnosis's defect correction (``FinerMesh``) reads the fit mesh's forces off the
    compiled superset residuals (scaled by the noise): with the extension absent it equals
    (finer - fit mesh) / scale from two plain base-model simulations, and with it present
    (G_inf 20 Pa) the same from the extended model's, each to 1e-8 of the peak; the two
    corrections differ (so a candidate's own correction is not the base model's)."""
    from fitting import CompiledResiduals, ForceCurve, joint_residuals
    from fitting.diagnose import FinerMesh, _absent, superset_model
    from fitting.model import IndentationModel

    t = np.linspace(0.0, 2.0 / 5.1, 9)
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    base = IndentationModel(refinement=1, max_depth_step=0.1)
    v0 = base.defaults()
    measured = np.asarray(base.simulator(ForceCurve(t, depth, np.zeros_like(t)), v0)(v0)) * 1.1
    curve = ForceCurve(t, depth, measured)
    superset = superset_model(base, ["long_term_modulus"])
    values = _absent(superset.defaults())
    scale = 2.0
    residual = CompiledResiduals(joint_residuals(superset.residuals(curve, values), scales=[scale]), values)
    finer = FinerMesh(superset, [curve], [scale], residual)
    got = finer.correction(values)
    coarse = np.asarray(base.simulator(curve, v0)(v0))
    fine_model = base.refined(curve)
    fine = np.asarray(fine_model.simulator(curve, v0)(v0))
    assert fine_model.refinement == 2
    assert np.max(np.abs(fine - coarse)) > 1e-3 * np.max(coarse)  # a real correction
    assert np.max(np.abs(got - (fine - coarse) / scale)) < 1e-8 * np.max(coarse)
    np.testing.assert_allclose(finer.residuals(values), (fine - measured) / scale, rtol=0, atol=1e-8 * np.max(coarse))

    spring = IndentationModel(refinement=1, max_depth_step=0.1, extensions=("long_term_modulus",))
    built = {**spring.defaults(), "G_inf": 0.0}  # the values a simulator is built at set its penalty stiffness: the superset's
    v1 = {**built, "G_inf": 20.0}
    got1 = finer.correction({**values, "G_inf": 20.0})
    want1 = (np.asarray(spring.refined(curve).simulator(curve, built)(v1)) - np.asarray(spring.simulator(curve, built)(v1))) / scale
    assert np.max(np.abs(got1 - want1)) < 1e-8 * np.max(coarse)
    assert np.max(np.abs(got1 - got)) > 1e-3 * np.max(np.abs(got))


def test_tied_candidates_are_reported_as_rivals():
    """Of the candidates that improve the cross-validation, those within ``tie_bic`` of the
    chosen one are its rivals (closest first); one that fails the cross-validation, or ends
    further away, or was only screened, is not."""
    from fitting.diagnose import Candidate, choose, rivals

    cands = [Candidate("a", None, -30.0, 1.0), Candidate("b", None, -28.9, 1.0), Candidate("c", None, -29.5, 1.0),
             Candidate("d", None, -29.9, 9.0), Candidate("e", None, -27.0, 1.0), Candidate("f", None, -29.95, 1.0, fully_fitted=False)]
    best = choose(cands, 0.0, 2.0)
    assert best.name == "a"
    tied = rivals(cands, best, 2.0, tie_bic=2.0)
    assert [c.name for c in tied] == ["c", "b"]
    assert tied[1].bic - best.bic == pytest.approx(1.1)
    assert rivals(cands, best, 2.0, tie_bic=0.1) == ()


class _LinearMeshes:
    """A coarse mesh whose response to x is a third of the finer mesh's: coarse residual
    x a - d, finer 3 x a - d, so the finer mesh's least-squares optimum is x* = (a.d)/(3 a.a)."""

    def __init__(self):
        from fitting.fit import CompiledResiduals

        self.a = jnp.linspace(0.5, 2.0, 12)
        self.d = 3.0 * self.a + 0.05 * jnp.sin(7.0 * self.a)  # x* close to 1, the cost at x* not zero
        self.coarse = CompiledResiduals(lambda v: v["x"] * self.a - self.d, {"x": 0.0}, offset=np.zeros(12))
        self.x_star = float(self.a @ self.d / (3.0 * self.a @ self.a))

    def residuals(self, values):
        return np.asarray(3.0 * values["x"] * self.a - self.d)

    def correction(self, values, finer=None, coarse=None):
        finer = self.residuals(values) if finer is None else finer
        return finer - np.asarray(self.coarse(values) if coarse is None else coarse)

    def cost(self, x):
        r = self.residuals({"x": x})
        return float(r @ r)


def _linear_settle(meshes, incumbent_x, legs):
    from fitting.diagnose import _settle, rescored
    from fitting.fit import fit_least_squares

    def fit(free, start, steps, residual):
        return fit_least_squares(residual, start, tuple(free), bounds={"x": (None, None)}, throw=False, max_steps=steps)

    corr = meshes.correction({"x": incumbent_x})
    start_residual = meshes.coarse.with_offset(-corr)
    scored = rescored(fit(["x"], {"x": incumbent_x}, 0, start_residual), meshes.residuals({"x": incumbent_x}))
    incumbent = (scored, start_residual)
    first = fit(["x"], {"x": incumbent_x}, 40, start_residual)
    out = _settle(first, fit=fit, finer=meshes, uncorrected=meshes.coarse, free=["x"], steps=40, residual=start_residual,
                  reference_rmse=1e-3, done=lambda r: np.isfinite(r.cost), incumbent=incumbent, legs=legs, linear=("x",))
    return first, incumbent, out


def test_settling_on_the_finer_mesh_never_scores_worse_than_its_start_and_approaches_its_optimum():
    """Where the coarse mesh responds three times too weakly, the defect-corrected coarse
    optimum overshoots (from x 0 to about 3, where the finer mesh's cost is four times the
    start's), and retaking the correction there alone would diverge (to about -3). ``_settle``
    line-searches back towards the best point the finer mesh has scored, so its cost never
    rises, and after three retakes x is within 10% of the finer mesh's optimum x* (closed form);
    with the start at x*, the start is kept (the same object)."""
    meshes = _LinearMeshes()
    first, incumbent, (res, residual) = _linear_settle(meshes, 0.0, legs=3)
    assert meshes.cost(first.values["x"]) > 3.0 * incumbent[0].cost  # the unguarded fit overshoots
    assert res.cost < 0.1 * incumbent[0].cost
    assert res.cost == pytest.approx(meshes.cost(res.values["x"]), rel=1e-12)  # scored by the finer mesh
    assert abs(res.values["x"] - meshes.x_star) < 0.1 * meshes.x_star
    np.testing.assert_allclose(np.asarray(residual({"x": res.values["x"]})), meshes.residuals(res.values), atol=1e-12)
    _, incumbent, (kept, _) = _linear_settle(meshes, meshes.x_star, legs=3)
    assert kept is incumbent[0]


@pytest.mark.slow
def test_a_diagnosis_with_the_mesh_correction_runs_end_to_end():
    """The default diagnosis path (mesh correction on, per candidate) on a tiny same-mesh
    problem with one candidate: it runs, reports a correction, keeps the base model for noisy
    data without an effect, and its fits are scored by the finer mesh: the reported residuals
    are the refinement-2 model's at the fitted values, to 1e-9 of the peak."""
    from fitting import ForceCurve
    from fitting.diagnose import diagnose
    from fitting.model import IndentationModel

    t = np.linspace(0.0, 2.0 / 5.1, 9)
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    model = IndentationModel(refinement=1, max_depth_step=0.1)
    v = {**model.defaults(), "G": 185.0, "mu": 31.0}
    force = np.asarray(model.simulator(ForceCurve(t, depth, np.zeros_like(t)), v)(v))
    rng = np.random.default_rng(1)
    curve = ForceCurve(t, depth, force + 0.01 * force.max() * rng.standard_normal(t.size))
    d = diagnose(curve, model=model, values={"G": 150.0, "mu": 40.0}, candidates=["force_baseline"], screen_steps=2, full_fits=1)
    assert d.mesh_correction is not None and np.all(np.isfinite(d.mesh_correction))
    assert np.max(np.abs(d.mesh_correction)) > 0.0
    assert d.added == ()
    assert d.to_json()["after"]["rmse_pN"] > 0.0
    built = {**model.defaults(), "G": 150.0, "mu": 40.0}  # where the diagnosis builds its simulators (penalty stiffness)
    for fitted in (d.before, d.after):
        fine = np.asarray(model.refined(curve).simulator(curve, built)(fitted.values)) - curve.force_pN
        np.testing.assert_allclose(fitted.residuals, fine, rtol=0, atol=1e-9 * force.max())
        assert fitted.rmse == pytest.approx(float(np.sqrt(np.mean(fine ** 2))), rel=1e-9)


@pytest.mark.slow
def test_a_screen_never_scores_worse_than_the_current_fit():
    """A screen starts at the extension's start value (here G_inf 0.1 G), which for data with no
    spring fits worse than the current model. With no steps taken (``screen_steps=0``) the
    screen would end there (its cost is checked to be over twice the current one). Its
    incumbent is the current fit with the candidate as nearly absent as its bounds allow (G_inf
    1e-6 of the way into (1e-3 G, 1e3 G), so about 2e-3 G), and the finer mesh's score is
    line-searched back towards it: the screen ends no worse than that point (cost within 1e-9,
    finer mesh in this test), whose BIC is at most k log n (k = 1) plus its own small cost
    change above the current model's."""
    from fitting import ForceCurve
    from fitting.diagnose import CANDIDATES, _absent, bic, diagnose, superset_model
    from fitting.model import IndentationModel, extension_start

    t = np.linspace(0.0, 2.0 / 5.1, 9)
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    model = IndentationModel(refinement=1, max_depth_step=0.1)
    v = {**model.defaults(), "G": 185.0, "mu": 31.0}
    force = np.asarray(model.simulator(ForceCurve(t, depth, np.zeros_like(t)), v)(v))
    curve = ForceCurve(t, depth, force + 0.01 * force.max() * np.random.default_rng(1).standard_normal(t.size))
    d = diagnose(curve, model=model, values={"G": 150.0, "mu": 40.0}, candidates=["long_term_modulus"], screen_steps=0, full_fits=0)
    (screen,) = d.rounds[0][1]
    assert not screen.fully_fitted and np.isfinite(screen.bic)
    superset = superset_model(model, ["long_term_modulus"])
    finer = superset.refined(curve).simulator(curve, {**_absent(superset.defaults()), "G": 150.0, "mu": 40.0})

    def cost(values):
        r = np.asarray(finer(values)) - curve.force_pN
        return float(r @ r)

    G = d.before.values["G"]
    incumbent = cost({**d.before.values, "G_inf": 1e-3 * G + 1e-6 * (1e3 - 1e-3) * G})
    at_start = cost({**d.before.values, **extension_start(CANDIDATES["long_term_modulus"][0], d.before.values)})
    print(f"current {d.before.cost:.6g}, incumbent {incumbent:.6g}, screen {screen.fit.cost:.6g}, start {at_start:.6g}")
    assert at_start > 2.0 * d.before.cost
    assert screen.fit.cost <= incumbent * (1.0 + 1e-9)
    assert screen.bic - bic(d.before) <= np.log(t.size) + t.size * np.log(incumbent / d.before.cost) + 1e-9


@pytest.mark.slow
def test_cli_diagnose_finds_a_hidden_baseline_and_prints_one_json_object(tmp_path, capsys):
    """``jaxcell diagnose FILE --json --report DIR --checkpoint FILE`` on a CSV with a hidden baseline drift
    (150 pN/s: 59 pN, 7% of the peak, by the end of the 0.39 s cycle) simulated on the fit's
    own mesh (refinement 1) with 1% noise, told nothing but the candidates to try: one JSON
    object with before, after, added and candidates; the drift is added, not the probe drag,
    and the RMSE falls by more than half; the report folder holds the JSON, the residuals CSV
    and the plot, and the checkpoint its base fit. A bad file exits 2 with one line."""
    import json
    import os
    import time

    from fitting import ForceCurve, write_csv
    from fitting.model import IndentationModel
    from jaxcell.cli import main

    t = np.linspace(0.0, 2.0 / 5.1, 9)
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    model = IndentationModel(refinement=1, max_depth_step=0.1)
    v = {**model.defaults(), "G": 185.0, "mu": 31.0, "force_drift": 150.0}
    force = np.asarray(model.simulator(ForceCurve(t, depth, np.zeros_like(t)), v)(v))
    noisy = force + 0.01 * force.max() * np.random.default_rng(3).standard_normal(t.size)
    path = tmp_path / "hidden.csv"
    write_csv(ForceCurve(t, depth, noisy, {"probe": "flat", "cell_radius_um": 4.0}), path)
    report = tmp_path / "report"
    t0 = time.perf_counter()
    code = main(["diagnose", str(path), "--refinement", "1", "--max-depth-step", "0.1", "--start", "G=150,mu=40",
                 "--candidates", "baseline_drift,probe_drag", "--no-mesh-correction", "--json", "--report", str(report),
                 "--checkpoint", str(tmp_path / "ckpt.json")])
    out = json.loads(capsys.readouterr().out)
    with capsys.disabled():
        print(out["added"], out["before"]["rmse_pN"], out["after"]["rmse_pN"], [(c["name"], c["delta_bic"]) for c in out["candidates"]],
              f"{time.perf_counter() - t0:.0f} s")
    assert code == 0
    assert {"before", "after", "added", "candidates"} <= set(out)
    assert out["added"][:1] == ["baseline_drift"]
    assert out["after"]["rmse_pN"] < 0.5 * out["before"]["rmse_pN"]
    assert {c["name"] for c in out["candidates"]} == {"baseline_drift", "probe_drag"}
    assert sorted(os.listdir(report)) == ["diagnosis.json", "residuals.csv", "residuals.png"]
    assert "base" in json.loads((tmp_path / "ckpt.json").read_text())["entries"]
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,force_pN\n0,1\n1,2\n2,3\n")
    assert main(["diagnose", str(bad), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "depth_um" in err[0]


@pytest.mark.parametrize("scheme", ["interleaved", "blocks"])
def test_cross_validation_equals_exact_refits_for_a_linear_model(scheme):
    """``cv_rmse`` predicts each fold after one Gauss-Newton step from the full fit: for a
    linear model that step is the exact refit without the fold, so it must equal refitting by
    least squares on the other points (to 1e-10); interleaved folds hold every fourth point."""
    from fitting import fit_least_squares
    from fitting.diagnose import cv_rmse

    x = np.linspace(0.0, 1.0, 22)
    y = 1.5 + 0.8 * x - 2.0 * x**2 + 0.05 * np.random.default_rng(2).standard_normal(x.size)
    basis = np.stack([np.ones_like(x), x, x**2], axis=1)
    res = fit_least_squares(lambda v: v["a"] + v["b"] * jnp.asarray(x) + v["c"] * jnp.asarray(x) ** 2 - jnp.asarray(y),
                            {"a": 1.0, "b": 0.0, "c": 0.0}, ("a", "b", "c"), bounds={k: (None, None) for k in "abc"})
    n = x.size
    folds = [np.arange(i, n, 4) for i in range(4)] if scheme == "interleaved" else np.array_split(np.arange(n), 4)
    errors = []
    for held in folds:
        keep = np.setdiff1d(np.arange(n), held)
        coef = np.linalg.lstsq(basis[keep], y[keep], rcond=None)[0]
        errors.append(basis[held] @ coef - y[held])
    exact = float(np.sqrt(np.mean(np.concatenate(errors) ** 2)))
    assert cv_rmse(res, 4, scheme) == pytest.approx(exact, rel=1e-10)
    with pytest.raises(ParameterError, match="scheme"):
        cv_rmse(res, 4, "random")


def test_the_rule_tries_every_candidate_that_passes_the_bic_best_first():
    """The zebrafish section's first round (block cross-validation, last session): the BIC
    winner (force baseline, -20.4) and the runner-up (probe drag, -16.0) fail the
    cross-validation (base 300 pN here), probe compliance (-11.7, 227 pN) passes both and is
    chosen; screened-only, non-finite and sub-threshold candidates never are."""
    from fitting.diagnose import Candidate, choose

    base_bic, base_cv = 346.6, 300.0
    cands = [
        Candidate("force_baseline", None, base_bic - 20.4, 491.0),
        Candidate("probe_drag", None, base_bic - 16.0, 391.0),
        Candidate("probe_compliance", None, base_bic - 11.7, 227.0),
        Candidate("contact_offset", None, base_bic - 4.1, 200.0),  # fails the BIC
        Candidate("second_relaxation_mode", None, base_bic - 50.0, 100.0, fully_fitted=False),  # screened only
        Candidate("stiff_nucleus", None, np.inf, np.inf, "failed"),
    ]
    assert choose(cands, base_bic, base_cv).name == "probe_compliance"
    assert choose(cands[:2] + cands[3:], base_bic, base_cv) is None
    assert choose(cands, base_bic, base_cv, bic_threshold=15.0) is None
    # of two that pass both, the lower BIC wins, whatever their order
    assert choose(cands[::-1], base_bic, 600.0).name == "force_baseline"


def test_tensile_forces_beyond_the_noise_are_reported():
    """A frictionless contact cannot pull: a measured force below what the noise reaches over
    the curve's points (1% false alarms: 3.12 noise levels at 11 points) is reported (the
    most negative one), smaller dips are noise; 2000 points of pure noise (seed 0, down to
    -3.9 levels, past a fixed 3) report nothing."""
    from fitting import ForceCurve
    from fitting.diagnose import DEFAULT_CANDIDATES, _tensile_force

    t = np.linspace(0.0, 1.0, 11)
    pulled = ForceCurve(t, 1.0 - np.abs(2.0 * t - 1.0), np.r_[np.linspace(0.0, 500.0, 6), [300.0, 100.0, 0.0, -50.0, -20.0]])
    assert _tensile_force([pulled], 5.0) == -50.0
    assert _tensile_force([pulled], 20.0) == 0.0
    assert _tensile_force([pulled], 15.9) == -50.0 and _tensile_force([pulled], 16.1) == 0.0  # 50 / 3.12 = 16.0
    noise = np.random.default_rng(0).standard_normal(2000)
    assert np.min(noise) < -3.0 and _tensile_force([ForceCurve(np.arange(2000.0), np.zeros(2000), noise)], 1.0) == 0.0
    assert {"adhesion", "bonded_adhesion"}.isdisjoint(DEFAULT_CANDIDATES) and len(DEFAULT_CANDIDATES) == 10
