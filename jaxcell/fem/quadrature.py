"""Gauss-Legendre quadrature on [-1, 1] and on the reference square."""

import numpy as np


def gauss_legendre(n: int):
    """Points and weights of the ``n``-point Gauss-Legendre rule on [-1, 1]."""
    return np.polynomial.legendre.leggauss(n)


def gauss_square(n: int):
    """Tensor-product ``n x n`` Gauss rule on [-1, 1]^2: points (n*n, 2) as (xi, eta), weights."""
    x, w = gauss_legendre(n)
    xi, eta = np.meshgrid(x, x, indexing="ij")
    wq = np.outer(w, w)
    return np.stack([xi.ravel(), eta.ravel()], axis=1), wq.ravel()
