"""The contact potential: one-sided, and with smoothing C2 with zero force at zero gap."""

import jax
import jax.numpy as jnp
import pytest

from jaxcell.fem.forms import penalty_energy

K = 1e4


def test_plain_penalty_is_one_sided_quadratic():
    assert float(penalty_energy(jnp.asarray(0.1), K)) == 0.0
    assert float(penalty_energy(jnp.asarray(-0.01), K)) == pytest.approx(0.5 * K * 1e-4)
    force = jax.grad(penalty_energy)(jnp.asarray(-0.01), K)
    assert float(force) == pytest.approx(-K * 0.01)


@pytest.mark.parametrize("eps", [1e-3, 1e-5])
def test_smoothed_penalty_is_c2_and_force_free_at_contact(eps):
    f = lambda g: penalty_energy(g, K, eps)  # noqa: E731
    d1, d2 = jax.grad(f), jax.grad(jax.grad(f))
    for g0 in (0.0, -eps):  # the two joints
        for fn, scale in ((f, K * eps * eps), (d1, K * eps), (d2, K)):
            lo, hi = float(fn(jnp.asarray(g0 - 1e-9 * eps))), float(fn(jnp.asarray(g0 + 1e-9 * eps)))
            assert abs(lo - hi) < 1e-6 * scale
    assert float(d1(jnp.asarray(0.0))) == 0.0
    # deep in contact it is the plain penalty shifted by eps/2
    g = -50 * eps
    assert float(d1(jnp.asarray(g))) == pytest.approx(-K * (-g - 0.5 * eps), rel=1e-12)
