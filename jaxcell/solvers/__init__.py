"""Sparse linear solves, Newton's method inside jit, implicit differentiation of roots."""

from .linear import KLU, AbstractLinearSolver, AutoLinearSolver, SuperLU
from .newton import RESULTS, Newton, SolverError, at_root, continuation_solve, newton_iterate, root_solve

__all__ = ["AutoLinearSolver", "KLU", "SuperLU", "AbstractLinearSolver", "RESULTS", "Newton", "SolverError", "newton_iterate", "root_solve", "at_root", "continuation_solve"]
