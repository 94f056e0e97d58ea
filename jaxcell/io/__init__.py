"""File formats at the edge of jaxcell (never imported by the core): mesh and field export."""

from .vtk import export_cell_state, write_fields

__all__ = ["export_cell_state", "write_fields"]
