"""What an FMU says about itself, generated from the declarations: one generator for both FMUs.

An FMU is described by an :class:`FmuSpec`: its model identifier, GUID, text and a table of
:class:`FmuVar` rows (value reference, declaration under the FMI name, causality, and for a
backend with a binding the C struct field of the same name). From it come

- ``sources/fmu_config.h``, the C core's variable table (:func:`config_header`; the X-macro rows
  that ``core/fmi2_core.c`` validates against, and the offsetof binding of a C backend);
- ``modelDescription.xml`` (:func:`model_description`);
- ``documentation/index.html`` (:func:`documentation_html`).

The DRC's table is made from the declaration in `drc_fmu.control.parameters` for one
controller's r, n and names (:func:`drc_variables`, :func:`drc_spec`, and its build constants in
``drc_config.h``, :func:`drc_config_header`).

Length: the three outputs of both FMUs and the DRC's table in one file, so that a name, a unit
or a range cannot be written two ways.
"""

from __future__ import annotations

import html
import os
import uuid
from dataclasses import dataclass, field
from xml.etree import ElementTree as ET

import numpy as np

from ..params import Param
from .variables import UNITS

KINDS = {float: "Real", int: "Integer", bool: "Boolean", str: "String"}

FMI_RULES_HTML = """<h2>Errors</h2><p>A bad value in fmi2Set* (NaN, inf, outside its range, an unknown
choice, a fixed parameter after initialization, an output), a call out of order, a zero or negative step
and a communication point other than the FMU's time return fmi2Error and log the variable, the value and
the allowed range (always, even with logging off). After fmi2Error the instance accepts only getters,
fmi2SetFMUstate, fmi2Reset and fmi2FreeInstance: fmi2Reset or fmi2SetFMUstate recover. Outputs depend on
no input at the same instant (ModelStructure dependencies=""): they change only in fmi2DoStep.</p>"""
"""The FMI rules both FMUs follow (docs/fmi.md says the same at length)."""


@dataclass(frozen=True)
class FmuVar:
    """One scalar of an FMU: its declaration under its FMI name, and where its value goes.

    Parameters
    ----------
    vr : int
        Value reference (the index in the C core's value array).
    param : Param
        The declaration with ``name`` = the FMI scalar name and ``default`` = its start value.
    causality : {"input", "output", "parameter"}
    quantity : str
        The C struct field a C backend binds the value to (``k`` for ``k_crank``), or "".
    index : tuple of int
        Subscripts into that field (``(0, 1)`` for ``A_dir[1,2]``).
    """

    vr: int
    param: Param
    causality: str
    quantity: str = ""
    index: tuple = ()

    @property
    def kind(self) -> str:
        return KINDS[self.param.kind]

    @property
    def c_field(self) -> str:
        return self.quantity + "".join(f"[{i}]" for i in self.index)


@dataclass(frozen=True)
class FmuSpec:
    """Everything the generator needs to describe one FMU.

    Parameters
    ----------
    model : str
        modelIdentifier (a C identifier).
    guid : str
        The build's GUID ("" while the GUID is being computed).
    description : str
        One line: the model description attribute and the page's first line.
    variables : tuple of FmuVar
        Every scalar in value-reference order.
    sources : tuple of str
        ``<SourceFiles>`` (a source FMU), or ``()``.
    bindings : dict, optional
        causality -> C struct of a C backend (``{"parameter": "DrcParams", ...}``).
    experiment : (start, stop, step)
        DefaultExperiment [s].
    output_variability : str
        ``discrete`` (a sampled controller) or ``continuous`` (a plant's states).
    body_html : str
        The documentation page's description of the model (HTML).
    dependencies : dict
        vr of an output -> the value references (0-based) its initial value depends on.
    generation_tool : str
    """

    model: str
    guid: str
    description: str
    variables: tuple
    sources: tuple = ()
    bindings: dict | None = None
    experiment: tuple = (0.0, 1.0, 1e-3)
    output_variability: str = "continuous"
    body_html: str = ""
    dependencies: dict = field(default_factory=dict)
    generation_tool: str = "drc-cosim"


def uuid_of(digest: bytes) -> uuid.UUID:
    """A GUID named by a content hash: the same build gives the same GUID."""
    return uuid.UUID(bytes=digest[:16], version=4)


# ----------------------------------------------------------------- C header
def c_double(x) -> str:
    text = repr(float(x))
    return text if any(c in text for c in ".en") else text + ".0"


def c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _start_code(var: FmuVar) -> float:
    p = var.param
    if p.kind is str:
        return float(list(p.choices).index(p.default))
    if p.kind is bool:
        return 1.0 if p.default else 0.0
    return float(p.default)


def _choice_lists(spec: FmuSpec) -> list[tuple]:
    lists = []
    for var in spec.variables:
        if var.param.kind is str and tuple(var.param.choices) not in lists:
            lists.append(tuple(var.param.choices))
    return lists


def config_header(spec: FmuSpec) -> str:
    """``fmu_config.h``: the C core's variable table (and a C backend's binding) of `spec`."""
    lists = _choice_lists(spec)
    lines = [
        "/* Generated by drc_fmu/fmi/description.py from the declarations. Do not edit: rebuild the FMU. */",
        "#ifndef FMU_CONFIG_H", "#define FMU_CONFIG_H", "",
        f"#define MODEL_IDENTIFIER {spec.model}",
        f"#define FMU_MODEL_NAME {c_string(spec.model)}",
        f"#define FMU_GUID {c_string(spec.guid)}",
        f"#define FMU_NVARS {len(spec.variables)}",
        f"#define FMU_NCHOICE_LISTS {len(lists)}",
    ]
    if lists:
        lines.append("#define FMU_CHOICE_LISTS { " + ", ".join(
            "(const char *const[]){ " + ", ".join(c_string(c) for c in choices) + " }" for choices in lists) + " }")
        lines.append("#define FMU_CHOICE_COUNTS { " + ", ".join(str(len(c)) for c in lists) + " }")
    lines += ["", "/* X(vr, name, type, causality, start, low, high, flags, allowed values in words, choice list) */",
              "#define FMU_VARIABLES(X) \\"]
    for var in spec.variables:
        p = var.param
        flags = [f for f, on in (("FMU_HAS_LOW", p.low is not None), ("FMU_HAS_HIGH", p.high is not None),
                                 ("FMU_LOW_OPEN", p.low_open and p.low is not None),
                                 ("FMU_HIGH_OPEN", p.high_open and p.high is not None)) if on]
        choices = lists.index(tuple(p.choices)) if p.kind is str else -1
        lines.append(f"    X({var.vr}, {c_string(p.name)}, FMU_{var.kind.upper()}, FMU_{var.causality.upper()}, "
                     f"{c_double(_start_code(var))}, {c_double(p.low or 0.0)}, {c_double(p.high or 0.0)}, "
                     f"{' | '.join(flags) or '0'}, {c_string(p.range_text())}, {choices}) \\")
    lines.append("")
    if spec.bindings is not None:
        lines += ["/* B(vr, struct, field): the C backend's field of the same name as the variable */",
                  "#define FMU_BINDINGS(B) \\"]
        for var in spec.variables:
            if var.quantity:
                lines.append(f"    B({var.vr}, {spec.bindings[var.causality]}, {var.c_field}) \\")
        lines.append("")
    lines += ["#endif", ""]
    return "\n".join(lines)


# ------------------------------------------------------- modelDescription
def _now() -> str:
    """Build time, UTC (SOURCE_DATE_EPOCH for reproducible builds); not part of the GUID."""
    from datetime import datetime, timezone

    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    moment = datetime.fromtimestamp(int(epoch), timezone.utc) if epoch else datetime.now(timezone.utc)
    return moment.strftime("%Y-%m-%dT%H:%M:%SZ")


def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("drc-cosim")
    except PackageNotFoundError:
        return "0"


def _number(x) -> str:
    return repr(float(x))


def model_description(spec: FmuSpec) -> bytes:
    """``modelDescription.xml`` (FMI 2.0 co-simulation) of `spec`."""
    table = spec.variables
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": spec.model, "guid": spec.guid, "description": spec.description,
        "author": "drc-cosim", "version": _package_version(), "generationTool": spec.generation_tool,
        "generationDateAndTime": _now(),
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": spec.model, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "false"})
    if spec.sources:
        files = ET.SubElement(cs, "SourceFiles")
        for name in spec.sources:
            ET.SubElement(files, "File", {"name": name})
    units = sorted({v.param.unit for v in table if v.param.unit and v.kind == "Real"})
    if units:
        defs = ET.SubElement(root, "UnitDefinitions")
        for unit in units:
            node = ET.SubElement(defs, "Unit", {"name": unit})
            ET.SubElement(node, "BaseUnit", {k: str(e) for k, e in UNITS[unit].items()})
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", {"name": "logStatusError",
                                     "description": "rejected values and calls, failed steps"})
    start, stop, step = spec.experiment
    ET.SubElement(root, "DefaultExperiment", {"startTime": _number(start), "stopTime": _number(stop),
                                              "stepSize": _number(step)})
    variables_node = ET.SubElement(root, "ModelVariables")
    for var in table:
        p = var.param
        attrs = {"name": p.name, "valueReference": str(var.vr), "description": p.description,
                 "causality": var.causality}
        if var.causality == "parameter":
            attrs.update(variability="fixed", initial="exact")
        elif var.causality == "output":
            variability = spec.output_variability if var.kind == "Real" else "discrete"
            attrs.update(variability=variability, initial="calculated")
        else:
            attrs.update(variability="continuous" if var.kind == "Real" else "discrete")
        node = ET.SubElement(variables_node, "ScalarVariable", attrs)
        typed = {}
        if var.causality != "output":
            typed["start"] = ("true" if p.default else "false") if p.kind is bool else (
                p.default if p.kind is str else str(int(p.default)) if p.kind is int else _number(p.default))
        if var.kind in ("Real", "Integer"):
            if var.kind == "Real" and p.unit:
                typed["unit"] = p.unit
            number = _number if var.kind == "Real" else (lambda x: str(int(x)))
            if p.low is not None and not p.low_open:
                typed["min"] = number(p.low)
            if p.high is not None and not p.high_open:
                typed["max"] = number(p.high)
        ET.SubElement(node, var.kind, typed)
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for var in table:
        if var.causality == "output":
            # outputs at t + h depend on the inputs held over [t, t + h), never on the inputs at
            # the same instant: no direct feed-through, so no algebraic loop through a feedback
            ET.SubElement(outputs, "Unknown", {"index": str(var.vr + 1), "dependencies": ""})
            deps = spec.dependencies.get(var.vr)
            attrs = {"index": str(var.vr + 1)}
            if deps is not None:
                attrs["dependencies"] = " ".join(str(vr + 1) for vr in deps)
            ET.SubElement(initial, "Unknown", attrs)
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


# ----------------------------------------------------------- documentation
def documentation_html(spec: FmuSpec, requirements_html: str) -> str:
    """``documentation/index.html``: what the FMU does and every variable with unit, start and range."""
    rows = []
    for var in spec.variables:
        p = var.param
        start = "" if var.causality == "output" else p.default
        allowed = "" if var.causality == "output" else p.range_text()
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in (
            p.name, var.vr, var.causality, p.unit or "", start, allowed, p.description)) + "</tr>")
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(spec.model)}</title>
<style>body{{font-family:sans-serif;max-width:64em}} td,th{{border:1px solid #ccc;padding:2px 6px}}
table{{border-collapse:collapse}}</style></head><body>
<h1>{html.escape(spec.model)}</h1>
<p>{html.escape(spec.description)}</p>
{spec.body_html}
{FMI_RULES_HTML}
<h2>Requirements</h2>{requirements_html}
<h2>Variables</h2>
<table><tr><th>name</th><th>vr</th><th>causality</th><th>unit</th><th>start</th><th>allowed</th>
<th>description</th></tr>
{chr(10).join(rows)}
</table></body></html>
"""


# ======================================================================= DRC
DRC_DESCRIPTION = ("Delayed Reference Control outer loop (Caracciolo, Richiedei, Trevisani 2018): gauge strains "
                   "in, delayed position reference out; native C, FMI 2.0 co-simulation.")
"""The DRC FMU's model description attribute and the first line of its documentation page."""

DRC_STEP = 1e-3
"""DefaultExperiment stepSize [s]: the paper's 1 kHz outer loop, as the README runs it."""

DRC_STOP = 4.0
"""DefaultExperiment stopTime [s]: the paper's move and the settling of its delay."""

DRC_BINDINGS = {"parameter": "DrcParams", "input": "DrcInputs", "output": "DrcOutputs"}
"""The C structs of drc_law.h whose fields the DRC FMU's variables bind to, by causality."""


def _scalar(param: Param, name: str, value, description: str | None = None) -> Param:
    return Param(name, value, unit=param.unit, description=description or param.description, low=param.low,
                 high=param.high, low_open=param.low_open, high_open=param.high_open, choices=param.choices)


def drc_variables(params) -> tuple[FmuVar, ...]:
    """Every DRC FMU scalar in value-reference order: inputs, outputs, then the parameters.

    Each is bound to the C field of its base name (``k_crank`` -> ``k[0]``, ``A_dir[1,2]`` ->
    ``A_dir[0][1]``, ``q_ref`` -> ``q_ref[0]``, ``tau`` -> ``tau``): the declaration's name is
    the C name, so a declared parameter needs only its field in ``drc_law.h``.
    """
    from ..control.parameters import VECTOR_FIELDS, scalar_parameters, signals

    rows = []
    seen: dict[str, int] = {}

    def add(param, causality, quantity, shape):
        k = seen.get(quantity, 0)
        seen[quantity] = k + 1
        index = ()
        if shape:
            index = tuple(int(i) for i in np.unravel_index(k, shape))   # row-major, as declared
        rows.append(FmuVar(len(rows), param, causality, quantity, index))

    # inputs and outputs as the declaration lists them (name, causality, C field and its shape)
    for decl, causality, base, shape in signals(params):
        add(_scalar(decl, decl.name, decl.default, decl.description), causality, base, shape)
    for name, decl, value in scalar_parameters(params):
        quantity = "k" if decl.name == "gains" else decl.name
        description = decl.description
        if decl.name == "gains":
            description = f"gain of gauge {name[2:]} (G0 = G_dir diag(k))"
        shape = params.shape(decl.name) if decl.name in VECTOR_FIELDS else ()
        add(_scalar(decl, name, value, description), "parameter", quantity, shape)
    return tuple(rows)


def drc_config_header(params, model: str) -> str:
    """``drc_config.h``: the build constants of the C law (r, n, plan mode, history)."""
    from ..control.motion import PROFILES
    from ..control.parameters import MAX_SAMPLES_PER_STEP

    return "\n".join([
        "/* Generated by drc_fmu/fmi/description.py from the DRC declaration",
        " * (drc_fmu/control/parameters.py). Do not edit: rebuild the FMU. */",
        "#ifndef DRC_CONFIG_H", "#define DRC_CONFIG_H", "",
        f"#define DRC_R {params.r}            /* actuated rigid DOFs: {', '.join(params.actuators)} */",
        f"#define DRC_N {params.n}            /* strain gauges: {', '.join(params.gauges)} */",
        f"#define DRC_PLAN_INPUT {int(params.plan == 'input')}",
        f"#define DRC_HISTORY {params.history if params.plan == 'input' else 1}",
        f"#define DRC_MAX_SAMPLES_PER_STEP {float(MAX_SAMPLES_PER_STEP)!r}",
        f"#define DRC_PROFILE_COUNT {len(PROFILES)}",
        "#define DRC_PROFILE_NAMES { " + ", ".join(c_string(p) for p in PROFILES) + " }",
        f"/* modelIdentifier {model} */", "", "#endif", ""])


def _drc_dependencies(params, table) -> dict:
    """Parameters an output's value at the start time depends on (0-based value references)."""
    plan = {"q_start", "q_end", "t_start", "t_motion", "profile", "accel_fraction"}
    deps = {}
    for var in table:
        if var.causality != "output":
            continue
        if var.quantity in ("tau", "l", "dq", "strain_dyn"):
            deps[var.vr] = ()                  # tau(t0) = 0, l(t0) = t0, dq(t0) = 0, no strain used yet
            continue
        wanted = plan
        if params.plan == "input":
            wanted = {"q_start"} if var.quantity == "q_ref" else set()   # the rest sample (t0, q_start, 0)
        joint = None if params.r == 1 else var.param.name.rsplit("_", 1)[-1]
        out = []
        for other in table:
            if other.causality != "parameter" or other.quantity not in wanted:
                continue
            if joint and other.quantity in ("q_start", "q_end") and not other.param.name.endswith("_" + joint):
                continue
            out.append(other.vr)
        deps[var.vr] = tuple(out)
    return deps


def _drc_body(params) -> str:
    from ..control.parameters import BUILTIN_ONLY

    plan = ("the user's planner writes q_plan and qd_plan; the FMU keeps the last "
            f"{params.history} samples (cubic Hermite between them, first-order extrapolation after the "
            "latest, rest before the first; an error if tau reaches further back than the buffer)"
            if params.plan == "input" else
            "built in: q_plan(l) = q_start + (q_end - q_start) s(l), one normalized law for every actuator"
            + (" (" + ", ".join(sorted(BUILTIN_ONLY)) + ")"))
    return f"""<p>dtau/dt = -I_cut tau - (beta<sup>T</sup> A eps) / (beta<sup>T</sup> C beta + psi), A = A_dir diag(k),
l = t - tau, q_ref = q_plan(l), beta = dq_plan/dl, qd_ref = beta dl/dt; explicit RK4 on a fixed grid of
sample_period; inputs held over each step; outputs of the last sample instant (no direct feed-through).
r = {params.r} actuator(s) ({html.escape(', '.join(params.actuators))}), n = {params.n} gauge(s)
({html.escape(', '.join(params.gauges))}). Plan: {html.escape(plan)}.</p>"""


DRC_REQUIREMENTS_HTML = """<p>None at run time: C99 and libm. The sources/ folder compiles on any platform
with the FMI 2.0 headers.</p>"""


def drc_spec(params, model: str, guid: str, description: str | None = None, sources: tuple = ()) -> FmuSpec:
    """The DRC FMU of `params` (a `DRCParameters`) as an :class:`FmuSpec`."""
    table = drc_variables(params)
    return FmuSpec(model=model, guid=guid, description=description or DRC_DESCRIPTION, variables=table,
                   sources=sources, bindings=DRC_BINDINGS, experiment=(0.0, DRC_STOP, DRC_STEP),
                   output_variability="discrete", body_html=_drc_body(params),
                   dependencies=_drc_dependencies(params, table), generation_tool="drc-cosim native_build")
