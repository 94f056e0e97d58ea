"""Constitutive models: strain-energy densities written once, pointwise."""

from .hyperelastic import AbstractMaterial, MooneyRivlin, NeoHookean, bulk_compliance

__all__ = ["AbstractMaterial", "MooneyRivlin", "NeoHookean", "bulk_compliance"]
