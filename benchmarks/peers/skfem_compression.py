"""Peer solver of jaxcell's plate compression, built on scikit-fem, with a hand-written
residual and tangent (no automatic differentiation).

It solves the same discrete problem as ``jaxcell.plate_compression_problem`` +
``jaxcell.compress_between_plates``:

- mesh: the very nodes and Q9 elements of jaxcell's ``half_disc`` (a ``skfem.MeshQuad2``
  built from them, so the geometry map is the same isoparametric biquadratic one);
- element: ``ElementVector(ElementQuad2)`` displacements with a discontinuous linear pressure
  (1, xi, eta) per element (``ElementQuadP1Disc`` below), i.e. Bathe's 9/3 mixed element;
- quadrature: the 3 x 3 Gauss rule in the volume, a 4-point Gauss rule for edge lengths;
- energy (per unit reference volume, total Lagrangian, axisymmetric about r = 0):

      L(F, p) = G/2 (J^(-2/3) I1 - 3) + p (J - 1) - p^2 / (2 kappa),

  with F = [[dr/dR, dr/dZ, 0], [dz/dR, dz/dZ, 0], [0, 0, r/R]] (hoop stretch r/R) and the
  volume element 2 pi R dA; its first and second derivatives are written out by hand in
  ``point_state``;
- contact: node-based one-sided quadratic penalty k/2 <-g>^2 on the surface nodes with the
  tributary areas of jaxcell's ``forms.edge_contact_weights`` (Simpson weights of the
  reference edge length times 2 pi R, R replaced by L/8 at the poles), plates z = -R + D/2 load
  and z = R - D/2 load, stiffness k = penalty_factor * G / h_min;
- boundary conditions: u_r = 0 on the axis, u_z = 0 at the node nearest the centre;
- solver: the same Newton with backtracking line search on |r|^2 (Armijo 1e-4, at most 10
  halvings), the same convergence test (|r| <= 1e-10 G size^2, or an increment below
  1e-10 um with |r| <= 100 tol), and the same cut-back continuation between requested loads
  (a failed sub-step is halved, a successful one doubled, det F > 0 required), with the
  linear systems solved by ``scipy.sparse.linalg.splu`` (SuperLU, COLAMD) arranged as in
  jaxcell's SuperLU path (see ``SkfemPlateCompression.tangent``).

Only compression with rigid plates, no cortical tension, and elastic neo-Hookean material
are covered.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from skfem import (
    Basis,
    BilinearForm,
    ElementQuad2,
    ElementVector,
    LinearForm,
    MeshQuad2,
)
from skfem.element import ElementH1
from skfem.refdom import RefQuad

TWO_PI = 2.0 * np.pi

# Q9 local node order (jaxcell = skfem ElementQuad2): corners 0-3, mid-edges 4 (0-1), 5 (1-2),
# 6 (2-3), 7 (3-0), centre 8. Edges as (end, middle, end).
Q9_EDGES = np.array([[0, 4, 1], [1, 5, 2], [2, 6, 3], [3, 7, 0]])


class ElementQuadP1Disc(ElementH1):
    """Discontinuous linear pressure on a quadrilateral: the basis 1, xi, eta with
    (xi, eta) = 2 X - 1 in [-1, 1]^2 (all three dofs interior, so not shared)."""

    interior_dofs = 3
    maxdeg = 1
    dofnames = ["p", "p_xi", "p_eta"]
    doflocs = np.array([[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]])
    refdom = RefQuad

    def lbasis(self, X, i):
        one = np.ones(X.shape[1:])
        zero = np.zeros(X.shape[1:])
        if i == 0:
            return one, np.stack([zero, zero])
        if i == 1:
            return 2.0 * X[0] - 1.0, np.stack([2.0 * one, zero])
        if i == 2:
            return 2.0 * X[1] - 1.0, np.stack([zero, 2.0 * one])
        self._index_error()


def gauss_square01(n: int):
    """n x n Gauss rule on the reference square [0, 1]^2: points (2, n*n), weights (sum 1)."""
    s, w = np.polynomial.legendre.leggauss(n)
    s = 0.5 * (s + 1.0)
    w = 0.5 * w
    X, Y = np.meshgrid(s, s, indexing="ij")
    return np.stack([X.ravel(), Y.ravel()]), np.outer(w, w).ravel()


# --------------------------------------------------------------------------- constitutive law


def point_state(grad_u, u_r, R, p, G, inv_kappa, tangent=True):
    """Mixed neo-Hookean density at the quadrature points, derivatives by hand.

    The deformation is described by the five non-zero components of the axisymmetric F,
    f = (F_rR, F_rZ, F_zR, F_zZ, F_tt) with F_tt = 1 + u_r / R. Returns

    - S (5, ...): dL/df = G J^(-2/3) (f - I1/3 H) + p J H, with H = F^-T (in these components);
    - c (...): dL/dp = J - 1 - p / kappa;
    - jac (5, ...): d^2 L / df dp = dJ/df = J H;
    - A (5, 5, ...): d^2 L / df df = G J^(-2/3) [5/9 I1 H H - I1/(3J) d2J - 2/3 (H f + f H) + I]
      + p d2J, with d2J the (constant-pattern) Hessian of J = (f0 f3 - f1 f2) f4;
    - J (...): det F (NaN-free check of inversion by the caller).

    ``grad_u`` (2, 2, ...) is du_i/dX_j, ``u_r`` and ``R`` the radial displacement and the
    reference radius at the points, ``p`` the pressure.
    """
    f = np.stack(
        [1.0 + grad_u[0, 0], grad_u[0, 1], grad_u[1, 0], 1.0 + grad_u[1, 1], 1.0 + u_r / R]
    )
    f0, f1, f2, f3, f4 = f
    J2 = f0 * f3 - f1 * f2
    J = J2 * f4
    with np.errstate(divide="ignore", invalid="ignore"):
        H = np.stack([f3 / J2, -f2 / J2, -f1 / J2, f0 / J2, 1.0 / f4])
        a = G * np.power(J, -2.0 / 3.0)  # NaN for J < 0, as in jaxcell (the line search rejects it)
    I1 = np.sum(f * f, axis=0)
    jac = J * H
    S = a * (f - (I1 / 3.0) * H) + p * jac
    c = J - 1.0 - inv_kappa * p
    if not tangent:
        return S, c, None, None, J
    d2J = np.zeros((5, 5) + J.shape)
    for (i, j), val in (((0, 3), f4), ((1, 2), -f4), ((0, 4), f3), ((3, 4), f0), ((1, 4), -f2), ((2, 4), -f1)):
        d2J[i, j] = val
        d2J[j, i] = val
    with np.errstate(divide="ignore", invalid="ignore"):
        A = a * (
            (5.0 / 9.0) * I1 * H[:, None] * H[None, :]
            - (I1 / (3.0 * J)) * d2J
            - (2.0 / 3.0) * (H[:, None] * f[None, :] + f[:, None] * H[None, :])
            + np.eye(5).reshape((5, 5) + (1,) * J.ndim)
        ) + p * d2J
    return S, c, jac, A, J


# --------------------------------------------------------------------------- forms


def _strain(v, R):
    """The five components of the variation of F for a vector test/trial function ``v``."""
    g = v.grad
    return (g[0, 0], g[0, 1], g[1, 0], g[1, 1], np.asarray(v)[0] / R)


@LinearForm
def _residual_u(v, w):
    S = np.asarray(w["S"])  # already times 2 pi R
    e = _strain(v, np.asarray(w.x)[0])
    return S[0] * e[0] + S[1] * e[1] + S[2] * e[2] + S[3] * e[3] + S[4] * e[4]


@LinearForm
def _residual_p(q, w):
    return np.asarray(q) * np.asarray(w["c"])


@BilinearForm
def _tangent_uu(u, v, w):
    A = np.asarray(w["A"])
    R = np.asarray(w.x)[0]
    eu = _strain(u, R)
    ev = _strain(v, R)
    out = 0.0
    for i in range(5):
        Ae = A[i, 0] * eu[0] + A[i, 1] * eu[1] + A[i, 2] * eu[2] + A[i, 3] * eu[3] + A[i, 4] * eu[4]
        out = out + ev[i] * Ae
    return out


@BilinearForm
def _tangent_up(q, v, w):  # trial: pressure q, test: displacement v
    jac = np.asarray(w["jac"])
    e = _strain(v, np.asarray(w.x)[0])
    qv = np.asarray(q)
    return qv * (jac[0] * e[0] + jac[1] * e[1] + jac[2] * e[2] + jac[3] * e[3] + jac[4] * e[4])


@BilinearForm
def _mass_p(p, q, w):
    return np.asarray(p) * np.asarray(q) * TWO_PI * np.asarray(w.x)[0]


# --------------------------------------------------------------------------- the model


@dataclass
class PeerResult:
    """Per requested load: force on the top plate (pN), accepted sub-steps, Newton iterations,
    final residual norm (pN); ``x`` the unknowns in jaxcell's layout (nodal u_r, u_z
    node-major, then 3 pressures per element), when requested; ``timings`` seconds spent in
    assembly, linear solves and in total."""

    loads: np.ndarray
    approach_um: np.ndarray
    force_pN: np.ndarray
    steps: np.ndarray
    iterations: np.ndarray
    residual_norm: np.ndarray
    x: np.ndarray | None = None
    timings: dict = field(default_factory=dict)


class PeerSolverError(RuntimeError):
    pass


class SkfemPlateCompression:
    """A neo-Hookean sphere of ``radius`` between rigid plates at z = -radius and +radius that
    approach each other symmetrically by ``max_approach`` (um, total) at load 1.

    nodes (n, 2) (r, z) um and elements (n_el, 9) in jaxcell's Q9 order (counter-clockwise);
    G (Pa) and ``inv_kappa`` = 1/kappa (1/Pa, 0 = incompressible). ``contact_stiffness``
    (pN/um^3) defaults to ``penalty_factor * G / h_min`` as in jaxcell.
    """

    def __init__(self, nodes, elements, *, G, radius, max_approach, inv_kappa=0.0,
                 penalty_factor=1.0e3, contact_stiffness=None, max_iterations=30,
                 max_backtracks=10, step_tolerance=1e-10, max_cutbacks=12,
                 min_fraction=1.0 / 4096):
        nodes = np.asarray(nodes, dtype=float)
        elements = np.asarray(elements, dtype=np.int64)
        self.G = float(G)
        self.inv_kappa = float(inv_kappa)
        self.radius = float(radius)
        self.max_approach = float(max_approach)
        self.max_iterations = int(max_iterations)
        self.max_backtracks = int(max_backtracks)
        self.step_tolerance = float(step_tolerance)
        self.max_cutbacks = int(max_cutbacks)
        self.min_fraction = float(min_fraction)

        # mesh and bases (skfem reorders the nodes: vertices first, then edge and centre nodes)
        self.mesh = MeshQuad2(nodes.T.copy(), elements.T.copy())
        quad = gauss_square01(3)
        self.scalar = Basis(self.mesh, ElementQuad2(), quadrature=quad)
        self.basis_u = Basis(self.mesh, ElementVector(ElementQuad2()), quadrature=quad)
        self.basis_p = Basis(self.mesh, ElementQuadP1Disc(), quadrature=quad)
        self.n_u, self.n_p = self.basis_u.N, self.basis_p.N
        self.n = self.n_u + self.n_p
        self.R = np.asarray(self.basis_u.global_coordinates())[0]  # (n_el, nq) reference radius
        self.dV0 = self.basis_u.dx * TWO_PI * self.R  # reference volumes of the points
        ref = self.scalar.doflocs  # (2, n_nodes) reference positions, skfem numbering
        self.X = ref.T.copy()

        # jaxcell node -> skfem scalar dof (vector dofs 2 s + c), and the pressure map
        node_map = np.full(nodes.shape[0], -1, dtype=np.int64)
        node_map[elements.T] = self.scalar.element_dofs
        if np.any(node_map < 0) or not np.allclose(self.X[node_map], nodes, rtol=0, atol=1e-12):
            raise ValueError("could not map jaxcell's nodes onto the skfem mesh")
        self.node_map = node_map
        self.pressure_map = self.basis_p.element_dofs.T.copy()  # (n_el, 3)

        # geometry scales, tolerance and penalty stiffness (as in StaticProblem.build)
        size = float(np.ptp(nodes, axis=0).max())
        h_min = float(np.linalg.norm(np.diff(nodes[elements[:, Q9_EDGES]], axis=2), axis=-1).min())
        self.tolerance = 1e-10 * self.G * size * size
        self.contact_stiffness = (
            penalty_factor * self.G / h_min if contact_stiffness is None else float(contact_stiffness)
        )

        # Dirichlet: u_r = 0 on the axis, u_z = 0 at the centre node
        axis = np.flatnonzero(np.abs(self.X[:, 0]) < 1e-12 * size)
        centre = int(np.argmin(np.linalg.norm(self.X, axis=1)))
        fixed = np.unique(np.concatenate([2 * axis, [2 * centre + 1]]))
        self.fixed = fixed
        self.is_fixed = np.zeros(self.n, dtype=bool)
        self.is_fixed[fixed] = True
        self.u_dofs = np.arange(self.n_u)
        # The linear systems are factorised as jaxcell's SuperLU path does: the unknowns in
        # jaxcell's order (node-major displacements, then the element pressures), fixed rows
        # replaced by identity rows (columns kept), and the CSR arrays of that matrix read as
        # the CSC of its transpose. COLAMD's fill is sensitive to these details: eliminating
        # the fixed unknowns instead, in either numbering, fills L+U ~25% more and splu is
        # ~1.5x slower on this problem.
        self.jaxcell_index = self.from_jaxcell(np.arange(self.n, dtype=float)).astype(np.int64)
        self.order = np.argsort(self.jaxcell_index)  # order[j]: skfem unknown number j of jaxcell

        # contact: surface = boundary facets not on the axis, as (vertex, middle, vertex)
        facets = self.mesh.boundary_facets()
        ends = self.mesh.facets[:, facets]  # vertex ids = scalar nodal dofs
        middle = self.scalar.facet_dofs[0, facets]
        on_axis = np.all(np.abs(ref[0, ends]) < 1e-12 * size, axis=0)
        edges = np.stack([ends[0], middle, ends[1]], axis=1)[~on_axis]
        self.surface_edges = edges
        X_b = self.X[edges]  # (n_s, 3, 2)
        s, ws = np.polynomial.legendre.leggauss(4)
        dN = np.stack([s - 0.5, -2.0 * s, s + 0.5], axis=-1)  # (4, 3) quadratic edge
        tangent = np.einsum("qa,eai->eqi", dN, X_b)
        L = np.sum(ws * np.linalg.norm(tangent, axis=-1), axis=1)  # reference edge lengths
        R_eff = np.maximum(X_b[:, :, 0], L[:, None] / 8.0)
        w_edge = np.array([1.0, 4.0, 1.0]) / 6.0 * L[:, None] * TWO_PI * R_eff
        weights = np.bincount(edges.ravel(), weights=w_edge.ravel(), minlength=self.X.shape[0])
        self.contact_nodes = np.flatnonzero(weights > 0.0)
        self.contact_weights = weights[self.contact_nodes]
        self.contact_z_dofs = 2 * self.contact_nodes + 1

        # precomputed pieces of the tangent
        self.mass_p = _mass_p.assemble(self.basis_p) if self.inv_kappa else None
        self.timings = {"assembly": 0.0, "solve": 0.0}

    # -- layout ---------------------------------------------------------------------------
    def to_jaxcell(self, x):
        """Unknowns in jaxcell's layout (nodal (u_r, u_z) node-major, then element pressures)."""
        u = x[: self.n_u].reshape(-1, 2)[self.node_map]
        p = x[self.n_u:][self.pressure_map]
        return np.concatenate([u.ravel(), p.ravel()])

    def from_jaxcell(self, xj):
        n_nodes = self.node_map.size
        x = np.zeros(self.n)
        x[: self.n_u].reshape(-1, 2)[self.node_map] = np.asarray(xj[: 2 * n_nodes]).reshape(-1, 2)
        x[self.n_u:][self.pressure_map] = np.asarray(xj[2 * n_nodes:]).reshape(-1, 3)
        return x

    # -- plates -----------------------------------------------------------------------------
    def plate_heights(self, load):
        half = 0.5 * self.max_approach * load
        return -self.radius + half, self.radius - half

    def _penetrations(self, x, load):
        z = self.X[self.contact_nodes, 1] + x[self.contact_z_dofs]
        bottom, top = self.plate_heights(load)
        return bottom - z, z - top  # penetration into the bottom and the top plate

    def top_force(self, x, load):
        """Axial force (pN) of the cell on the top plate (positive upwards)."""
        _, d_top = self._penetrations(x, load)
        return float(np.sum(self.contact_stiffness * self.contact_weights * np.maximum(d_top, 0.0)))

    # -- residual and tangent ----------------------------------------------------------------
    def _fields(self, x):
        uh = self.basis_u.interpolate(x[: self.n_u])
        ph = self.basis_p.interpolate(x[self.n_u:])
        return uh.grad, np.asarray(uh)[0], np.asarray(ph)

    def residual(self, x, load):
        """Energy gradient (pN; um^3 in the pressure rows) with the fixed rows zero."""
        t0 = time.perf_counter()
        grad_u, u_r, p = self._fields(x)
        S, c, _, _, _ = point_state(grad_u, u_r, self.R, p, self.G, self.inv_kappa, tangent=False)
        r = self._assemble_residual(x, load, S, c)
        self.timings["assembly"] += time.perf_counter() - t0
        return r

    def _assemble_residual(self, x, load, S, c):
        """The residual from the pointwise stress ``S`` and constraint ``c`` at the quadrature
        points, with the contact penalty's force; fixed rows zero."""
        weight = TWO_PI * self.R
        r_u = _residual_u.assemble(self.basis_u, S=S * weight)
        r_p = _residual_p.assemble(self.basis_p, c=c * weight)
        k, w = self.contact_stiffness, self.contact_weights
        d_bot, d_top = self._penetrations(x, load)
        r_u[self.contact_z_dofs] += k * w * (np.maximum(d_top, 0.0) - np.maximum(d_bot, 0.0))
        r = np.concatenate([r_u, r_p])
        r[self.fixed] = 0.0  # x_fixed - x_prescribed = 0 (they are never moved)
        return r

    def tangent(self, x, load):
        """Transpose of the tangent (scipy CSC) in jaxcell's unknown order, fixed rows
        replaced by identity rows."""
        t0 = time.perf_counter()
        grad_u, u_r, p = self._fields(x)
        _, _, jac, A, _ = point_state(grad_u, u_r, self.R, p, self.G, self.inv_kappa)
        K_t = self._assemble_tangent(x, load, jac, A)
        self.timings["assembly"] += time.perf_counter() - t0
        return K_t

    def _assemble_tangent(self, x, load, jac, A):
        """The transposed tangent (CSC, jaxcell's unknown order, identity rows at fixed unknowns)
        from the pointwise tangent ``A`` and the volume ratio ``jac`` at the quadrature points."""
        weight = TWO_PI * self.R
        K_uu = _tangent_uu.assemble(self.basis_u, A=A * weight)
        K_up = _tangent_up.assemble(self.basis_p, self.basis_u, jac=jac * weight)
        k_pp = -self.inv_kappa * self.mass_p if self.inv_kappa else None
        d_bot, d_top = self._penetrations(x, load)
        active = self.contact_stiffness * self.contact_weights * ((d_top >= 0.0) + (d_bot >= 0.0))
        K_c = sp.coo_matrix((active, (self.contact_z_dofs, self.contact_z_dofs)), shape=(self.n_u, self.n_u))
        K = sp.bmat([[K_uu + K_c, K_up], [K_up.T, k_pp]], format="csr")
        K.data[np.repeat(self.is_fixed, np.diff(K.indptr))] = 0.0
        K = (K + sp.diags(self.is_fixed.astype(float))).tocsr()
        K = K[self.order][:, self.order]
        return sp.csc_matrix((K.data, K.indices, K.indptr), shape=K.shape)  # K^T, no copy

    def min_jacobian(self, x):
        grad_u, u_r, _ = self._fields(x)
        J = ((1.0 + grad_u[0, 0]) * (1.0 + grad_u[1, 1]) - grad_u[0, 1] * grad_u[1, 0]) * (1.0 + u_r / self.R)
        return float(np.min(J))

    # -- Newton and continuation (the same algorithm as jaxcell.solvers.newton) ---------------
    @staticmethod
    def _merit(r):
        m = float(r @ r)
        return m if np.isfinite(m) else np.inf

    def newton(self, x, load):
        """(x, converged, iterations, residual norm)."""
        tol = self.tolerance
        r = self.residual(x, load)
        norm = np.sqrt(self._merit(r))
        done, failed, k = norm <= tol, not np.isfinite(norm), 0
        while not done and not failed and k < self.max_iterations:
            K_t = self.tangent(x, load)
            t0 = time.perf_counter()
            dx = -sla.splu(K_t, permc_spec="COLAMD").solve(r[self.order], trans="T")[self.jaxcell_index]
            self.timings["solve"] += time.perf_counter() - t0
            m0 = self._merit(r)
            alpha, m_new, r_new, j = 1.0, np.inf, r, 0
            while m_new > (1.0 - 1e-4 * alpha) * m0 and j < self.max_backtracks:
                alpha = 1.0 if j == 0 else 0.5 * alpha
                r_new = self.residual(x + alpha * dx, load)
                m_new = self._merit(r_new)
                j += 1
            accepted = np.isfinite(m_new)
            if accepted:
                x, r = x + alpha * dx, r_new
            norm = np.sqrt(self._merit(r))
            tiny = np.max(np.abs(alpha * dx[self.u_dofs])) <= self.step_tolerance
            done = (norm <= tol) or (tiny and norm <= 100.0 * tol)
            failed = (not accepted) or (not np.all(np.isfinite(dx)))
            k += 1
        return x, bool(done), k, float(norm)

    def continuation(self, x, load, load_start):
        """Root at ``load`` from the root ``x`` at ``load_start`` by adaptive sub-steps."""
        lam, dlam, cuts, steps, iters, norm = 0.0, 1.0, 0, 0, 0, np.nan
        while lam < 1.0:
            dlam = min(dlam, 1.0 - lam)
            x_new, ok, k, norm = self.newton(x, load_start + (lam + dlam) * (load - load_start))
            ok = ok and self.min_jacobian(x_new) > 0.0
            iters += k
            if ok:
                x, lam, steps, dlam = x_new, lam + dlam, steps + 1, min(2.0 * dlam, 1.0)
            else:
                cuts, dlam = cuts + 1, 0.5 * dlam
                if cuts > self.max_cutbacks or dlam < self.min_fraction:
                    raise PeerSolverError(
                        f"cut-back exhausted at load {load:.6g}: residual {norm:.3e} pN after {k} iterations"
                    )
        return x, steps, iters, norm

    def solve(self, loads, *, keep_states=False) -> PeerResult:
        """Forces at the requested loads (increasing fractions of ``max_approach``)."""
        self.timings = {"assembly": 0.0, "solve": 0.0}
        t0 = time.perf_counter()
        loads = np.asarray(loads, dtype=float)
        x, previous = np.zeros(self.n), 0.0
        out = {"force": [], "steps": [], "iters": [], "norm": [], "x": []}
        for load in loads:
            x, steps, iters, norm = self.continuation(x, float(load), previous)
            previous = float(load)
            out["force"].append(self.top_force(x, load))
            out["steps"].append(steps)
            out["iters"].append(iters)
            out["norm"].append(norm)
            if keep_states:
                out["x"].append(self.to_jaxcell(x))
        timings = dict(self.timings, total=time.perf_counter() - t0)
        return PeerResult(
            loads,
            loads * self.max_approach,
            np.asarray(out["force"]),
            np.asarray(out["steps"]),
            np.asarray(out["iters"]),
            np.asarray(out["norm"]),
            np.asarray(out["x"]) if keep_states else None,
            timings,
        )


def solve_compression_skfem(nodes, elements, *, G, radius, max_approach, loads, inv_kappa=0.0,
                            keep_states=False, **options) -> PeerResult:
    """One-call form: build the skfem model of the plate compression and solve it at ``loads``."""
    model = SkfemPlateCompression(nodes, elements, G=G, radius=radius, max_approach=max_approach,
                                  inv_kappa=inv_kappa, **options)
    return model.solve(loads, keep_states=keep_states)
