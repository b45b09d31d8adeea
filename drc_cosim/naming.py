"""How a scenario names things, for both masters and the SSP export: one implementation.

- A signal is ``"component.variable"``; the variable part may itself contain dots
  (``"plant.gauge.x"`` is variable ``gauge.x`` of ``plant``).
- A start value given as a list for ``x`` fills the FMU's scalars ``x[1]..x[n]`` (FMI 2.0
  has no arrays; exporters flatten a vector ``x`` to ``x[1]``, ``x[2]``, ...). The list must
  have exactly n entries, so a vector that grew or shrank in the FMU is noticed.
- ``record`` is ``"*"`` (every input and output of every component, in component order,
  each in modelDescription order), ``"comp.*"`` (that component's inputs and outputs), or
  a list mixing those with single ``"comp.var"`` names; duplicates are dropped.

Everything here works on plain mappings ``{variable name: description}``, so FMPy's
ScalarVariables, libcosim's variable records and SSP connectors all go through it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from .errors import CosimError, UnknownNameError, suggest

__all__ = ["split_name", "connection_pairs", "wire", "scalar_values", "expand_start", "record_names"]


def split_name(ref: str) -> tuple[str, str]:
    """("comp", "var") from "comp.var"; CosimError when `ref` is not of that form."""
    comp, dot, var = str(ref).partition(".")
    if not dot or not comp or not var:
        raise CosimError(f"{ref!r} is not of the form 'component.variable'")
    return comp, var


def connection_pairs(connections) -> list[tuple[str, str]]:
    """``[(source, target), ...]`` from a connection table.

    `connections` is a scenario's ``[connections]`` mapping ``"comp.output" -> "comp.input"``
    (or a list of inputs: one output may drive several), or already a sequence of pairs.
    """
    if isinstance(connections, Mapping):
        pairs = []
        for src, dsts in connections.items():
            for dst in [dsts] if isinstance(dsts, str) else dsts:
                pairs.append((src, dst))
        return pairs
    return [(src, dst) for src, dst in connections]


def wire(connections, outputs: Mapping[str, Sequence[str]], inputs: Mapping[str, Sequence[str]],
         extra: Sequence[tuple[str, str]] = ()) -> dict[tuple[str, str], tuple[str, str] | str]:
    """Check a connection table against the components' signals; map each driven input to its source.

    The one wiring check of the package: Python blocks, FMUs and linear blocks all go through
    it, so a misspelt name gets the same message everywhere.

    Parameters
    ----------
    connections : mapping or sequence of pairs
        See :func:`connection_pairs`.
    outputs, inputs : mapping
        Component name -> its output (input) signal names.
    extra : sequence of (target, what)
        Inputs driven by something else than a connection (an exogenous signal), checked
        the same way; their source is the string `what`.

    Returns
    -------
    dict
        ``(comp, input) -> (comp, output)`` for every connected input, ``-> what`` for `extra`.

    Raises
    ------
    UnknownNameError
        A component or signal that does not exist (with suggestions).
    CosimError
        An input driven twice.
    """
    sources: dict[tuple[str, str], tuple[str, str] | str] = {}

    def check(ref: str, table: Mapping[str, Sequence[str]], kind: str, what: str) -> tuple[str, str]:
        comp, var = split_name(ref)
        if comp not in table:
            raise UnknownNameError(f"{what}: no component {comp!r}." + suggest(comp, table, "components"))
        if var not in table[comp]:
            raise UnknownNameError(f"{what}: {comp} has no {kind} {var!r}."
                                   + suggest(var, table[comp], f"{kind}s of {comp}"))
        return comp, var

    def drive(target: tuple[str, str], source, what: str) -> None:
        if target in sources:
            first = sources[target]
            first = ".".join(first) if isinstance(first, tuple) else first
            raise CosimError(f"{what}: input {'.'.join(target)} is driven twice ({first} and "
                             f"{'.'.join(source) if isinstance(source, tuple) else source})")
        sources[target] = source

    for src, dst in connection_pairs(connections):
        what = f"connection {src} -> {dst}"
        source = check(src, outputs, "output", what)
        drive(check(dst, inputs, "input", what), source, what)
    for dst, what in extra:
        drive(check(dst, inputs, "input", what), what, what)
    return sources


def _is_vector(value) -> bool:
    return isinstance(value, (list, tuple, np.ndarray))


def scalar_values(name: str, value, variables: Mapping, component: str = "") -> list[tuple[str, object]]:
    """The (scalar name, value) pairs that set `name` = `value` on an FMU with `variables`.

    A scalar name passes through unchanged (its existence is the caller's check, which
    knows the causality rules); a list for a vector ``x`` becomes ``x[1]..x[n]``.

    Raises
    ------
    UnknownNameError
        A list for a name that is neither a variable nor a vector (with suggestions).
    CosimError
        A list whose length is not the vector's size.
    """
    if not _is_vector(value) or name in variables:
        return [(name, value)]
    values = list(np.asarray(value).tolist()) if isinstance(value, np.ndarray) else list(value)
    size = 0
    while f"{name}[{size + 1}]" in variables:
        size += 1
    who = f"component {component!r}: " if component else ""
    if size == 0:
        vectors = {v.split("[", 1)[0] for v in variables if v.endswith("]")}
        raise UnknownNameError(f"{who}no variable {name!r} and no vector {name}[1..n]."
                               + suggest(name, vectors, "vectors"))
    if size != len(values):
        raise CosimError(f"{who}{name} has {size} elements ({name}[1]..{name}[{size}]), got a list of "
                         f"{len(values)} values")
    return [(f"{name}[{i}]", v) for i, v in enumerate(values, start=1)]


def expand_start(start: Mapping[str, object], variables: Mapping, component: str = "") -> dict[str, object]:
    """`start` with every vector entry replaced by its scalars (insertion order kept)."""
    out: dict[str, object] = {}
    for name, value in start.items():
        out.update(scalar_values(name, value, variables, component))
    return out


def record_names(record: str | Sequence[str], io_names: Mapping[str, Sequence[str]],
                 check: Callable[[str], object]) -> list[str]:
    """The recorded columns ("comp.var") of a ``record`` specification.

    Parameters
    ----------
    record : "*", "comp.*", "comp.var" or a sequence of those
    io_names : mapping
        Component name -> its input and output variable names in modelDescription order
        (component order = the mapping's order).
    check : callable
        ``check("comp.var")`` raises for a name that does not exist (the master's lookup,
        with its suggestions).
    """
    items = [record] if isinstance(record, str) else list(record)
    names: list[str] = []
    for item in items:
        if item == "*":
            names += [f"{c}.{v}" for c, vs in io_names.items() for v in vs]
        elif item.endswith(".*"):
            comp = item[:-2]
            if comp not in io_names:
                raise UnknownNameError(f"record {item!r}: no component {comp!r} in this scenario."
                                       + suggest(comp, io_names, "components"))
            names += [f"{comp}.{v}" for v in io_names[comp]]
        else:
            check(item)
            names.append(item)
    return list(dict.fromkeys(names))
