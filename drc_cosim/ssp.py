"""SSP 1.0 export of a co-simulation experiment, its validation, and running it in libcosim or FMPy.

An .ssp is a zip archive holding

- ``SystemStructure.ssd``: one system, one component per FMU instance, the connectors each
  component exposes (its connected variables and the ones given start values), the
  connections, a ``ParameterBinding`` per component pointing to its parameter file, and the
  ``DefaultExperiment`` (start and stop time);
- ``resources/<component>.ssv``: the component's start values (parameters and unconnected
  inputs), names as in the FMU, so the binding needs no prefix and no mapping; every component's
  ParameterSet carries the system's name (one configuration: ecos applies the sets of the one name
  it is initialized with, libcosim applies every binding);
- ``resources/<Model>.fmu``: each FMU once, however many instances use it.

Runners, and a caveat found by reading and running FMPy 0.3.32:

- libcosim (:func:`run_libcosim`) applies the .ssd's parameter bindings itself.
- ecos (``ecospy``) applies the sets named at initialization: ``EcosSimulation(step, ssp_path=...)``,
  then ``init(parameter_set="<system name>")``.
- fmu-manipulation-toolbox's SSP import (``fmucontainer``) ignores parameter bindings: its container
  runs every FMU on its own start values.
- ``fmpy.ssp.simulation.simulate_ssp`` parses the bindings (``read_ssd`` fills
  ``Component.parameterBindings``) but never applies them: the only values it sets are those
  of an explicit ``parameter_set`` argument (names prefixed "component."). It also starts
  every connection at 0.0 instead of the source's initial output. :func:`run_fmpy` passes the
  bindings as that ``parameter_set``, so the exported parameters do reach the FMUs there too.

    drc-cosim ssp export paper_b -o paper_b.ssp
    drc-cosim ssp validate paper_b.ssp
    drc-cosim ssp run paper_b.ssp --step 0.001 -o run.csv
"""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from .errors import CosimError
from .naming import expand_start, split_name
from .scenario import as_experiment

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
ET.register_namespace("ssd", SSD)
ET.register_namespace("ssc", SSC)
ET.register_namespace("ssv", SSV)

FMU_TYPE = "application/x-fmu-sharedlibrary"
SSV_TYPE = "application/x-ssp-parameter-set"
SCHEMAS = {"SystemStructure.ssd": "SystemStructureDescription.xsd", ".ssv": "SystemStructureParameterValues.xsd"}


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _variables(fmu: Path) -> dict:
    from fmpy import read_model_description

    return {v.name: v for v in read_model_description(str(fmu), validate=False).modelVariables}


def _type_element(parent: ET.Element, ns: str, var, value=None) -> None:
    kind = "Real" if var.type == "Real" else var.type if var.type in ("Integer", "Boolean", "String") else None
    if kind is None:
        raise CosimError(f"{var.name}: {var.type} variables cannot be exported to SSP by this exporter")
    attrs = {}
    if value is not None:
        attrs["value"] = ("true" if value else "false") if kind == "Boolean" else repr(float(value)) \
            if kind == "Real" else str(value)
    if kind == "Real" and getattr(var, "unit", None) and ns == SSC:
        attrs["unit"] = var.unit
    ET.SubElement(parent, _q(ns, kind), attrs)


def parameter_values(name: str, start: dict, variables: dict, set_name: str | None = None) -> bytes:
    """The .ssv document of component `name`'s start values, a ParameterSet called `set_name` (default `name`).

    The export gives every component's set the system's name: SSP importers read a set name as the
    name of one configuration of the whole system, and ecos applies one set per name (the one named
    at initialization), so sets named after their components would leave all but one unapplied.
    """
    root = ET.Element(_q(SSV, "ParameterSet"), {"version": "1.0", "name": set_name or name})
    params = ET.SubElement(root, _q(SSV, "Parameters"))
    for scalar, item in expand_start(start, variables, name).items():
        if scalar not in variables:
            raise CosimError(f"component {name!r} has no variable {scalar!r}")
        p = ET.SubElement(params, _q(SSV, "Parameter"), {"name": scalar})
        _type_element(p, SSV, variables[scalar], item)
    return ET.tostring(root, xml_declaration=True, encoding="UTF-8")


def system_structure(experiment, variables: dict[str, dict], sources: dict[str, str], name: str) -> bytes:
    """The SystemStructure.ssd document of `experiment` (see the module docstring)."""
    root = ET.Element(_q(SSD, "SystemStructureDescription"), {"version": "1.0", "name": name})
    system = ET.SubElement(root, _q(SSD, "System"), {"name": name})
    elements = ET.SubElement(system, _q(SSD, "Elements"))
    connected: dict[str, list[str]] = {c.name: [] for c in experiment.components}
    for src, dst in experiment.connections:
        for ref in (src, dst):
            comp, var = split_name(ref)
            if comp not in connected:
                raise CosimError(f"connection {src} -> {dst}: no component {comp!r}")
            connected[comp].append(var)
    for spec in experiment.components:
        comp = ET.SubElement(elements, _q(SSD, "Component"),
                             {"name": spec.name, "type": FMU_TYPE, "source": sources[spec.name]})
        table = variables[spec.name]
        names = list(connected[spec.name])
        for key, value in spec.start.items():
            # an unconnected input gets its start value from the .ssv alone: FMPy's SSP reader fails
            # on an input connector that no connection feeds
            names += [scalar for scalar in expand_start({key: value}, table, spec.name)
                      if table.get(scalar) is None or table[scalar].causality != "input"]
        connectors = ET.SubElement(comp, _q(SSD, "Connectors"))
        for var_name in dict.fromkeys(names):
            if var_name not in table:
                raise CosimError(f"component {spec.name!r} has no variable {var_name!r}")
            var = table[var_name]
            kind = var.causality if var.causality in ("input", "output", "parameter") else "calculatedParameter"
            connector = ET.SubElement(connectors, _q(SSD, "Connector"), {"name": var_name, "kind": kind})
            _type_element(connector, SSC, var)
        if spec.start:
            bindings = ET.SubElement(comp, _q(SSD, "ParameterBindings"))
            ET.SubElement(bindings, _q(SSD, "ParameterBinding"),
                          {"type": SSV_TYPE, "source": f"resources/{spec.name}.ssv"})
    connections = ET.SubElement(system, _q(SSD, "Connections"))
    for src, dst in experiment.connections:
        (sc, sv), (dc, dv) = split_name(src), split_name(dst)
        ET.SubElement(connections, _q(SSD, "Connection"),
                      {"startElement": sc, "startConnector": sv, "endElement": dc, "endConnector": dv})
    ET.SubElement(root, _q(SSD, "DefaultExperiment"),
                  {"startTime": repr(float(experiment.start_time)),
                   "stopTime": repr(float(experiment.stop_time))})
    return ET.tostring(root, xml_declaration=True, encoding="UTF-8")


def export(experiment, path: Path | str, name: str | None = None, fmu_dir: Path | str | None = None) -> Path:
    """Write `experiment` (an Experiment, a scenario file, bundled name or table) as the .ssp archive `path`.

    `name` names the system (default: the experiment's name); `fmu_dir` as in
    :func:`drc_cosim.scenario.as_experiment`.
    """
    experiment = as_experiment(experiment, fmu_dir)
    name = name or experiment.name or "system"
    path = Path(path)
    variables, sources, files = {}, {}, {}
    for spec in experiment.components:
        fmu = Path(spec.fmu)
        if not fmu.is_file():
            raise CosimError(f"FMU file {fmu} of component {spec.name!r} not found")
        variables[spec.name] = _variables(fmu)
        sources[spec.name] = f"resources/{fmu.name}"
        if files.setdefault(sources[spec.name], fmu.resolve()) != fmu.resolve():
            raise CosimError(f"two different FMU files are both called {fmu.name}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", system_structure(experiment, variables, sources, name))
        for spec in experiment.components:
            if spec.start:
                z.writestr(f"resources/{spec.name}.ssv",
                           parameter_values(spec.name, spec.start, variables[spec.name], set_name=name))
        for arcname, fmu in files.items():
            z.write(fmu, arcname)
    return path


def validate(path: Path | str) -> list[str]:
    """Schema errors of the .ssd and every .ssv in the archive against FMPy's SSP 1.0 schemas ([] = valid)."""
    from lxml import etree

    import fmpy.ssp

    schema_dir = Path(fmpy.ssp.__file__).parent / "schema"
    errors = []
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        if "SystemStructure.ssd" not in names:
            return [f"{path}: no SystemStructure.ssd at the archive root"]
        for member in names:
            schema_name = SCHEMAS.get(member) or (SCHEMAS[".ssv"] if member.endswith(".ssv") else None)
            if schema_name is None:
                continue
            schema = etree.XMLSchema(etree.parse(str(schema_dir / schema_name)))
            doc = etree.fromstring(z.read(member))
            if not schema.validate(doc):
                errors += [f"{member}:{e.line}: {e.message}" for e in schema.error_log]
    return errors


def run_libcosim(path: Path | str, step: float, stop_time: float | None = None,
                 record: list[str] | None = None):
    """Run the .ssp in libcosim with a fixed `step` [s]; returns a :class:`drc_cosim.results.Results`.

    libcosim reads the .ssd (components, connections, parameter bindings) itself. `record`
    lists "comp.var" names; default: every connector of every component that is an output.
    """
    from .libcosim_run import NS, _libcosim, to_ns
    from .results import Results

    lc = _libcosim()
    lc.log_output_level(lc.LogLevel.WARNING)
    with tempfile.TemporaryDirectory(prefix="drc_ssp_") as tmp:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        root = ET.parse(Path(tmp) / "SystemStructure.ssd").getroot()
        if stop_time is None:
            stop_time = float(root.find(_q(SSD, "DefaultExperiment")).get("stopTime"))
        execution = lc.Execution.from_ssp_file(tmp, to_ns(step, "step"))
        index = {info.name.decode(): info.index for info in execution.slave_infos()}
        tables = {n: {v.name.decode(): v for v in execution.slave_variables(i)} for n, i in index.items()}
        if record is None:
            record = [f"{n}.{v}" for n, t in tables.items() for v, d in t.items()
                      if d.causality == lc.Causality.OUTPUT.value]
        refs = []
        for ref in record:
            comp, var = split_name(ref)
            if comp not in tables or var not in tables[comp]:
                raise CosimError(f"{ref!r} is no variable of the SSP's components")
            refs.append((index[comp], tables[comp][var].reference))
        observer = lc.Observer.create_last_value()
        execution.add_observer(observer)
        n = int(round(stop_time / step))
        rows = np.empty((n, len(refs) + 1))
        for k in range(n):
            if not execution.step(1):
                raise CosimError(f"libcosim step {k} of {path} failed: {execution.status()}")
            rows[k, 0] = execution.status().current_time / NS
            rows[k, 1:] = [observer.last_real_values(i, [r])[0] for i, r in refs]
        del execution
    return Results(["time", *record], rows)


def bound_parameter_set(path: Path | str):
    """The .ssd's component parameter bindings as one FMPy ``ParameterSet`` (names "comp.var").

    FMPy's ``set_value`` cannot set String variables: a bound String equal to the FMU's own
    start value is left out (setting it would change nothing); any other raises CosimError.
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, find_components, read_ssd

    merged = ParameterSet(name="bindings")
    with tempfile.TemporaryDirectory(prefix="drc_ssp_") as tmp:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        for component in find_components(read_ssd(str(path)).system):
            starts = None
            for binding in component.parameterBindings:
                for parameter_set in binding.parameterValues:
                    for p in parameter_set.parameters:
                        value = p.value
                        if p.type == "String":
                            starts = starts or _variables(Path(tmp) / component.source)
                            if value == starts[p.name].start:
                                continue
                            raise CosimError(f"FMPy's SSP runner cannot set String {component.name}.{p.name} "
                                             f"= {value!r}; run this .ssp in libcosim")
                        if p.type == "Boolean":  # FMPy tests `value != 0.0`, which "false" passes
                            value = 1.0 if str(value).lower() in ("true", "1") else 0.0
                        merged.parameters.append(Parameter(name=f"{component.name}.{p.name}", type=p.type,
                                                           value=value, unit=getattr(p, "unit", None)))
    return merged


def run_fmpy(path: Path | str, step: float, stop_time: float, apply_bindings: bool = True) -> np.ndarray:
    """Run the .ssp with ``fmpy.ssp.simulation.simulate_ssp`` (structured array, columns "comp.var").

    With `apply_bindings` (the project's workaround) the .ssd's parameter bindings are passed
    as FMPy's ``parameter_set``; without it FMPy runs every FMU on its default start values.
    Mind FMPy's row convention: the row labelled t holds the values after the step t -> t + step.
    """
    from fmpy.ssp.simulation import simulate_ssp

    parameter_set = bound_parameter_set(path) if apply_bindings else None
    return simulate_ssp(str(path), stop_time=stop_time, step_size=step, parameter_set=parameter_set)
