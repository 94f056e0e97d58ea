"""Sparse direct linear solves on a fixed pattern."""

import abc

import equinox as eqx
import jax
import numpy as np


def xla_runtime_failure(exc: BaseException) -> bool:
    """Whether ``exc`` is a failure raised while XLA ran a compiled program (a host callback or
    a foreign function such as a sparse factorisation that raised), not an error in tracing
    it: an ``XlaRuntimeError``, or the ``ValueError`` with an XLA status that a callback
    failing during dispatch becomes."""
    if isinstance(exc, jax.errors.JaxRuntimeError):
        return True
    return isinstance(exc, ValueError) and str(exc).startswith(("INTERNAL:", "INVALID_ARGUMENT:"))


def xla_failure_reason(exc: BaseException) -> str:
    """One line saying why XLA's run failed: the last line of its message (a host callback's
    message ends with the exception it raised, after the traceback)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[-1] if lines else type(exc).__name__


def run_compiled(fn):
    """``(fn(), "")``, or ``(None, why)`` when XLA's run of the compiled work in ``fn`` failed
    (``xla_runtime_failure``; the sparse factorisations raise on a singular matrix rather than
    returning a result code). Other errors propagate. ``fn`` should bring its results to the
    host (``np.asarray``), so that a failure of the asynchronous dispatch surfaces inside it."""
    try:
        return fn(), ""
    except Exception as exc:
        if not xla_runtime_failure(exc):
            raise
        return None, xla_failure_reason(exc)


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


def _superlu_host(row_ptr, cols, values, b, transpose):
    """Host-side SuperLU solve. The pattern is row-major (CSR of A), which is the CSC of A^T,
    so A^T is factorised without any conversion and A x = b is its transposed solve."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    n = row_ptr.shape[0] - 1
    a_t = sp.csc_matrix((np.asarray(values), np.asarray(cols), np.asarray(row_ptr)), shape=(n, n))
    lu = sla.splu(a_t, permc_spec="COLAMD")
    return lu.solve(np.asarray(b, dtype=np.float64), trans="N" if transpose else "T")


class SuperLU(AbstractLinearSolver):
    """scipy's SuperLU (COLAMD ordering) through ``jax.pure_callback``, wrapped in
    ``lax.custom_linear_solve`` so that the solve is linear and transposable in ``b``.
    The fastest direct solve on 2 CPU cores for these saddle-point systems; vmapped calls
    run sequentially."""

    def solve(self, pattern, values, b):
        values = jax.lax.stop_gradient(values)
        shape = jax.ShapeDtypeStruct(b.shape, b.dtype)

        def call(rhs, transpose):
            return jax.pure_callback(
                lambda rp, c, v, r: _superlu_host(rp, c, v, r, transpose).astype(r.dtype),
                shape,
                pattern.row_ptr,
                pattern.cols,
                values,
                rhs,
                vmap_method="sequential",
            )

        return jax.lax.custom_linear_solve(
            lambda v: pattern.matvec(values, v),
            b,
            solve=lambda _, rhs: call(rhs, False),
            transpose_solve=lambda _, rhs: call(rhs, True),
        )


class AutoLinearSolver(AbstractLinearSolver):
    """KLU below ``threshold`` unknowns, SuperLU above (measured on 2 CPU cores: equal near
    1,000 unknowns, SuperLU 3-5 times faster from 3,600 on). KLU programs also go into JAX's
    persistent compilation cache, which refuses programs with host callbacks (SuperLU)."""

    threshold: int = eqx.field(static=True, default=1500)

    def solve(self, pattern, values, b):
        solver = KLU() if pattern.n_dofs < self.threshold else SuperLU()
        return solver.solve(pattern, values, b)
