"""FMI variables as data: `Var`, the unit table, and what they add to modelDescription.xml.

A `Var` is a declared `drc_fmu.params.Param` with a causality: an FMU's
parameters come from the dataclass declarations (`parameter_vars`), so the
name, unit, start, range and description of a parameter are written once.
No FMI import here: the FMU scripts' variable tables can be read (for the
documentation page, for checks) without pythonfmu.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence
from xml.etree.ElementTree import Element, SubElement

from ..params import Param, declared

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

@dataclass(frozen=True, init=False)
class Var(Param):
    """One FMI variable (or an array of them when `size` is given): a `Param` with a causality.

    Parameters are made from their declaration, ``Var.from_param(param)``
    (`parameter_vars` does a whole dataclass); inputs and outputs, which no
    dataclass declares, are written as ``Var(name, causality, start, unit=...,
    description=..., low=..., high=...)``. Every attribute of `Param` (name,
    default, unit, description, low, high, low_open, high_open, choices,
    size, entries; kind, range_text(), check(), problem(), scalar_names())
    is there, with ``start`` the FMI name of ``default``.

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

    causality: str = "parameter"

    def __init__(self, name: str, causality: str, start: Any = None, unit: str | None = None,
                 description: str = "", low: float | None = None, high: float | None = None,
                 low_open: bool = False, high_open: bool = False, choices: Sequence | None = None,
                 size: int | None = None, entries: Sequence[str] | None = None, *, default: Any = None):
        if causality not in CAUSALITIES:
            raise ValueError(f"causality = {causality!r} must be one of {', '.join(CAUSALITIES)}")
        if start is None:
            start = default
        if start is None:
            raise TypeError(f"Var {name!r} needs a start value")
        values = dict(name=name, default=start, unit=unit, description=description, low=low, high=high,
                      low_open=low_open, high_open=high_open,
                      choices=tuple(choices) if choices is not None else None, size=size,
                      entries=tuple(entries) if entries is not None else None, causality=causality)
        for key, value in values.items():
            object.__setattr__(self, key, value)

    @property
    def start(self) -> Any:
        """The FMI start value (the declared default)."""
        return self.default

    @classmethod
    def from_param(cls, param: Param, causality: str = "parameter") -> "Var":
        """The FMI variable of a declared parameter: same name, unit, default, range and description."""
        return cls(param.name, causality, param.default, unit=param.unit, description=param.description,
                   low=param.low, high=param.high, low_open=param.low_open, high_open=param.high_open,
                   choices=param.choices, size=param.size, entries=param.entries)

    def entry_vars(self) -> tuple["Var", ...]:
        """A vector with named entries as one scalar Var per entry (``elements_crank``, ...); else ``(self,)``."""
        if self.entries is None:
            return (self,)
        description = self.description
        return tuple(Var(scalar, self.causality, value, unit=self.unit,
                         description=f"{description} ({entry})" if description else entry,
                         low=self.low, high=self.high, low_open=self.low_open, high_open=self.high_open,
                         choices=self.choices)
                     for scalar, entry, value in zip(self.scalar_names(), self.entries, self.default))


CAUSALITIES = ("input", "output", "parameter")


def parameter_vars(*sources) -> tuple[Var, ...]:
    """The FMU parameters of declaring dataclasses (classes or instances: then their values are the starts).

    A vector with named entries becomes one scalar variable per entry
    (`Var.entry_vars`), so ``FourBarParams.elements`` is the three Integers
    ``elements_crank``, ``elements_coupler``, ``elements_follower``;
    `drc_fmu.params.from_scalars` reads them back.
    """
    return tuple(scalar for source in sources for param in declared(source)
                 for scalar in Var.from_param(param).entry_vars())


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
