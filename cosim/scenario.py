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
    fmu = "fmus/DelayedReferenceControl.fmu"   # relative to this file, else to the project
    presets = "cosim.paper:drc_start_values"   # where `start.preset` values come from
    [components.DRC.start]
    preset = "b"                        # expands to the provider's start values ...
    drc_enabled = true                  # ... which explicit values override

    [connections]
    "DRC.q_ref" = "plant.q_ref"         # source = destination (or a list of destinations)

Composition: the files named by ``extends`` are loaded first (recursively), merged in
order, then this file is deep-merged over them: tables merge key by key, everything
else (numbers, strings, lists) is replaced. Paths are resolved relative to the file that
wrote them, so a base file can live anywhere.

Presets (the design choice for controller parameters): a component may name a
provider ``"module:attribute"``, either a function ``f(name) -> dict`` or a mapping
``name -> dict`` of start values; ``start.preset = "b"`` is replaced at load time by those
values, so a scenario always uses the current design (no copied numbers to regenerate).
``drc-cosim show <scenario>`` prints the fully resolved values.
"""

from __future__ import annotations

import copy
import importlib
import json
import tomllib
from collections.abc import Mapping
from pathlib import Path

from .component import CosimError, UnknownNameError, suggest
from .master import ALGORITHMS, ComponentSpec, Experiment

TOP_KEYS = {"name", "label", "extends", "step", "start_time", "stop_time", "algorithm", "record", "output",
            "flush_every", "components", "connections", "description"}
COMPONENT_KEYS = {"fmu", "start", "presets"}
_BASE = "__base__"  # folder a relative path was written in, stored next to it while merging


def project_root(start: Path) -> Path:
    """The nearest folder at or above `start` holding a pyproject.toml, else the working folder."""
    for folder in [start, *start.parents]:
        if (folder / "pyproject.toml").is_file():
            return folder
    return Path.cwd()


def deep_merge(base: Mapping, override: Mapping) -> dict:
    """`base` with `override` merged in: tables recursively, every other value replaced."""
    out = copy.deepcopy(dict(base))
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


def scenario_path(text: str | Path) -> Path:
    """A scenario file given as a path, or as a bundled name (with or without .toml) in cosim/scenarios."""
    path = Path(text)
    if path.exists():
        return path
    bundled = SCENARIO_DIR / path.name
    for candidate in (bundled, bundled.with_name(bundled.name + ".toml")):
        if candidate.exists():
            return candidate
    return path


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        found = sorted(p.name for p in path.parent.glob("*.toml") if p.name != "pyproject.toml") if path.parent.is_dir() else []
        bundled = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
        raise UnknownNameError(f"scenario file {path} not found." + suggest(path.name, found,
                                                                             f"scenarios in {path.parent}")
                               + f" Bundled scenarios (give the name): {', '.join(bundled)}.")
    except tomllib.TOMLDecodeError as e:
        raise CosimError(f"{path}: invalid TOML: {e}") from None


def load_raw(path: Path | str, _seen: tuple = ()) -> dict:
    """The merged table of `path` and everything it extends, with component paths made absolute."""
    path = scenario_path(path).resolve()
    if path in _seen:
        raise CosimError("scenario files extend each other in a cycle: "
                         + " -> ".join(str(p) for p in (*_seen, path)))
    table = _read_toml(path)
    unknown = set(table) - TOP_KEYS
    if unknown:
        raise CosimError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; allowed: "
                         f"{', '.join(sorted(TOP_KEYS))}")
    for name, comp in table.get("components", {}).items():
        if not isinstance(comp, Mapping):
            raise CosimError(f"{path}: components.{name} must be a table")
        bad = set(comp) - COMPONENT_KEYS
        if bad:
            raise CosimError(f"{path}: components.{name}: unknown key(s) {', '.join(sorted(bad))}; "
                             f"allowed: {', '.join(sorted(COMPONENT_KEYS))}")
        if "fmu" in comp:
            comp["fmu"] = str(_resolve_path(comp["fmu"], path.parent, f"components.{name}.fmu"))
    parents = table.pop("extends", [])
    parents = [parents] if isinstance(parents, str) else parents
    merged: dict = {}
    for parent in parents:
        merged = deep_merge(merged, load_raw(path.parent / parent, (*_seen, path)))
    merged = deep_merge(merged, table)
    merged[_BASE] = str(path)
    return merged


def _resolve_path(text, folder: Path, what: str) -> Path:
    if not isinstance(text, str):
        raise CosimError(f"{what} must be a path string, got {text!r}")
    p = Path(text)
    if p.is_absolute():
        return p
    if (folder / p).exists():
        return (folder / p).resolve()
    return (project_root(folder) / p).resolve()


def resolve_presets(comp_name: str, comp: Mapping) -> dict:
    """The component's start values with a ``preset`` entry expanded from its provider."""
    start = dict(comp.get("start", {}))
    if "preset" not in start:
        return start
    preset = start.pop("preset")
    provider = comp.get("presets")
    if not provider:
        raise CosimError(f"components.{comp_name}.start.preset = {preset!r} needs components.{comp_name}.presets "
                         f"= 'module:attribute' naming where presets come from")
    module_name, _, attr = provider.partition(":")
    try:
        source = getattr(importlib.import_module(module_name), attr or "PRESETS")
    except (ImportError, AttributeError) as e:
        raise CosimError(f"components.{comp_name}.presets = {provider!r} cannot be loaded: {e}") from None
    try:
        values = source(preset) if callable(source) else source[preset]
    except KeyError:
        names = list(source) if isinstance(source, Mapping) else []
        raise UnknownNameError(f"components.{comp_name}: unknown preset {preset!r} from {provider}."
                               + suggest(str(preset), names, "presets")) from None
    return {**{k: _plain(v) for k, v in dict(values).items()}, **start}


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
        Look for every component's FMU (by file name) in this folder instead.
    """
    where = table.get(_BASE, "scenario")
    for key in ("step", "stop_time"):
        if key not in table:
            raise CosimError(f"{where}: missing {key!r}")
    algorithm = table.get("algorithm", "jacobi")
    if algorithm not in ALGORITHMS:
        raise CosimError(f"{where}: algorithm must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    comps = table.get("components", {})
    if not comps:
        raise CosimError(f"{where}: no [components]")
    specs = []
    for name, comp in comps.items():
        if "fmu" not in comp:
            raise CosimError(f"{where}: components.{name} has no 'fmu' path")
        fmu = Path(comp["fmu"])
        if fmu_dir is not None:
            fmu = Path(fmu_dir) / fmu.name
        specs.append(ComponentSpec(name, fmu, resolve_presets(name, comp)))
    connections = []
    for src, dst in table.get("connections", {}).items():
        for d in [dst] if isinstance(dst, str) else dst:
            connections.append((src, d))
    name = table.get("name") or Path(where).stem
    output = None
    if output_dir is not None:
        output = Path(output_dir) / table.get("output", f"{name}.csv")
    try:
        return Experiment(specs, connections, float(table["step"]), float(table["stop_time"]),
                          float(table.get("start_time", 0.0)), algorithm, table.get("record", "*"), output,
                          int(table.get("flush_every", 200)), name)
    except (TypeError, ValueError) as e:
        raise CosimError(f"{where}: {e}") from None


def load_scenario(path: Path | str, output_dir: Path | str | None = None, fmu_dir: Path | str | None = None,
                  overrides: Mapping | None = None) -> Experiment:
    """Load a scenario file (with what it extends and optional overrides) as an Experiment."""
    table = load_raw(path)
    if overrides:
        table = deep_merge(table, overrides)
    return experiment_from_table(table, output_dir, fmu_dir)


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
