"""Smooth functions of axisymmetric symmetric tensors: 3x3 matrices with the block structure
[[a, b, 0], [b, c, 0], [0, 0, t]] (the (r, z) block and the hoop entry).

The logarithm and exponential use closed forms of the 2x2 block whose divided differences are
written as series near equal eigenvalues, so values and derivatives stay finite at the
undeformed state (where jnp.linalg.eigh's derivative would be singular).
"""

import jax.numpy as jnp

EYE = jnp.eye(3)


def dev(A):
    """Deviatoric part A - tr(A)/3 I."""
    return A - jnp.trace(A) / 3.0 * EYE


def ddot(A, B):
    """A : B."""
    return jnp.sum(A * B)


def _safe(q, small, series, exact):
    """series(q) for q < small, exact(q) otherwise, with a finite derivative on both sides."""
    q_safe = jnp.where(q < small, small, q)
    return jnp.where(q < small, series(q), exact(q_safe))


def _block(A):
    return A[0, 0], A[1, 1], A[0, 1], A[2, 2]


def _assemble(m_iso, coeff, A, hoop):
    """m_iso I2 + coeff (A2 - m I2) in the block, ``hoop`` in the (2, 2) slot."""
    a, c, b, _ = _block(A)
    m = 0.5 * (a + c)
    blk = jnp.array([[m_iso + coeff * (a - m), coeff * b], [coeff * b, m_iso + coeff * (c - m)]])
    out = jnp.zeros((3, 3), A.dtype)
    return out.at[:2, :2].set(blk).at[2, 2].set(hoop)


def log_axisymmetric(B):
    """Matrix logarithm of a symmetric positive-definite axisymmetric tensor."""
    a, c, b, t = _block(B)
    m = 0.5 * (a + c)
    q = (0.5 * (a - c)) ** 2 + b * b  # squared half-gap of the eigenvalues
    s2 = q / (m * m)
    # log(m + d) - log(m - d) = 2 atanh(d/m); coefficient atanh(s)/(s m), s = d/m.
    g = _safe(s2, 1e-6, lambda x: 1.0 + x / 3.0 + x * x / 5.0, lambda x: jnp.arctanh(jnp.sqrt(x)) / jnp.sqrt(x))
    return _assemble(0.5 * jnp.log(m * m - q), g / m, B, jnp.log(t))


def exp_axisymmetric(M):
    """Matrix exponential of a symmetric axisymmetric tensor."""
    a, c, b, t = _block(M)
    m = 0.5 * (a + c)
    q = (0.5 * (a - c)) ** 2 + b * b
    cosh = _safe(q, 1e-8, lambda x: 1.0 + x / 2.0 + x * x / 24.0, lambda x: jnp.cosh(jnp.sqrt(x)))
    sinhc = _safe(q, 1e-8, lambda x: 1.0 + x / 6.0 + x * x / 120.0, lambda x: jnp.sinh(jnp.sqrt(x)) / jnp.sqrt(x))
    em = jnp.exp(m)
    return _assemble(em * cosh, em * sinhc, M, jnp.exp(t))


def det3(A):
    """Determinant of a 3x3 matrix by cofactors (cheaper and smoother under autodiff than an
    LU factorisation for tiny matrices)."""
    return (
        A[..., 0, 0] * (A[..., 1, 1] * A[..., 2, 2] - A[..., 1, 2] * A[..., 2, 1])
        - A[..., 0, 1] * (A[..., 1, 0] * A[..., 2, 2] - A[..., 1, 2] * A[..., 2, 0])
        + A[..., 0, 2] * (A[..., 1, 0] * A[..., 2, 1] - A[..., 1, 1] * A[..., 2, 0])
    )


def det2(A):
    """Determinant of (..., 2, 2) matrices."""
    return A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] * A[..., 1, 0]


def inv2(A):
    """Inverse of (..., 2, 2) matrices."""
    d = det2(A)[..., None, None]
    adj = jnp.stack(
        [jnp.stack([A[..., 1, 1], -A[..., 0, 1]], -1), jnp.stack([-A[..., 1, 0], A[..., 0, 0]], -1)], -2
    )
    return adj / d


def inv3(A):
    """Inverse of a 3x3 matrix by the adjugate."""
    cof = jnp.array(
        [
            [A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1], A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2], A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]],
            [A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2], A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0], A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]],
            [A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0], A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1], A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]],
        ]
    )
    return cof / det3(A)
