"""Sparse direct linear solves on a fixed pattern."""

import abc

import equinox as eqx
import jax


class AbstractLinearSolver(eqx.Module):
    """Solves A x = b for A given by the values of a ``SparsityPattern``."""

    @abc.abstractmethod
    def solve(self, pattern, values, b):
        """x with A x = b; linear in ``b`` and transposable (so reverse mode works)."""


class KLU(AbstractLinearSolver):
    """KLU sparse LU through XLA's foreign-function interface (klujax): jit, vmap, and a
    transpose rule for reverse-mode differentiation of the solution in ``b``."""

    def solve(self, pattern, values, b):
        import klujax

        return klujax.solve(pattern.rows, pattern.cols, jax.lax.stop_gradient(values), b)
