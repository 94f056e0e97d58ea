"""Material-point verification of the viscoelastic models (Maxwell, standard solid, Newtonian,
Prony) against closed forms and an independent ODE reference: relaxation, creep, temporal
convergence orders, steady extension and shear of the Maxwell fluid, the Newtonian limit, and
parameter checks. Homogeneous incompressible states; stresses in Pa, times in s.

Each driver call is jitted; the deformation and load programs are module-level functions
wrapped in ``jax.tree_util.Partial`` (their parameters are traced), and the run lengths are
shared, so that runs with the same material structure reuse one compilation."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.tree_util import Partial
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from jaxcell import ParameterError
from jaxcell.materials import GeneralizedMaxwell, maxwell, newtonian, prony, standard_solid
from jaxcell.materials.homogeneous import drive_deformation, drive_uniaxial_stress, uniaxial_F, uniaxial_stress

SCHEMES = ("backward_euler", "exponential")

G, MU = 10.0, 5.0  # Maxwell: Pa, Pa s
TAU = MU / G  # 0.5 s
G1, G2, MU2 = 4.0, 10.0, 5.0  # standard solid: spring, branch modulus, branch viscosity
TAU2 = MU2 / G2  # 0.5 s

N_RELAX = 3001  # 3 tau in steps of tau / 1000
N_CREEP = 481  # stress-controlled finite-strain runs (padded to this length)
WI = 0.02  # Weissenberg number tau * rate of the steady flows


# -- deformation and load programs (t in s)
def _held(stretch, t):
    return uniaxial_F(stretch)


def _extension(rate, t):
    return uniaxial_F(jnp.exp(rate * t))


def _shear(rate, t):
    return jnp.array([[1.0, 0.0, 0.0], [rate * t, 1.0, 0.0], [0.0, 0.0, 1.0]])


def _constant(value, t):
    return value


def _axial(taus):
    return np.asarray(uniaxial_stress(taus))


def _padded(ts, n):
    """ts followed by copies of its last time: the extra steps have dt = 0, an elastic step at
    the same load, which changes nothing; it keeps the run length (and compilation) shared."""
    ts = np.asarray(ts, dtype=float)
    return jnp.asarray(np.concatenate([ts, np.full(n - ts.size, ts[-1])]))


def _rel_err(value, exact):
    return float(np.max(np.abs(np.asarray(value) / np.asarray(exact) - 1.0)))


# ------------------------------------------------------------------------------------------
# a. finite-strain relaxation
@pytest.mark.parametrize("scheme", SCHEMES)
def test_large_strain_relaxation_matches_closed_form(scheme):
    """Step stretch lambda = 1.5 held over [0, 3 tau], dt = tau / 1000 (finite strain). Closed
    forms of the model (Hencky branch, neo-Hookean long-term spring): Maxwell
    sigma = 3 G ln(lambda) exp(-t/tau); SLS sigma = G1 (lambda^2 - 1/lambda)
    + 3 G2 ln(lambda) exp(-t/tau2). Pointwise relative error <= 0.5% for both schemes; the
    exponential scheme is exact for a held strain: <= 1e-10."""
    lam = 1.5
    ts = jnp.linspace(0.0, 3.0 * TAU, N_RELAX)
    t = np.asarray(ts)
    cases = {
        "maxwell": (maxwell(G, MU, scheme=scheme), 3 * G * np.log(lam) * np.exp(-t / TAU)),
        "sls": (
            standard_solid(G1, G2, MU2, scheme=scheme),
            G1 * (lam**2 - 1 / lam) + 3 * G2 * np.log(lam) * np.exp(-t / TAU2),
        ),
    }
    for name, (material, exact) in cases.items():
        err = _rel_err(_axial(drive_deformation(material, Partial(_held, lam), ts)), exact)
        print(f"{scheme} {name} large-strain relaxation: max rel. error {err:.3e}")
        assert err <= 5e-3
        if scheme == "exponential":
            assert err <= 1e-10


# b. small-strain relaxation
@pytest.mark.parametrize("scheme", SCHEMES)
def test_small_strain_relaxation_gives_relaxation_modulus(scheme):
    """finite_strain=False at stretch 1.001 held over [0, 3 tau], dt = tau / 1000:
    sigma / (3 strain) equals G(t) of linear viscoelasticity (Maxwell G exp(-t/tau), SLS
    G1 + G2 exp(-t/tau2)) within 0.5% pointwise, for strain = ln(lambda) and lambda - 1."""
    lam = 1.001
    assert abs(np.log(lam) / (lam - 1) - 1) < 1e-3
    ts = jnp.linspace(0.0, 3.0 * TAU, N_RELAX)
    t = np.asarray(ts)
    cases = {
        "maxwell": (maxwell(G, MU, finite_strain=False, scheme=scheme), G * np.exp(-t / TAU)),
        "sls": (standard_solid(G1, G2, MU2, finite_strain=False, scheme=scheme), G1 + G2 * np.exp(-t / TAU2)),
    }
    for name, (material, Gt) in cases.items():
        sigma = _axial(drive_deformation(material, Partial(_held, lam), ts))
        for label, strain in (("ln", np.log(lam)), ("lin", lam - 1.0)):
            err = _rel_err(sigma / (3 * strain), Gt)
            print(f"{scheme} {name} small-strain relaxation ({label} strain): max rel. error {err:.3e}")
            assert err <= 5e-3


# c. creep
@pytest.mark.parametrize("scheme", SCHEMES)
def test_maxwell_large_strain_creep(scheme):
    """Constant Cauchy stress sigma0 = 5 Pa on the finite-strain Maxwell fluid over
    [0, 3 tau]: lambda(t) = exp(sigma0 (1/G + t/mu) / 3) within 0.5% (the elastic log strain
    sigma0 / (3G) is constant and the flow rate sigma0 / (3 mu), so both schemes are exact)."""
    sigma0 = 5.0
    ts = jnp.linspace(0.0, 3.0 * TAU, N_CREEP)
    lam = drive_uniaxial_stress(maxwell(G, MU, scheme=scheme), Partial(_constant, sigma0), ts)
    exact = np.exp(sigma0 * (1 / G + np.asarray(ts) / MU) / 3)
    err = _rel_err(lam, exact)
    print(f"{scheme} Maxwell large-strain creep: max rel. error in lambda {err:.3e}, final stretch {float(lam[-1]):.4f}")
    assert err <= 5e-3


def test_small_strain_creep_compliance():
    """finite_strain=False, backward Euler, sigma0 = 0.01 Pa (strains ~ 1e-3): strain(t) =
    sigma0 J(t) / 3 within 0.5% with strain = ln(lambda) and lambda - 1. Maxwell over
    [0, 3 tau]: J = 1/G + t/mu. SLS over [0, 3 tau_c]: J = 1/G1 - G2/(G1 (G1 + G2))
    exp(-t/tau_c), tau_c = mu2 (G1 + G2) / (G1 G2); 1000 steps each."""
    sigma0 = 0.01
    tau_c = MU2 * (G1 + G2) / (G1 * G2)
    ts_m = jnp.linspace(0.0, 3.0 * TAU, 1001)
    ts_s = jnp.linspace(0.0, 3.0 * tau_c, 1001)
    cases = {
        "maxwell": (maxwell(G, MU, finite_strain=False), ts_m, 1 / G + np.asarray(ts_m) / MU),
        "sls": (
            standard_solid(G1, G2, MU2, finite_strain=False),
            ts_s,
            1 / G1 - G2 / (G1 * (G1 + G2)) * np.exp(-np.asarray(ts_s) / tau_c),
        ),
    }
    for name, (material, ts, J) in cases.items():
        lam = np.asarray(drive_uniaxial_stress(material, Partial(_constant, sigma0), ts))
        for label, strain in (("ln", np.log(lam)), ("lin", lam - 1.0)):
            err = _rel_err(strain, sigma0 * J / 3)
            print(f"{name} small-strain creep ({label} strain): max rel. error {err:.3e}")
            assert err <= 5e-3


# SLS finite-strain creep: reference and runs shared by tests c and d
SIGMA_SLS = 5.0  # Pa
T_SLS = 3.0  # s (6 tau2; the final stretch is within 2.5% of the long-term one)
DT_DIVISORS = (10, 20, 40, 80)  # dt = tau2 / k


def _sls_creep_reference():
    """Independent reference for coaxial uniaxial creep of the finite-strain SLS.

    With x = ln(lambda), the branch's elastic Hencky strain is e diag(-1/2, 1, -1/2), its
    Kirchhoff stress 2 G2 dev(eps_e) gives the axial Cauchy stress 3 G2 e, and the flow rule
    D_v = dev(tau_b) / (2 mu2) has the axial rate 2 G2 e / (2 mu2) = e / tau2. Coaxially the
    logarithmic strain rates add: dx/dt = de/dt + e / tau2. The neo-Hookean spring adds
    G1 (lambda^2 - 1/lambda), and the total is held at sigma0:
        g(x) + 3 G2 e = sigma0,  g(x) = G1 (exp(2x) - exp(-x)).
    Differentiating, g'(x) x' + 3 G2 (x' - e / tau2) = 0, so
        dx/dt = 3 G2 e / (tau2 (g'(x) + 3 G2)),  e = (sigma0 - g(x)) / (3 G2),
    from the instantaneous state g(x0) + 3 G2 x0 = sigma0 (e = x at t = 0). Integrated with
    DOP853 at rtol 1e-11; returns the dense solution x(t)."""

    def g(x):
        return G1 * (np.exp(2 * x) - np.exp(-x))

    def dg(x):
        return G1 * (2 * np.exp(2 * x) + np.exp(-x))

    def rhs(t, y):
        e = (SIGMA_SLS - g(y[0])) / (3 * G2)
        return [3 * G2 * e / (TAU2 * (dg(y[0]) + 3 * G2))]

    x0 = brentq(lambda x: g(x) + 3 * G2 * x - SIGMA_SLS, 0.0, 2.0, xtol=1e-15)
    sol = solve_ivp(rhs, (0.0, T_SLS), [x0], method="DOP853", rtol=1e-11, atol=1e-14, dense_output=True)
    assert sol.success
    return lambda t: sol.sol(np.asarray(t))[0]


@pytest.fixture(scope="module")
def sls_creep():
    """Max |ln(lambda) - x_ref| and max rel. error in lambda over the step times, per scheme
    and dt = tau2 / k."""
    x_ref = _sls_creep_reference()
    out = {}
    for scheme in SCHEMES:
        material = standard_solid(G1, G2, MU2, scheme=scheme)
        for k in DT_DIVISORS:
            n = int(round(T_SLS / (TAU2 / k)))
            ts = np.linspace(0.0, T_SLS, n + 1)
            lam = np.asarray(drive_uniaxial_stress(material, Partial(_constant, SIGMA_SLS), _padded(ts, N_CREEP)))
            lam = lam[: n + 1]
            xr = x_ref(ts)
            out[scheme, k] = (float(np.max(np.abs(np.log(lam) - xr))), _rel_err(lam, np.exp(xr)))
    return out


def test_sls_large_strain_creep_matches_ode_reference(sls_creep):
    """SLS (G1 = 4, G2 = 10, mu2 = 5) under sigma0 = 5 Pa over [0, 6 tau2], finite strain, at
    dt = tau2 / 80: the stretch matches the solve_ivp reference of the model's ODE (see
    ``_sls_creep_reference``) within 0.5% for both schemes."""
    for scheme in SCHEMES:
        err = sls_creep[scheme, 80][1]
        print(f"{scheme} SLS large-strain creep, dt = tau2/80: max rel. error in lambda {err:.3e}")
        assert err <= 5e-3


# d. temporal convergence
def test_temporal_convergence_orders(sls_creep):
    """SLS finite-strain creep (not exact for either scheme: ln(lambda(t)) is not linear in t):
    max error in ln(lambda) against the ODE reference at dt = tau2/10, /20, /40, /80; every
    successive observed order is in [0.9, 1.1] for backward Euler and [1.8, 2.2] for the
    exponential scheme."""
    bounds = {"backward_euler": (0.9, 1.1), "exponential": (1.8, 2.2)}
    for scheme in SCHEMES:
        errs = np.array([sls_creep[scheme, k][0] for k in DT_DIVISORS])
        orders = np.log2(errs[:-1] / errs[1:])
        print(f"{scheme}: errors {np.array2string(errs, formatter={'float': '{:.3e}'.format})}, orders {np.round(orders, 4)}")
        lo, hi = bounds[scheme]
        assert np.all((orders >= lo) & (orders <= hi))


# e. steady extension of the Maxwell fluid at large strain
EDOT = WI / TAU  # 1/s
T_EXT = float(np.log(5.0) / EDOT)  # final stretch 5
TS_EXT = jnp.linspace(0.0, T_EXT, int(np.ceil(T_EXT / (TAU / 10))) + 1)  # dt <= tau / 10


@pytest.mark.parametrize("scheme", SCHEMES)
def test_maxwell_steady_extension_has_no_drift(scheme):
    """Finite strain, F = uniaxial_F(exp(edot t)), tau edot = 0.02, up to stretch 5, dt <= tau/10:
    for t > 10 tau, |sigma_zz - sigma_rr| / (3 mu edot) is within 0.5% of 1 at every step
    (the deviatoric stress tends to 2 mu D whatever the accumulated strain)."""
    ts = np.asarray(TS_EXT)
    ratio = _axial(drive_deformation(maxwell(G, MU, scheme=scheme), Partial(_extension, EDOT), TS_EXT)) / (3 * MU * EDOT)
    late = ts > 10 * TAU
    err = float(np.max(np.abs(np.abs(ratio[late]) - 1.0)))
    print(f"{scheme} steady extension: max |ratio - 1| for t > 10 tau {err:.3e}, at stretch 5 {ratio[-1]:.8f}")
    assert np.exp(EDOT * ts[-1]) >= 5.0 - 1e-9
    assert err <= 5e-3


def test_small_strain_maxwell_drifts_in_steady_extension():
    """The small-strain (reference-configuration Green-Lagrange) Maxwell model in the same flow
    drifts: its ratio sigma / (3 mu edot) at stretch 5 is off by more than 10% (why transit uses
    the finite-strain model)."""
    ratio = _axial(drive_deformation(maxwell(G, MU, finite_strain=False), Partial(_extension, EDOT), TS_EXT)) / (3 * MU * EDOT)
    print(f"small-strain steady extension: ratio at stretch 5 = {ratio[-1]:.4g}")
    assert abs(ratio[-1] - 1.0) > 0.1


# f. simple shear
def test_maxwell_steady_simple_shear():
    """F = [[1, 0, 0], [gdot t, 1, 0], [0, 0, 1]] (flow along z, gradient along r), tau gdot =
    0.02, up to a shear of 5, backward Euler with dt = tau/20: tau_rz / (mu gdot) within 0.5% of
    1 for t > 10 tau. Prints the normal stress differences N1 = tau_zz - tau_rr and
    N2 = tau_rr - tau_thth (upper-convected Maxwell: N1 = 2 mu tau gdot^2, N2 = 0)."""
    gdot = WI / TAU
    T = 5.0 / gdot
    ts = jnp.linspace(0.0, T, int(round(T / (TAU / 20))) + 1)
    taus = np.asarray(drive_deformation(maxwell(G, MU), Partial(_shear, gdot), ts))
    ratio = taus[:, 0, 1] / (MU * gdot)
    late = np.asarray(ts) > 10 * TAU
    err = float(np.max(np.abs(ratio[late] - 1.0)))
    n1 = taus[-1, 1, 1] - taus[-1, 0, 0]
    n2 = taus[-1, 0, 0] - taus[-1, 2, 2]
    print(
        f"simple shear: max |tau_rz/(mu gdot) - 1| for t > 10 tau {err:.3e}; at shear 5: N1 = {n1:.5g} Pa, "
        f"N2 = {n2:.5g} Pa (UCM N1 = {2 * MU * TAU * gdot**2:.5g} Pa)"
    )
    assert err <= 5e-3


# g. Newtonian limit
def test_newtonian_limit_in_steady_extension():
    """newtonian(mu) in the steady extension gives sigma = 3 mu edot from the first step of
    dt > 0 on (within 0.5%; a dashpot has no instantaneous response, so the t = 0 entry is
    not checked), and maxwell(G = 1e6, mu) agrees with it within 1e-3 at every such step."""
    exact = 3 * MU * EDOT
    s_newt = _axial(drive_deformation(newtonian(MU), Partial(_extension, EDOT), TS_EXT))[1:]
    s_stiff = _axial(drive_deformation(maxwell(1e6, MU), Partial(_extension, EDOT), TS_EXT))[1:]
    err_newt, err_stiff = _rel_err(s_newt, exact), _rel_err(s_stiff, s_newt)
    print(f"newtonian: max rel. error {err_newt:.3e}; maxwell(G=1e6) vs newtonian: {err_stiff:.3e}")
    assert err_newt <= 5e-3
    assert err_stiff <= 1e-3


def _dt0_step(material):
    """Stress and history of a dt = 0 step at F = I from the initial state (jitted)."""
    F, h0 = jnp.eye(3), material.initial_history()
    return material.kirchhoff_stress(F, h0, 0.0), material.updated_history(F, h0, 0.0)


def _all_finite(tree):
    return all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree_util.tree_leaves(tree))


def test_newtonian_dt0_step_exponential_is_finite():
    """A dt = 0 step at F = I of newtonian(mu) with the exponential scheme gives zero stress and
    a finite history (its coefficients use mu / max(dt, 1e-300))."""
    tau, h = eqx.filter_jit(_dt0_step)(newtonian(MU, scheme="exponential"))
    assert _all_finite(h)
    np.testing.assert_array_equal(np.asarray(tau), 0.0)


def test_newtonian_dt0_step_backward_euler_is_finite():
    """The same dt = 0 step with backward Euler (the default scheme) should be finite too."""
    tau, h = eqx.filter_jit(_dt0_step)(newtonian(MU))
    assert _all_finite(h)
    assert _all_finite(tau)


# h. Prony series
def test_prony_two_branch_relaxation():
    """Small strain, stretch 1.001 held over [0, 3 max tau_i], dt = 0.002 s (backward Euler):
    sigma / (3 ln lambda) = G_inf + sum G_i exp(-t G_i / mu_i) within 0.5% pointwise
    (G_inf = 2, G_i = (10, 3) Pa, mu_i = (5, 6) Pa s: tau_i = 0.5, 2 s)."""
    G_inf, Gi, mui = 2.0, np.array([10.0, 3.0]), np.array([5.0, 6.0])
    lam = 1.001
    ts = jnp.linspace(0.0, 3.0 * np.max(mui / Gi), N_RELAX)
    t = np.asarray(ts)[:, None]
    Gt = G_inf + np.sum(Gi * np.exp(-t * Gi / mui), axis=1)
    material = prony(G_inf, Gi, mui, finite_strain=False)
    sigma = _axial(drive_deformation(material, Partial(_held, lam), ts))
    err = _rel_err(sigma / (3 * np.log(lam)), Gt)
    print(f"prony relaxation: max rel. error {err:.3e}")
    assert err <= 5e-3


# i. parameter checks
@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: maxwell(-1.0, MU), r"\bG\b"),
        (lambda: maxwell(G, 0.0), r"\bmu\b"),
        (lambda: standard_solid(G1, -2.0, MU2), r"\bG2\b"),
        (lambda: prony(1.0, [1.0, 2.0], [1.0]), r"viscosities"),
        (lambda: maxwell(G, MU, scheme="rk4"), r"scheme.*rk4"),
        (lambda: GeneralizedMaxwell(1.0, [0.1], [1.0], scheme="rk4"), r"scheme.*rk4"),
    ],
)
def test_bad_parameters_raise(make, name):
    """Invalid moduli, viscosities or schemes raise ParameterError naming the parameter."""
    with pytest.raises(ParameterError, match=name):
        make()
