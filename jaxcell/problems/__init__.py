"""Problems built from parameters: static contact/tension solves, and later the experiments."""

from .compression import CompressionResult, compress_between_plates, plate_compression_problem
from .static import StaticProblem, StaticSolution, solve_static

__all__ = [
    "CompressionResult",
    "StaticProblem",
    "StaticSolution",
    "compress_between_plates",
    "plate_compression_problem",
    "solve_static",
]
