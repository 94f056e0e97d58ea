"""Reference elements as data: the 9-node quadrilateral (Q9), its 3-node edges, and the
discontinuous linear pressure space (P1-disc) of the Q9/P1 mixed element (Bathe's 9/3 element).

Q9 local node order on the reference square [-1, 1]^2:
corners 0 (-1,-1), 1 (1,-1), 2 (1,1), 3 (-1,1); mid-edges 4 (0,-1), 5 (1,0), 6 (0,1), 7 (-1,0);
centre 8 (0,0). Elements are counter-clockwise in the (r, z) plane (positive Jacobian).
Edge 3-node order: (end, middle, end) at s = -1, 0, 1.
"""

from dataclasses import dataclass

import numpy as np

from .quadrature import gauss_legendre, gauss_square

Q9_REFERENCE_NODES = np.array(
    [[-1, -1], [1, -1], [1, 1], [-1, 1], [0, -1], [1, 0], [0, 1], [-1, 0], [0, 0]], dtype=float
)
# Local nodes of the four edges, each as (end, middle, end), counter-clockwise.
Q9_EDGES = np.array([[0, 4, 1], [1, 5, 2], [2, 6, 3], [3, 7, 0]])


def lagrange_1d(s):
    """Quadratic Lagrange basis on nodes (-1, 0, 1) and derivatives, for points ``s`` (n,)."""
    s = np.asarray(s, dtype=float)
    n = np.stack([0.5 * s * (s - 1.0), 1.0 - s * s, 0.5 * s * (s + 1.0)], axis=-1)
    dn = np.stack([s - 0.5, -2.0 * s, s + 0.5], axis=-1)
    return n, dn


_IDX_1D = {-1.0: 0, 0.0: 1, 1.0: 2}


def q9_shape(points):
    """Q9 shape functions (n, 9) and reference gradients (n, 9, 2) at ``points`` (n, 2)."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    nx, dx = lagrange_1d(points[:, 0])
    ny, dy = lagrange_1d(points[:, 1])
    ix = [_IDX_1D[v] for v in Q9_REFERENCE_NODES[:, 0]]
    iy = [_IDX_1D[v] for v in Q9_REFERENCE_NODES[:, 1]]
    n = nx[:, ix] * ny[:, iy]
    dn = np.stack([dx[:, ix] * ny[:, iy], nx[:, ix] * dy[:, iy]], axis=-1)
    return n, dn


@dataclass(frozen=True)
class Q9P1:
    """Q9 displacement with a discontinuous linear pressure (1, xi, eta) per element.

    Arrays at the volume quadrature points: ``N`` (nq, 9), ``dN`` (nq, 9, 2) reference gradients,
    ``weights`` (nq,), ``P`` (nq, 3) pressure basis. Edge rule: ``edge_N`` (ne, 3), ``edge_dN``
    (ne, 3), ``edge_weights`` (ne,).
    """

    N: np.ndarray
    dN: np.ndarray
    weights: np.ndarray
    P: np.ndarray
    edge_N: np.ndarray
    edge_dN: np.ndarray
    edge_weights: np.ndarray

    nodes_per_element = 9
    pressures_per_element = 3

    @classmethod
    def make(cls, volume_order: int = 3, edge_order: int = 4) -> "Q9P1":
        pts, w = gauss_square(volume_order)
        n, dn = q9_shape(pts)
        p = np.stack([np.ones(len(pts)), pts[:, 0], pts[:, 1]], axis=1)
        s, ws = gauss_legendre(edge_order)
        en, edn = lagrange_1d(s)
        return cls(n, dn, w, p, en, edn, ws)
