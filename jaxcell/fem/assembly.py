"""Sparse assembly with a fixed pattern, computed once per mesh (numpy, outside jit).

Global unknowns: nodal displacements (2 per node: u_r, u_z, node-major), then the element
pressures (3 per element). Element matrices (21 x 21) and edge matrices (6 x 6) are scattered
into one coordinate list whose duplicates are summed by ``segment_sum`` into the unique,
row-major sorted entries ``rows, cols``. The global tangent is never formed densely.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def element_dofs(elements: np.ndarray, n_nodes: int) -> np.ndarray:
    """(n_el, 21) global dof numbers of each element: 18 displacements then 3 pressures."""
    n_el = elements.shape[0]
    disp = np.stack([2 * elements, 2 * elements + 1], axis=-1).reshape(n_el, 18)
    pres = 2 * n_nodes + 3 * np.arange(n_el)[:, None] + np.arange(3)[None, :]
    return np.concatenate([disp, pres], axis=1).astype(np.int64)


def edge_dofs(edges: np.ndarray) -> np.ndarray:
    """(n_b, 6) displacement dof numbers of each 3-node edge."""
    return np.stack([2 * edges, 2 * edges + 1], axis=-1).reshape(edges.shape[0], 6).astype(np.int64)


class SparsityPattern(eqx.Module):
    """Fixed sparse pattern of the tangent; integer arrays are leaves (passed to jit as args)."""

    rows: jax.Array
    cols: jax.Array
    row_ptr: jax.Array  # (n_dofs + 1,) CSR row pointers of the sorted entries
    element_scatter: jax.Array  # (n_el*21*21,) position of each element entry in rows/cols
    edge_scatter: jax.Array  # (n_b*6*6,)
    dirichlet_row: jax.Array  # (nnz,) bool: entry lies in a Dirichlet row
    dirichlet_diag: jax.Array  # (nnz,) float: 1 on the diagonal of Dirichlet rows
    n_dofs: int = eqx.field(static=True)

    @property
    def nnz(self) -> int:
        return self.rows.shape[0]

    @classmethod
    def build(cls, elem_dofs: np.ndarray, bnd_dofs: np.ndarray, n_dofs: int, dirichlet: np.ndarray):
        er = np.repeat(elem_dofs[:, :, None], elem_dofs.shape[1], axis=2).ravel()
        ec = np.repeat(elem_dofs[:, None, :], elem_dofs.shape[1], axis=1).ravel()
        br = np.repeat(bnd_dofs[:, :, None], bnd_dofs.shape[1], axis=2).ravel()
        bc = np.repeat(bnd_dofs[:, None, :], bnd_dofs.shape[1], axis=1).ravel()
        keys = np.concatenate([er * n_dofs + ec, br * n_dofs + bc])
        unique, inverse = np.unique(keys, return_inverse=True)
        rows, cols = unique // n_dofs, unique % n_dofs
        is_dir = np.zeros(n_dofs, bool)
        is_dir[np.asarray(dirichlet, dtype=np.int64)] = True
        dir_row = is_dir[rows]
        diag = (dir_row & (rows == cols)).astype(float)
        n_e = er.size
        return cls(
            rows=jnp.asarray(rows, jnp.int32),
            cols=jnp.asarray(cols, jnp.int32),
            row_ptr=jnp.asarray(np.searchsorted(rows, np.arange(n_dofs + 1)), jnp.int32),
            element_scatter=jnp.asarray(inverse[:n_e], jnp.int32),
            edge_scatter=jnp.asarray(inverse[n_e:], jnp.int32),
            dirichlet_row=jnp.asarray(dir_row),
            dirichlet_diag=jnp.asarray(diag),
            n_dofs=int(n_dofs),
        )

    def assemble(self, element_matrices, edge_matrices):
        """Summed values (nnz,) from (n_el, 21, 21) and (n_b, 6, 6) local matrices, with the
        Dirichlet rows replaced by identity rows (columns kept: the exact Jacobian of the
        residual whose Dirichlet rows read u - u_prescribed)."""
        contributions = jnp.concatenate([element_matrices.ravel(), edge_matrices.ravel()])
        index = jnp.concatenate([self.element_scatter, self.edge_scatter])
        values = jax.ops.segment_sum(contributions, index, num_segments=self.nnz)
        return jnp.where(self.dirichlet_row, 0.0, values) + self.dirichlet_diag

    def matvec(self, values, x):
        """Sparse product A x for the pattern's values (used in tests and diagnostics)."""
        return jax.ops.segment_sum(values * x[self.cols], self.rows, num_segments=self.n_dofs)

    def to_scipy(self, values):
        """The matrix as a scipy CSR matrix (host side, for tests and benchmarks)."""
        import scipy.sparse as sp

        return sp.csr_matrix(
            (np.asarray(values), (np.asarray(self.rows), np.asarray(self.cols))),
            shape=(self.n_dofs, self.n_dofs),
        )
