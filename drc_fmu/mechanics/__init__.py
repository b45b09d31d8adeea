"""Mechanics of the flexible four-bar: beam elements, kinematics, the ERLS model and its parameters."""
