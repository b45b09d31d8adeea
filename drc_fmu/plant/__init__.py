"""The plant: the flexible four-bar with its P-PI servo drive, integrators and a Radau reference."""

from .model import INPUTS, MODELS, OUTPUTS, Plant, PlantOptions

__all__ = ["INPUTS", "MODELS", "OUTPUTS", "Plant", "PlantOptions"]
