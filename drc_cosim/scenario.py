"""Scenarios as TOML data files, composed by ``extends`` and deep-merged overrides.

A scenario file::

    name = "paper_b"
    extends = "paper_base.toml"        # a file or a list of files, relative to this one
    step = 1e-3                         # communication step [s]
    start_time = 0.0                    # [s]
    stop_time = 4.0                     # [s]
    algorithm = "jacobi"                # or "gauss-seidel" (stepping order = component order)
    record = "*"                        # or ["plant.q", "DRC.*", ...]
    output = "paper_b.csv"              # relative to the run's output folder

    [components.DRC]
    fmu = "DelayedReferenceControl.fmu" # relative to this file, else by name in the FMU folder
    preset = "b"                        # start values by name, from the installed providers ...
    parameters = "drc_b.ssv"            # ... and/or an SSP parameter set file (relative to this file) ...
    [components.DRC.start]
    drc_enabled = true                  # ... which explicit values override

    [connections]
    "DRC.q_ref" = "plant.q_ref"         # source = destination (or a list of destinations)

    [inputs]                            # exogenous signals on unconnected inputs (drc_cosim.signals)
    "plant.torque_disturbance" = {kind = "pulse", start = 1.8, duration = 0.02, amplitude = 0.5}

    [transforms]                        # chains applied to a driven value on its way to the input
    "DRC.strain_crank" = [{kind = "constant", value = 1e-5}, {kind = "noise", std = 2e-6, seed = 7}]

Composition: the files named by ``extends`` are loaded first (recursively), merged in
order, then this file is deep-merged over them: tables merge key by key, everything
else (numbers, strings, lists) is replaced. Paths are resolved relative to the file that
wrote them, so a base file can live anywhere.

FMU files: a relative ``fmu`` is taken next to the file that names it; when it is not
there (and the caller passes no ``fmu_dir``), it is looked up by file name in the FMU folder
(:func:`fmu_search_dir`: ``$DRC_COSIM_FMU_DIR``, else ``./fmus`` of the working folder). A
caller's ``fmu_dir`` takes every component's FMU from that folder by file name.

Start values, lowest priority first: the ``preset``'s values (a name, resolved when the
experiment is built by the installed preset providers, :mod:`drc_cosim.providers`), the
``parameters`` file's (an SSP 1.0 parameter set, ``.ssv``), then the explicit ``start``
table. A scenario that names a preset always uses the current design (no copied numbers to
regenerate). Bundled scenarios -- ``run("paper_b")`` -- come from the installed scenario
providers too. ``drc-cosim show <scenario>`` prints the fully resolved values.

Checks: every key of a file, of a table given in Python and of a command-line override is
checked against the keys below, with a "did you mean" for a misspelling, and every value
against its type, with the key in the message (``stop_time = 'abc': must be a number [s]``).

(Over 400 lines: every scenario key, its check and its resolution live here, once.)
"""

from __future__ import annotations

import copy
import json
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path

from . import providers, signals
from .errors import CosimError, UnknownNameError, close_matches, suggest
from .experiment import ComponentSpec, Experiment
from .naming import split_name

FMU_DIR_ENV = "DRC_COSIM_FMU_DIR"
"""Environment variable naming the FMU folder (default ``./fmus`` of the working folder)."""


def fmu_search_dir() -> Path:
    """The FMU folder a scenario's FMU is looked up in by file name: ``$DRC_COSIM_FMU_DIR``, else ``./fmus``."""
    env = os.environ.get(FMU_DIR_ENV)
    return Path(env).expanduser() if env else Path.cwd() / "fmus"


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _text(value) -> bool:
    return isinstance(value, str)


def _record(value) -> bool:
    return isinstance(value, str) or (isinstance(value, list) and all(isinstance(v, str) for v in value))


# key -> (check, what the value must be); the one table of scenario keys
TOP_KEYS = {
    "name": (_text, "a string"), "label": (_text, "a string"), "description": (_text, "a string"),
    "extends": (_record, "a file name or a list of file names"),
    "step": (lambda v: _number(v) and v > 0, "a number > 0 [s]"),
    "start_time": (_number, "a number [s]"), "stop_time": (_number, "a number [s]"),
    "algorithm": (_text, "a string"),  # its values are checked by Experiment (drc_cosim.blocks.ALGORITHMS)
    "record": (_record, "\"*\" or a list of \"component.variable\" names"),
    "output": (_text, "a file name"),
    "flush_every": (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1, "an integer >= 1"),
    "components": (lambda v: isinstance(v, Mapping), "a table of components"),
    "connections": (lambda v: isinstance(v, Mapping), "a table \"source\" = \"destination\""),
    "inputs": (lambda v: isinstance(v, Mapping), "a table \"component.input\" = signal or list of signals"),
    "transforms": (lambda v: isinstance(v, Mapping), "a table \"component.input\" = signal or list of signals"),
}
COMPONENT_KEYS = {
    "fmu": (lambda v: isinstance(v, (str, os.PathLike)), "a path to an .fmu file"),
    "preset": (_text, "a preset name (resolved by the installed preset providers)"),
    "parameters": (lambda v: isinstance(v, (str, os.PathLike)), "a path to an SSP parameter set (.ssv) file"),
    "start": (lambda v: isinstance(v, Mapping), "a table of start values"),
}
_BASE = "__base__"  # file a table was read from, stored in the merged table


def deep_merge(base: Mapping, override: Mapping) -> dict:
    """`base` with `override` merged in: tables recursively, every other value replaced."""
    out = copy.deepcopy(dict(base))
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def bundled_scenarios() -> dict[str, Path]:
    """Scenario name -> file, from the installed scenario providers (the first folder naming it wins)."""
    found: dict[str, Path] = {}
    for folder in providers.scenario_folders():
        for path in sorted(Path(folder).glob("*.toml")):
            found.setdefault(path.stem, path)
    return found


def scenario_path(text: str | Path) -> Path:
    """A scenario file given as a path, or as a bundled scenario's name (with or without .toml)."""
    path = Path(text)
    if path.exists():
        return path
    if path.parent == Path("."):
        bundled = bundled_scenarios().get(path.stem if path.suffix == ".toml" else path.name)
        if bundled is not None:
            return bundled
    return path


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        found = sorted(p.name for p in path.parent.glob("*.toml") if p.name != "pyproject.toml") if path.parent.is_dir() else []
        bundled = sorted(bundled_scenarios())
        raise UnknownNameError(f"scenario file {path} not found." + suggest(path.name, found,
                                                                             f"scenarios in {path.parent}")
                               + f" Bundled scenarios (give the name): {', '.join(bundled) or '(none installed)'}.")
    except tomllib.TOMLDecodeError as e:
        raise CosimError(f"{path}: invalid TOML: {e}") from None


def _unknown_key(where: str, key: str, allowed) -> UnknownNameError:
    close = close_matches(key, allowed)
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    return UnknownNameError(f"{where}unknown key {key!r}{hint} (allowed: {', '.join(sorted(allowed))})")


def check_table(table: Mapping, where: str = "scenario") -> None:
    """Raise CosimError for an unknown key (with a suggestion) or a value of the wrong type (naming its key).

    Checks the scenario keys and the component keys; start values are the FMU's to check
    (by :class:`drc_cosim.master.Master`, against its modelDescription).
    """
    prefix = f"{where}: "
    for key, value in table.items():
        if key == _BASE:
            continue
        if key not in TOP_KEYS:
            raise _unknown_key(prefix, key, TOP_KEYS)
        ok, what = TOP_KEYS[key]
        if not ok(value):
            raise CosimError(f"{prefix}{key} = {value!r}: must be {what}")
    for name, comp in table.get("components", {}).items():
        if not isinstance(comp, Mapping):
            raise CosimError(f"{prefix}components.{name} = {comp!r}: must be a table (fmu, preset, start)")
        for key, value in comp.items():
            if key not in COMPONENT_KEYS:
                raise _unknown_key(f"{prefix}components.{name}: ", key, COMPONENT_KEYS)
            ok, what = COMPONENT_KEYS[key]
            if not ok(value):
                raise CosimError(f"{prefix}components.{name}.{key} = {value!r}: must be {what}")
    for src, dst in table.get("connections", {}).items():
        if not _record(dst):
            raise CosimError(f"{prefix}connections.{src!r} = {dst!r}: must be a \"component.input\" name or a list")
    for key in ("inputs", "transforms"):
        for ref, chain in table.get(key, {}).items():
            split_name(ref)
            signals.check_chain(chain, f"{prefix}{key}.{ref}", key == "transforms")


def compose(table: Mapping, folder: Path, where: str, _seen: tuple = ()) -> dict:
    """`table` over everything it extends (files relative to `folder`), component paths made absolute."""
    table = copy.deepcopy(dict(table))
    check_table(table, where)
    for name, comp in table.get("components", {}).items():
        for key in ("fmu", "parameters"):
            if key in comp:
                comp[key] = str(_resolve_path(comp[key], folder, f"components.{name}.{key}"))
    for key in ("inputs", "transforms"):  # a csv signal's file is relative to the file that names it
        for ref, chain in table.get(key, {}).items():
            table[key][ref] = signals.check_chain(chain, f"{where}: {key}.{ref}", key == "transforms", folder)
    parents = table.pop("extends", [])
    parents = [parents] if isinstance(parents, str) else parents
    merged: dict = {}
    for parent in parents:
        merged = deep_merge(merged, load_raw(folder / parent, _seen))
    return deep_merge(merged, table)


def load_raw(path: Path | str, _seen: tuple = ()) -> dict:
    """The merged table of `path` and everything it extends, with component paths made absolute."""
    path = scenario_path(path).resolve()
    if path in _seen:
        raise CosimError("scenario files extend each other in a cycle: "
                         + " -> ".join(str(p) for p in (*_seen, path)))
    merged = compose(_read_toml(path), path.parent, str(path), (*_seen, path))
    merged[_BASE] = str(path)
    return merged


def load_table(scenario, overrides: Mapping | None = None, assignments=()) -> dict:
    """The merged, checked scenario table of a file, a bundled name or a table, with overrides.

    Parameters
    ----------
    scenario : path, str or mapping
        A scenario file, the name of a bundled scenario (``"paper_b"``), or a table with
        the keys of a file (relative paths and ``extends`` relative to the working folder).
    overrides : mapping, optional
        Deep-merged over the scenario (``{"stop_time": 2.0, "components": {...}}``).
    assignments : iterable of str
        Command-line overrides ``"key.path=value"`` (:func:`parse_assignment`), applied last.
    """
    if isinstance(scenario, Mapping):
        table = compose(scenario, Path.cwd(), str(scenario.get("name", "scenario table")))
    else:
        table = load_raw(scenario)
    where = table.get(_BASE, "scenario")
    for override, label in [(overrides, "override"), *((parse_assignment(a), f"--set {a}") for a in assignments)]:
        if not override:
            continue
        context = f"{where}: {label}" if label != "override" else where
        check_table(override, context)
        known = table.get("components", {})
        for name, comp in override.get("components", {}).items():
            if name not in known and "fmu" not in comp:  # a misspelt component, not a new one
                raise UnknownNameError(f"{context}: no component {name!r} in this scenario."
                                       + suggest(name, known, "components"))
        table = deep_merge(table, override)
    return table


def _resolve_path(text, folder: Path, what: str) -> Path:
    """`text` made absolute against `folder` (the file that names it); it need not exist."""
    if not isinstance(text, (str, os.PathLike)):
        raise CosimError(f"{what} must be a path string, got {text!r}")
    p = Path(text).expanduser()
    return p if p.is_absolute() else (folder / p).resolve()


def resolve_fmu(path: Path | str, fmu_dir: Path | str | None = None) -> Path:
    """The FMU file a component runs: by file name in `fmu_dir` when given; else `path` if it
    exists, else by file name in :func:`fmu_search_dir` if there; else `path` (whose absence the
    master reports, naming both places)."""
    path = Path(path)
    if fmu_dir is not None:
        return Path(fmu_dir) / path.name
    if path.is_file():
        return path
    candidate = fmu_search_dir() / path.name
    return candidate if candidate.is_file() else path


def parameter_set(path: Path | str) -> dict:
    """Start values from an SSP 1.0 parameter set file (``.ssv``): name -> value.

    Read as plain data: Real, Integer and Enumeration values as numbers, Boolean as bool,
    String as str; anything else is refused with the parameter's name.
    """
    import xml.etree.ElementTree as ET

    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise UnknownNameError(f"parameter set file {path} not found") from None
    except ET.ParseError as e:
        raise CosimError(f"parameter set {path}: not XML ({e})") from None
    if root.tag.rpartition("}")[2] != "ParameterSet":
        raise CosimError(f"parameter set {path}: the root element is {root.tag!r}, not ssv:ParameterSet")
    kinds = {"Real": float, "Integer": int, "Enumeration": int, "String": str,
             "Boolean": lambda v: {"true": True, "false": False, "1": True, "0": False}[v]}
    values: dict = {}
    for param in root.iter():
        if param.tag.rpartition("}")[2] != "Parameter":
            continue
        name = param.get("name")
        typed = [c for c in param if c.tag.rpartition("}")[2] in kinds]
        if not name or len(typed) != 1 or typed[0].get("value") is None:
            raise CosimError(f"parameter set {path}: parameter {name!r} needs one typed value "
                             f"(ssv:Real, Integer, Boolean, String or Enumeration with value=...)")
        kind = typed[0].tag.rpartition("}")[2]
        try:
            values[name] = kinds[kind](typed[0].get("value"))
        except (ValueError, KeyError):
            raise CosimError(f"parameter set {path}: {name} = {typed[0].get('value')!r} is not a valid "
                             f"{kind}") from None
    return values


def resolve_presets(comp_name: str, comp: Mapping, fmu: Path | str | None = None) -> dict:
    """The component's start values: its ``preset``'s, then its ``parameters`` file's, then its ``start``."""
    values: dict = {}
    if "preset" in comp:
        try:
            found = providers.preset_values(fmu if fmu is not None else comp.get("fmu", ""), comp["preset"])
        except UnknownNameError as e:
            raise UnknownNameError(f"components.{comp_name}.preset: {e}") from None
        values.update({k: _plain(v) for k, v in found.items()})
    if "parameters" in comp:
        values.update(parameter_set(comp["parameters"]))
    values.update(comp.get("start", {}))
    return values


def _plain(value):
    """numpy scalars/arrays from a preset provider as plain Python values for the master."""
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def experiment_from_table(table: Mapping, output_dir: Path | str | None = None,
                          fmu_dir: Path | str | None = None) -> Experiment:
    """Build the master's :class:`Experiment` from a merged scenario table.

    Parameters
    ----------
    output_dir : path, optional
        Folder the ``output`` file name is relative to; None records in memory only.
    fmu_dir : path, optional
        Look for every component's FMU (by file name) in this folder instead (:func:`resolve_fmu`).
    """
    where = table.get(_BASE, "scenario")
    check_table(table, where)
    for key in ("step", "stop_time"):
        if key not in table:
            raise CosimError(f"{where}: missing {key!r}")
    comps = table.get("components", {})
    if not comps:
        raise CosimError(f"{where}: no [components]")
    specs = []
    for name, comp in comps.items():
        if "fmu" not in comp:
            raise CosimError(f"{where}: components.{name} has no 'fmu' path")
        fmu = resolve_fmu(comp["fmu"], fmu_dir)
        specs.append(ComponentSpec(name, fmu, resolve_presets(name, comp, fmu)))
    connections = []
    for src, dst in table.get("connections", {}).items():
        for d in [dst] if isinstance(dst, str) else dst:
            connections.append((src, d))
    name = table.get("name") or Path(where).stem
    output = None
    if output_dir is not None:
        output = Path(output_dir) / table.get("output", f"{name}.csv")
    try:
        inputs = {ref: signals.check_chain(c, f"{where}: inputs.{ref}") for ref, c in table.get("inputs", {}).items()}
        transforms = {ref: signals.check_chain(c, f"{where}: transforms.{ref}", True)
                      for ref, c in table.get("transforms", {}).items()}
        return Experiment(specs, connections, float(table["step"]), float(table["stop_time"]),
                          float(table.get("start_time", 0.0)), table.get("algorithm", "jacobi"),
                          table.get("record", "*"), output,
                          int(table.get("flush_every", 200)), name, inputs, transforms)
    except (TypeError, ValueError) as e:
        raise CosimError(f"{where}: {e}") from None


def load_scenario(path, output_dir: Path | str | None = None, fmu_dir: Path | str | None = None,
                  overrides: Mapping | None = None) -> Experiment:
    """Load a scenario (file, bundled name or table; see :func:`load_table`) as an Experiment."""
    return experiment_from_table(load_table(path, overrides), output_dir, fmu_dir)


def parse_assignment(text: str) -> dict:
    """A nested override table from one TOML assignment, e.g. ``components.DRC.start.k_crank=2.5``.

    Keys may be quoted (``connections."A.y"="B.u"``); a value that is not TOML is taken
    as a string (``algorithm=jacobi``).
    """
    key, eq, value = text.partition("=")
    if not eq or not key.strip():
        raise CosimError(f"override {text!r} must look like key.path=value")
    for candidate in (text, f"{key} = {json.dumps(value.strip())}"):
        try:
            return tomllib.loads(candidate)
        except tomllib.TOMLDecodeError as e:
            error = e
    raise CosimError(f"override {text!r} is not a TOML assignment: {error}")


def as_experiment(scenario, fmu_dir: Path | str | None = None, output_dir: Path | str | None = None,
                  overrides: Mapping | None = None) -> Experiment:
    """An :class:`Experiment` from an Experiment (returned as is), a scenario file, a bundled
    scenario name or a scenario table (see :func:`load_table`): what both masters and the
    SSP export accept."""
    if isinstance(scenario, Experiment):
        if overrides:
            raise CosimError("overrides apply to a scenario file or table, not to a built Experiment")
        return scenario
    return experiment_from_table(load_table(scenario, overrides), output_dir, fmu_dir)


def describe(exp: Experiment) -> dict:
    """The fully resolved experiment as plain data (JSON-able): what ``drc-cosim show`` prints
    and what a reference records beside its results (presets expanded, paths absolute)."""
    return {"name": exp.name, "algorithm": exp.algorithm, "step": exp.step, "start_time": exp.start_time,
            "stop_time": exp.stop_time, "record": exp.record if isinstance(exp.record, str) else list(exp.record),
            "output": None if exp.output is None else str(exp.output),
            "components": {c.name: {"fmu": str(c.fmu), "start": {k: _plain(v) for k, v in c.start.items()}}
                           for c in exp.components},
            "connections": [f"{s} -> {d}" for s, d in exp.connections],
            "inputs": {ref: list(chain) for ref, chain in exp.inputs.items()},
            "transforms": {ref: list(chain) for ref, chain in exp.transforms.items()}}
