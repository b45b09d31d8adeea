"""The plant: the flexible four-bar with its P-PI servo drive, integrators and a Radau reference."""

from .model import DEFAULT_Q_E, MODELS, OUTPUTS, Plant

__all__ = ["DEFAULT_Q_E", "MODELS", "OUTPUTS", "Plant"]
