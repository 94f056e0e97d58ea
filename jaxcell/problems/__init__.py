"""Problems built from parameters: static contact/tension solves, and later the experiments."""

from .static import StaticProblem, StaticSolution, solve_static

__all__ = ["StaticProblem", "StaticSolution", "solve_static"]
