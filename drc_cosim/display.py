"""How a signal's value is written in a message an engineer reads (test failures, reference reports).

One rule, also the paper tables' and figures': a strain (an FMU variable of unit
"1" whose name says strain) is shown in microstrain, :data:`STRAIN_UNIT`; an
angle of unit "rad" in rad; everything else in its FMU unit. Four significant digits.
"""

from __future__ import annotations

STRAIN_UNIT = "µε"
"""How strain is written in every message, table and figure: microstrain."""
STRAIN_SCALE = 1e6
"""Strain [1] -> :data:`STRAIN_UNIT`."""

__all__ = ["display_unit", "quantity", "parse_unit"]

# display unit -> factor from SI; what a test may give its limits in
UNITS = {STRAIN_UNIT: 1.0 / STRAIN_SCALE, "ue": 1.0 / STRAIN_SCALE, "mrad": 1e-3, "µrad": 1e-6, "rad": 1.0,
         "deg": 3.141592653589793 / 180.0, "s": 1.0, "ms": 1e-3, "N m": 1.0, "N.m": 1.0, "1": 1.0}


def display_unit(signal: str, unit: str | None) -> tuple[str, float]:
    """(unit label, factor SI -> label) for `signal` with FMU unit `unit`."""
    if (unit in (None, "", "1")) and "strain" in signal.rsplit(".", 1)[-1]:
        return STRAIN_UNIT, STRAIN_SCALE
    return (unit or ""), 1.0


def parse_unit(unit: str) -> float:
    """Factor display unit -> SI for a limit given in `unit` ("µε", "mrad", "s", ...)."""
    try:
        return UNITS[unit]
    except KeyError:
        raise ValueError(f"unit {unit!r}: must be one of {', '.join(UNITS)}") from None


def quantity(value: float, signal: str, unit: str | None) -> str:
    """`value` [SI] of `signal` written in its display unit, e.g. ``"12.3 µε"``."""
    label, scale = display_unit(signal, unit)
    return f"{value * scale:.4g} {label}".rstrip()
