"""The one home of every parameter: name, unit, default, allowed range and description.

A component declares its parameters as the fields of a frozen dataclass, each
made with :func:`spec`::

    @dataclass(frozen=True)
    class ServoGains:
        Kpp: float = spec(20.0, unit="1/s", low=0.0, low_open=True,
                          description="position loop gain")

Everything else is generated from that declaration: :func:`errors` (the range
check that ``validate()`` methods call), the FMU variable tables
(`drc_fmu.fmi.variables.Var.from_param`), the FMU documentation page, the SSP
parameter sets and the scenario checks (:func:`declared` lists the `Param`
objects of a class). No range, unit or default is written twice.

Ranges: ``low``/``high`` are the bounds, ``None`` for unbounded;
``low_open``/``high_open`` make a bound exclusive. A Real is always required
to be finite. ``choices`` restricts a String or Integer. ``size`` makes a
vector parameter whose FMI scalars are ``name[1]`` .. ``name[size]``, or
``name_<entry>`` when ``entries`` names the entries (the four-bar's
``elements = (crank, coupler, follower)`` becomes ``elements_crank`` ...).
A Real vector default becomes a fresh float array per instance; an Integer
vector default stays a tuple (immutable, so the dataclass stays hashable).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from collections.abc import Mapping
from typing import Any, Sequence

import numpy as np

_KEY = "drc_param"


@dataclass(frozen=True)
class Param:
    """One declared parameter (or vector of parameters when `size` is given).

    Parameters
    ----------
    name : str
        Name in the Python API and in the FMUs.
    default : float, int, bool, str or sequence
        Default value; its Python type sets the FMI type (bool -> Boolean,
        int -> Integer, str -> String, float -> Real).
    unit : str, optional
        A unit of `drc_fmu.fmi.variables.UNITS`; Real parameters only.
    description : str
        One line, without the unit.
    low, high : float, optional
        Allowed interval; `low_open` / `high_open` make a bound exclusive.
    choices : sequence, optional
        Allowed values of an Integer or String parameter.
    size : int, optional
        Number of entries of a vector parameter.
    entries : sequence of str, optional
        Names of the entries of a vector parameter; its scalars are then
        ``name_<entry>`` instead of ``name[i]``.
    """

    name: str
    default: Any
    unit: str | None = None
    description: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: Sequence | None = None
    size: int | None = None
    entries: Sequence[str] | None = None

    @property
    def kind(self) -> type:
        """Python type of one scalar: float, int, bool or str."""
        return kind_of(self.default[0] if self.size else self.default)

    def range_text(self) -> str:
        """The allowed values in words: ``(0, inf)``, ``[0, 1]``, ``one of 'a', 'b'``."""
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
        """Why one scalar `value` is not allowed, or None when it is."""
        if self.choices is not None:
            return None if value in self.choices else f"must be {self.range_text()}"
        kind = self.kind
        if kind is bool:
            return None if isinstance(value, (bool, np.bool_)) else "must be true or false"
        if kind is str:
            return None if isinstance(value, str) else "must be a string"
        try:
            number = float(value)
        except (TypeError, ValueError):
            return f"must be a number in {self.range_text()}"
        if not math.isfinite(number):
            bounded = self.low is not None or self.high is not None
            return "must be a finite number" + (f" in {self.range_text()}" if bounded else "")
        if kind is int and (isinstance(value, (bool, np.bool_)) or number != int(number)):
            return f"must be an integer in {self.range_text()}"
        if self.low is not None and (number < self.low or (self.low_open and number == self.low)):
            return f"must be in {self.range_text()}"
        if self.high is not None and (number > self.high or (self.high_open and number == self.high)):
            return f"must be in {self.range_text()}"
        return None

    def problem(self, value, unit_text: bool = True) -> str | None:
        """The full message for a bad `value` (scalar or vector): names the parameter, value and range."""
        unit = f" {self.unit}" if unit_text and self.unit and self.unit != "1" else ""
        if self.size is not None:
            # a tuple or list is read entry by entry, so that a bool among integers stays a bool
            values = list(value) if isinstance(value, (tuple, list)) else np.asarray(value).ravel().tolist()
            if len(values) != self.size:
                return f"{self.name} must have {self.size} entries ({self.range_text()} each), got {value!r}"
            for i, item in enumerate(values):
                item = item.item() if hasattr(item, "item") else item
                why = self.check(item)
                if why:
                    return f"{self.scalar_names()[i]} = {item!r}{unit} rejected: {why}"
            return None
        why = self.check(value)
        return None if why is None else f"{self.name} = {value!r}{unit} rejected: {why}"

    def scalar_names(self) -> list[str]:
        """FMI scalar names: ``[name]``, ``[name[1], ..., name[size]]`` or ``[name_<entry>, ...]``."""
        if self.size is None:
            return [self.name]
        if self.entries is not None:
            return [f"{self.name}_{entry}" for entry in self.entries]
        return [f"{self.name}[{i + 1}]" for i in range(self.size)]


def kind_of(sample) -> type:
    if isinstance(sample, (bool, np.bool_)):
        return bool
    if isinstance(sample, (int, np.integer)):
        return int
    if isinstance(sample, str):
        return str
    return float


def spec(default, *, unit: str | None = None, description: str = "", low: float | None = None,
         high: float | None = None, low_open: bool = False, high_open: bool = False,
         choices: Sequence | None = None, size: int | None = None, entries: Sequence[str] | None = None):
    """A dataclass field that declares a parameter (see the module docstring).

    Real vector defaults (list, tuple, array) become a ``default_factory``
    returning a fresh float array, so no two instances share one; an Integer
    vector default (a tuple of int) is kept as the tuple.
    """
    if entries is not None:
        entries = tuple(entries)
        if size is None:
            size = len(entries)
        if len(entries) != size:
            raise ValueError(f"entries {entries!r} must name each of the {size} entries")
    meta = {_KEY: dict(unit=unit, description=description, low=low, high=high, low_open=low_open,
                       high_open=high_open, choices=tuple(choices) if choices is not None else None,
                       size=size, entries=entries)}
    if isinstance(default, tuple) and default and all(kind_of(x) is int for x in default):
        return dataclasses.field(default=default, metadata=meta)
    if isinstance(default, (list, tuple, np.ndarray)):
        frozen = tuple(default)
        return dataclasses.field(default_factory=lambda: np.array(frozen, dtype=float), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def declared(cls_or_instance) -> tuple[Param, ...]:
    """The `Param` of every `spec` field of a dataclass, in field order.

    Defaults come from the class; pass an instance to get its current values
    as the defaults (what an FMU built from that instance starts with).
    """
    out = []
    instance = None if isinstance(cls_or_instance, type) else cls_or_instance
    for f in dataclasses.fields(cls_or_instance):
        meta = f.metadata.get(_KEY)
        if meta is None:
            continue
        if instance is not None:
            value = getattr(instance, f.name)
        elif f.default is not dataclasses.MISSING:
            value = f.default
        else:
            value = f.default_factory()
        if isinstance(value, np.ndarray):
            value = [float(x) for x in value]
        out.append(Param(name=f.name, default=value, **meta))
    return tuple(out)


def errors(instance) -> list[str]:
    """Every declared parameter of `instance` that is outside its allowed range, one message each."""
    problems = []
    for param in declared(type(instance)):
        why = param.problem(getattr(instance, param.name))
        if why:
            problems.append(why)
    return problems


def check(instance):
    """Raise ValueError listing every declared parameter of `instance` outside its range; return it."""
    problems = errors(instance)
    if problems:
        raise ValueError("; ".join(problems))
    return instance


def table(cls) -> dict[str, Param]:
    """``{name: Param}`` of a declaring dataclass."""
    return {p.name: p for p in declared(cls)}


def scalars(instance) -> dict[str, Any]:
    """``{FMI scalar name: value}`` of every declared parameter of `instance` (vectors expanded).

    The one implementation of the scalar naming of `Param.scalar_names`
    (``name[i]`` or ``name_<entry>``), for FMU start values and SSP sets.
    """
    out: dict[str, Any] = {}
    for param in declared(type(instance)):
        value = getattr(instance, param.name)
        if param.size is None:
            out[param.name] = value.item() if hasattr(value, "item") else value
        else:
            for scalar, item in zip(param.scalar_names(), list(value)):
                out[scalar] = item.item() if hasattr(item, "item") else item
    return out


def from_scalars(cls, values: Mapping[str, Any], **overrides):
    """An instance of the declaring dataclass `cls` from ``{scalar name: value}`` (the inverse of `scalars`).

    Scalars missing from `values` take the declared default; `overrides`
    (field name -> value) win over both. Each scalar is converted to the
    declared kind (so an FMU's Integer ``elements_crank`` becomes an int
    entry of the ``elements`` tuple). Not validated: call ``check`` on it.
    """
    fields = {}
    for param in declared(cls):
        if param.name in overrides:
            continue
        if param.size is None:
            if param.name in values:
                fields[param.name] = param.kind(values[param.name])
            continue
        names = param.scalar_names()
        if any(name in values for name in names):
            entries = [param.kind(values[name]) if name in values else default
                       for name, default in zip(names, param.default)]
            fields[param.name] = tuple(entries) if param.kind is int else np.array(entries, dtype=float)
    fields.update(overrides)
    return cls(**fields)

