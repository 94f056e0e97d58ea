"""Calibration of jaxcell models against measured force curves (data models, losses,
optimisers, uncertainty). Not implemented yet: see the calibration issue."""
