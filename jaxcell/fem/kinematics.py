"""Axisymmetric kinematics in (r, z): the one place where the 2*pi*r weight and the hoop
stretch are written.

A material point at reference radius R moves to current radius r; its hoop stretch is r / R.
The deformation gradient in the (r, z, theta) basis is

    F = [[dr/dR, dr/dZ, 0], [dz/dR, dz/dZ, 0], [0, 0, r/R]].
"""

import jax.numpy as jnp

TWO_PI = 2.0 * jnp.pi


def ring_measure(r):
    """Circumference 2*pi*r (um) of the ring swept by a meridian point at radius ``r`` (um).

    Volumes of revolution are ``ring_measure(R) dA`` and surface areas ``ring_measure(r) ds``.
    """
    return TWO_PI * r


def hoop_stretch(r_current, r_reference):
    """Hoop stretch r / R of the ring of a material point at reference radius R > 0 (um)."""
    return r_current / r_reference


def deformation_gradient(grad_x, r_current, r_reference):
    """3x3 axisymmetric deformation gradient from the in-plane gradient of the current position.

    grad_x: (2, 2) d(r, z)/d(R, Z); r_current, r_reference: radii (um) at the point (R > 0).
    """
    hoop = hoop_stretch(r_current, r_reference)
    top = jnp.concatenate([grad_x, jnp.zeros((2, 1), grad_x.dtype)], axis=1)
    bottom = jnp.stack([0.0 * hoop, 0.0 * hoop, hoop])[None, :]
    return jnp.concatenate([top, bottom], axis=0)
