"""FMI variables as data: `Var`, the unit table, and what they add to modelDescription.xml.

No FMI import here: the FMU scripts' variable tables can be read (for the
documentation page, for checks) without pythonfmu.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence
from xml.etree.ElementTree import Element, SubElement

import numpy as np

# SI base-unit exponents of every unit the project's FMUs use (FMI 2.0 UnitDefinitions).
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "1/s": {"s": -1},
    "s": {"s": 1},
    "m": {"m": 1},
    "m2": {"m": 2},
    "m/s2": {"m": 1, "s": -2},
    "kg": {"kg": 1},
    "kg/m3": {"kg": 1, "m": -3},
    "kg.m": {"kg": 1, "m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m2": {"kg": 1, "m": 3, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}

@dataclass(frozen=True)
class Var:
    """One FMI variable, or an array of them when `size` is given.

    Parameters
    ----------
    name : str
        FMI name; with `size` the scalars are ``name[1]`` .. ``name[size]``.
    causality : {"input", "output", "parameter"}
    start : float, int, bool, str or sequence
        Start value; its Python type sets the FMI type (bool -> Boolean,
        int -> Integer, str -> String, float -> Real).
    unit : str, optional
        A key of `UNITS`; Real variables only.
    low, high : float, optional
        Allowed range; `low_open` / `high_open` make a bound exclusive.
        Reals are always required to be finite.
    choices : sequence, optional
        Allowed values of an Integer or String variable.
    """

    name: str
    causality: str
    start: Any
    unit: str | None = None
    description: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: Sequence | None = None
    size: int | None = None

    @property
    def kind(self) -> type:
        return _kind_of(self.start[0] if self.size else self.start)

    def range_text(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind is bool:
            return "true or false"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if self.low is None or self.low_open else "["
        right = ")" if self.high is None or self.high_open else "]"
        return f"{left}{lo}, {hi}{right}"

    def check(self, value) -> str | None:
        """Return why `value` is not allowed, or None when it is."""
        if self.choices is not None and value not in self.choices:
            return f"must be {self.range_text()}"
        if self.kind in (float, int):
            if self.kind is float and not math.isfinite(value):
                bounded = self.low is not None or self.high is not None
                return "must be a finite number" + (f" in {self.range_text()}" if bounded else "")
            if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
                return f"must be in {self.range_text()}"
            if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
                return f"must be in {self.range_text()}"
        return None

    def scalar_names(self) -> list[str]:
        if self.size is None:
            return [self.name]
        return [f"{self.name}[{i + 1}]" for i in range(self.size)]


def _kind_of(sample) -> type:
    if isinstance(sample, (bool, np.bool_)):
        return bool
    if isinstance(sample, (int, np.integer)):
        return int
    if isinstance(sample, str):
        return str
    return float


def _unit_definitions(units: set[str]):
    node = Element("UnitDefinitions")
    for name in sorted(units):
        unit = SubElement(node, "Unit", {"name": name})
        SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
    return node


def annotate_model_description(root, variables):
    """Add units (and their UnitDefinitions) and inclusive ranges to pythonfmu's modelDescription tree."""
    by_name = {scalar: var for var in variables for scalar in var.scalar_names()}
    used = set()
    for node in root.iter("ScalarVariable"):
        var = by_name[node.get("name")]
        typed = node.find("Real")
        if typed is None:
            typed = node.find("Integer")
        if typed is None:
            continue
        if var.unit and typed.tag == "Real":
            typed.set("unit", var.unit)
            used.add(var.unit)
        if var.low is not None and not var.low_open:
            typed.set("min", f"{var.low:.16g}")
        if var.high is not None and not var.high_open:
            typed.set("max", f"{var.high:.16g}")
    if used:
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, _unit_definitions(used))
    return root
