"""Axisymmetric Q9 meshes in the (r, z) plane, um: container, generators, quality checks, I/O."""

from .io import from_meshio, read_mesh, to_meshio, write_mesh
from .quality import (
    MeshQualityError,
    QualityReport,
    aspect_ratios,
    check_quality,
    element_areas,
    element_jacobians,
    jacobian_ratios,
    nodal_jacobians,
    quality_report,
)
from .structured import Mesh, graded_edges, half_disc, rectangle, tensor_grid

__all__ = [
    "Mesh",
    "MeshQualityError",
    "QualityReport",
    "aspect_ratios",
    "check_quality",
    "element_areas",
    "element_jacobians",
    "from_meshio",
    "graded_edges",
    "half_disc",
    "tensor_grid",
    "jacobian_ratios",
    "nodal_jacobians",
    "quality_report",
    "read_mesh",
    "rectangle",
    "to_meshio",
    "write_mesh",
]
