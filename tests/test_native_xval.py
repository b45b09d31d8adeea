"""Cross-validation: the C FMU and the Python controller agree bit for bit on every output.

Hypothesis draws the parameters (the delay law, the plan and its shaper, the correction and the
strain the law reads), the strain record, the measured angle, the correction's gate (and the
planner's record), and the sequence of communication steps; each example runs the C FMU
through FMPy's FMU2Slave and the Python controller (`drc_fmu.control.drc`) on the same inputs,
for (r, n) = (1, 2) with the four-bar's strain maps and (2, 3) with constant (modal) and
tabulated maps, built-in plan and planner-input mode.
"""

import dataclasses

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drc_fmu.control.design import parameter_set
from drc_fmu.control.drc import DelayedReferenceControl
from drc_fmu.control.motion import PROFILES
from drc_fmu.control.parameters import SHAPERS, DRCParameters, from_start_values, start_values
from drc_fmu.control.strain_maps import StrainMaps, modal_maps
from drc_fmu.fmi.native_build import build_fmu

pytestmark = pytest.mark.fmu

RTOL = 0.0
"""The C law repeats the Python one operation by operation: no difference is allowed."""


def two_axis(plan="builtin"):
    """A made-up (r, n) = (2, 3) controller: e = 4 elastic coordinates, random but fixed couplings.

    Built-in plan: the constant maps of a modal model; planner mode: a 5-posture table."""
    rng = np.random.default_rng(3)
    M = rng.normal(0.0, 0.2, (4, 2))
    S = rng.normal(0.0, 1e-3, (3, 4))
    if plan == "builtin":
        maps = modal_maps(M, np.array([30.0, 60.0, 90.0, 140.0]), S, static=(1e-5, -2e-5, 3e-6))
    else:
        maps = StrainMaps(-1.0, 1.5, rng.normal(0.0, 1e-4, (5, 3)), rng.normal(0.0, 1e-5, (5, 3, 2)),
                          rng.normal(0.0, 1e-6, (5, 3, 2)), "made-up table")
    return DRCParameters.from_model(M, (1.0, -0.5, 2.0), G_dir=rng.normal(0.0, 1.0, (4, 3)),
                                    gauges=("root", "mid", "tip"), actuators=("shoulder", "elbow"),
                                    q_start=(0.1, -0.2), q_end=(0.9, 0.3), plan=plan, history=512, maps=maps)


CASES = {"paper": parameter_set("b"), "paper-planner": dataclasses.replace(parameter_set("b"), plan="input"),
         "two-axis": two_axis(), "two-axis-planner": two_axis("input")}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("xval")
    built = {}
    for name, params in CASES.items():
        fmu = build_fmu(params, out / f"{name.replace('-', '_')}.fmu", quiet=True)
        built[name] = (fmu, extract(str(fmu), str(out / name)), read_model_description(str(fmu)))
    return built


def run_fmu(fmu, unzipped, md, values, times, inputs, names):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="x")
    s.instantiate()
    try:
        s.setupExperiment(startTime=times[0])
        for name, value in values.items():
            if isinstance(value, str):
                s.setString([vr[name]], [value])
            elif isinstance(value, bool):
                s.setBoolean([vr[name]], [value])
            else:
                s.setReal([vr[name]], [float(value)])
        s.enterInitializationMode()
        s.exitInitializationMode()
        rows = [s.getReal([vr[o] for o in outputs])]
        refs = [vr[n] for n in names]
        for k in range(len(times) - 1):
            s.setReal(refs, list(inputs[k]))
            s.doStep(times[k], times[k + 1] - times[k])
            rows.append(s.getReal([vr[o] for o in outputs]))
        s.terminate()
    finally:
        s.freeInstance()
    return outputs, np.array(rows)


def fed(params):
    """The inputs the records drive: every input (strains, planner inputs, q_meas, dq_gate)."""
    return DelayedReferenceControl(params).inputs


def run_python(params, times, inputs, outputs):
    c = DelayedReferenceControl(params, t0=times[0])
    names = fed(params)
    rows = [[c.output()[o] for o in outputs]]
    for k in range(len(times) - 1):
        out = c.step(times[k], times[k + 1] - times[k], dict(zip(names, inputs[k])))
        rows.append([out[o] for o in outputs])
    return outputs, np.array(rows)


def assert_agree(py, c):
    scale = np.maximum(np.abs(py), 1e-300)
    rel = np.abs(c - py) / scale
    worst = np.unravel_index(np.argmax(np.where(np.abs(c - py) > 0, rel, 0)), rel.shape)
    ok = (np.abs(c - py) <= RTOL * np.abs(py)) | (c == py)
    assert ok.all(), f"C {c[worst]!r} vs Python {py[worst]!r} at {worst}"


@st.composite
def experiment(draw, params: DRCParameters):
    n = params.n
    scale = draw(st.floats(0.2, 5.0))
    changes = dict(
        gains=np.array(params.array("gains")) * scale * np.array(draw(st.lists(st.sampled_from([-1.0, 1.0]),
                                                                              min_size=n, max_size=n))),
        psi=draw(st.sampled_from([1e-6, 1e-5, 1e-4, 1e-3, 1e-2])),
        I_cut=draw(st.floats(0.0, 5.0)),
        sample_period=draw(st.sampled_from([1e-3, 5e-4, 2e-3])),
        drc_enabled=draw(st.sampled_from([True, True, True, False])),
        drc_strain=draw(st.sampled_from(["raw", "dynamic"])),
        map_angle=draw(st.sampled_from(["reference", "measured"])),
        dq_enabled=draw(st.booleans()),
        dq_gain=np.array(draw(st.lists(st.floats(-60.0, 60.0), min_size=params.r * params.n,
                                       max_size=params.r * params.n))).reshape(params.r, params.n),
        dq_wp=draw(st.floats(5.0, 400.0)), dq_zp=draw(st.floats(0.05, 2.0)), dq_wh=draw(st.floats(0.5, 50.0)),
        dq_max=draw(st.sampled_from([1e-5, 2e-4, 5e-4, 0.01])), dq_rate_max=draw(st.sampled_from([1e-3, 0.05, 10.0])),
        dq_fade=draw(st.sampled_from([0.0, 1e-3, 0.05, 0.3])),
    )
    if params.plan == "builtin":
        changes.update(profile=draw(st.sampled_from(PROFILES)), accel_fraction=draw(st.floats(0.05, 0.5)),
                       t_start=draw(st.floats(0.0, 0.3)), t_motion=draw(st.floats(0.2, 0.8)),
                       shaper=draw(st.sampled_from(SHAPERS)), shaper_omega=draw(st.floats(10.0, 300.0)),
                       shaper_zeta=draw(st.floats(0.0, 0.3)), shaper_v_tol=draw(st.floats(0.01, 0.2)))
    p = dataclasses.replace(params, **changes)
    steps = draw(st.lists(st.sampled_from([1e-3, 1e-3, 1e-3, 2.5e-4, 3.7e-3, 1e-2]), min_size=50, max_size=250))
    times = np.concatenate([[0.0], np.cumsum(steps)])
    amplitude = draw(st.floats(1e-6, 3e-4))
    blocks = draw(st.lists(st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n), min_size=1, max_size=12))
    idx = (np.arange(len(steps)) * len(blocks)) // len(steps)
    strains = amplitude * np.array(blocks)[idx]
    if params.maps is not None and params.n == 2:      # the four-bar's: around its static strain
        strains = strains + np.array([2.2e-4, -1.5e-5])
    if params.plan == "input":
        # the planner's record: a smooth move per joint, sampled at the communication points
        law = p.motion_laws()
        speed = draw(st.floats(0.5, 3.0))
        plan = np.array([[L.at(t * speed)[0] for L in law] + [L.at(t * speed)[1] * speed for L in law]
                         for t in times[:-1]])
        strains = np.hstack([strains, plan])
    q_meas = np.array(draw(st.lists(st.floats(-0.5, 1.0), min_size=params.r, max_size=params.r)))
    wobble = np.sin(7.0 * times[:-1])[:, None]
    gate = np.clip(draw(st.floats(-1.0, 2.0)) + wobble, 0.0, 1.0)
    inputs = np.hstack([strains, q_meas + 0.1 * wobble, gate])
    return p, times, inputs


def check_case(fmus, name, data):
    params, times, inputs = data
    fmu, unzipped, md = fmus[name]
    values = start_values(params)
    assert start_values(from_start_values(CASES[name], values)) == values
    names_c, c = run_fmu(fmu, unzipped, md, values, times, inputs, fed(params))
    names_py, py = run_python(params, times, inputs, names_c)
    assert_agree(py, c)
    return py


SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                            HealthCheck.too_slow])


@SETTINGS
@given(data=experiment(CASES["paper"]))
def test_paper_controller_r1_n2(fmus, data):
    check_case(fmus, "paper", data)


@SETTINGS
@given(data=experiment(CASES["two-axis"]))
def test_two_axis_controller_r2_n3(fmus, data):
    check_case(fmus, "two-axis", data)


@SETTINGS
@given(data=experiment(CASES["paper-planner"]))
def test_planner_input_r1_n2(fmus, data):
    check_case(fmus, "paper-planner", data)


@SETTINGS
@given(data=experiment(CASES["two-axis-planner"]))
def test_planner_input_r2_n3(fmus, data):
    check_case(fmus, "two-axis-planner", data)


def test_the_cross_validation_sees_the_law_act(fmus):
    """Not vacuous: on a fixed record the delay is far from 0 and both agree."""
    p = dataclasses.replace(CASES["two-axis"], gains=np.array([400.0, -200.0, 800.0]), dq_enabled=True,
                            dq_gain=np.array([[20.0, -5.0, 3.0], [-4.0, 10.0, 1.0]]), drc_strain="dynamic")
    times = np.arange(0.0, 1.2 + 1e-9, 1e-3)
    strains = 2e-4 * np.column_stack([np.sin(30 * times[:-1]), np.cos(41 * times[:-1]), np.sin(17 * times[:-1])])
    inputs = np.hstack([strains, np.zeros((len(times) - 1, 2)), np.ones((len(times) - 1, 1))])
    py = check_case(fmus, "two-axis", (p, times, inputs))
    outputs = DelayedReferenceControl(p).outputs
    assert np.max(np.abs(py[:, outputs.index("tau")])) > 1e-3
    assert np.max(np.abs(py[:, outputs.index("dq_shoulder")])) > 1e-5


@SETTINGS
@given(data=experiment(CASES["paper"]))
def test_the_c_law_through_ctypes_is_the_python_controller(data):
    """`NativeControl` (the C law in Python, the study's fast path) equals the Python controller."""
    from drc_fmu.control.native_law import NativeControl

    params, times, inputs = data
    fast, oracle = NativeControl(params, times[0]), DelayedReferenceControl(params, times[0])
    names = oracle.inputs
    assert fast.output() == oracle.output()
    for k in range(len(times) - 1):
        row = dict(zip(names, inputs[k].tolist()))
        h = times[k + 1] - times[k]
        assert fast.step(times[k], h, row) == oracle.step(times[k], h, row)
    saved = fast.get_state()
    after = fast.step(times[-1], 1e-3, row)
    fast.set_state(saved)
    assert fast.step(times[-1], 1e-3, row) == after
