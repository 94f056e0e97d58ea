"""Constitutive models: strain-energy densities and incremental potentials written once, pointwise."""

from .hyperelastic import AbstractMaterial, MooneyRivlin, NeoHookean, bulk_compliance
from .viscoelastic import GeneralizedMaxwell, maxwell, newtonian, prony, standard_solid

__all__ = [
    "AbstractMaterial",
    "GeneralizedMaxwell",
    "MooneyRivlin",
    "NeoHookean",
    "bulk_compliance",
    "maxwell",
    "newtonian",
    "prony",
    "standard_solid",
]
