"""The native C DRC FMU as a tool chain sees it: metadata, FMI rules, errors, state, reload.

Every test drives the built `.fmu` through FMPy's public API or its command line,
as a third party would; the FMU is the one ``drc-cosim build`` writes (`native_build.build`), built once
per test run (tests/conftest.py).
"""

import ctypes
import shutil
import subprocess
import zipfile
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy

from drc_fmu.control.design import parameter_set, preset_start_values
from drc_fmu.control.drc import DelayedReferenceControl, simulate

pytestmark = pytest.mark.fmu

STRAINS = ("strain_crank", "strain_follower")
OUTPUTS = ("q_ref", "qd_ref", "tau", "l", "beta", "dq", "strain_dyn_crank", "strain_dyn_follower")


@pytest.fixture(scope="module")
def fmu(drc_fmu_file):
    """The DRC FMU `native_build.build` wrote into the session's FMU folder (tests only read it)."""
    return drc_fmu_file


@pytest.fixture(scope="module")
def unzipped(fmu, tmp_path_factory):
    return extract(str(fmu), str(tmp_path_factory.mktemp("unzipped")))


def strain(t):
    return 2e-4 + 3e-4 * np.sin(70.0 * t), -2e-4 * np.cos(55.0 * t)


# FMPy's logger proxy (fmpy.logging.addLoggerProxy: it formats the printf-style message in C) keeps
# ONE Python logger for the whole process in a global of its native library, so the logger it is
# given must outlive every FMU that may log through it: one module-level function, never a
# per-instance closure (a collected closure there segfaults the next FMU that logs). It records
# into the list of the Slave with that instance name, or prints as FMPy's default logger does.
_SINKS = {}


def _log(env, instance, status, category, message):
    text = message.decode(errors="replace")
    sink = _SINKS.get(instance.decode(errors="replace") if instance else None)
    if sink is not None:
        sink.append((status, text))
    else:
        print(f"[{status}] {text}")


_LOGGER = fmi2CallbackLoggerTYPE(_log)


class Slave:
    """One FMU2Slave instance with name-based access and the FMI messages it logged."""

    def __init__(self, unzipped, fmu, name="drc"):
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=unzipped,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        # capture the FMU's log instead of printing it (the FMU copies the callbacks at instantiation)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        addLoggerProxy(ctypes.byref(self._callbacks))
        _SINKS[name] = self.messages
        self.slave.instantiate(loggingOn=False, callbacks=self._callbacks)

    def start(self, **values):
        s = self.slave
        s.setupExperiment(startTime=0.0)
        for name, value in values.items():
            self.set(name, value)
        s.enterInitializationMode()
        s.exitInitializationMode()

    def set(self, name, value):
        if isinstance(value, str):
            self.slave.setString([self.vr[name]], [value])
        elif isinstance(value, bool):
            self.slave.setBoolean([self.vr[name]], [value])
        else:
            self.slave.setReal([self.vr[name]], [value])

    def get(self, *names):
        return self.slave.getReal([self.vr[n] for n in names])

    def run(self, k0, n, h=1e-3):
        """Steps k0 .. k0 + n - 1 of the grid t_k = k h; the outputs after each."""
        out = []
        for k in range(k0, k0 + n):
            t = k * h
            self.slave.setReal([self.vr[s] for s in STRAINS], list(strain(t)))
            self.slave.doStep(t, h)
            out.append(self.get(*OUTPUTS))
        return np.array(out)

    def free(self):
        self.slave.freeInstance()


def expect_error(call, slave, *texts):
    """`call` returns fmi2Error (FMPy raises) and the log names every text."""
    slave.messages.clear()
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == 3                      # fmi2Error
    logged = " | ".join(m for _, m in slave.messages)
    for text in texts:
        assert text in logged, logged
    return logged


# ---------------------------------------------------------------- metadata
def test_model_description_a_tool_chain_reads(fmu, unzipped):
    md = read_model_description(str(fmu), validate=True)
    cs = md.coSimulation
    assert md.description and md.description.startswith("Delayed Reference Control")
    assert cs.needsExecutionTool is False and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert float(md.defaultExperiment.stepSize) == 1e-3 and float(md.defaultExperiment.stopTime) == 4.0
    names = [v.name for v in md.modelVariables]
    assert [v.name for v in md.modelVariables if v.causality == "input"] == [*STRAINS, "q_meas", "dq_gate"]
    assert [v.name for v in md.modelVariables if v.causality == "output"] == list(OUTPUTS)
    assert {"k_crank", "k_follower", "A_dir[1,1]", "C[1,1]", "profile"} <= set(names)
    # every start value is the paper's controller b (one home: the declaration)
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    for name, value in preset_start_values("b").items():
        assert str(starts[name]).lower() == str(value).lower() or float(starts[name]) == value, name
    # no output depends on an input at the same instant (a sampled controller)
    assert all(u.dependencies == [] for u in md.outputs)
    root = ET.parse(f"{unzipped}/modelDescription.xml").getroot()
    initial = {names[int(u.get("index")) - 1]: u.get("dependencies").split()
               for u in root.find("ModelStructure/InitialUnknowns")}
    assert initial["tau"] == [] and initial["l"] == []
    assert {names[int(i) - 1] for i in initial["q_ref"]} == {"q_start", "q_end", "t_start", "t_motion",
                                                               "profile", "accel_fraction"}
    # a source FMU: the C files listed, no Python anywhere
    assert [f.get("name") for f in root.find("CoSimulation/SourceFiles")] == ["fmi2_core.c", "model.c", "drc_law.c",
                                                                               "drc_plan.c", "drc_correction.c"]
    with zipfile.ZipFile(fmu) as z:
        files = z.namelist()
    assert {"sources/drc_law.c", "sources/drc_plan.c", "sources/fmi2_core.c", "sources/model.c",
            "sources/model.h", "sources/fmu_config.h", "sources/drc_config.h", "sources/drc_law.h", "sources/drc_plan.h",
            "sources/drc_correction.c", "sources/drc_correction.h", "sources/drc_maps.h",
            "binaries/linux64/DelayedReferenceControl.so", "documentation/index.html"} <= set(files)
    assert not any(f.endswith(".py") for f in files)
    ldd = subprocess.run(["ldd", f"{unzipped}/binaries/linux64/DelayedReferenceControl.so"],
                         capture_output=True, text=True).stdout
    assert "python" not in ldd.lower()


def test_fmpy_validate_and_info(fmu):
    fmpy = [shutil.which("fmpy")]
    proc = subprocess.run([*fmpy, "validate", str(fmu)], capture_output=True, text=True)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr
    info = subprocess.run([*fmpy, "info", str(fmu)], capture_output=True, text=True).stdout
    assert "Description        Delayed Reference Control" in info and "Description        None" not in info


def test_the_source_fmu_compiles_with_fmpy_build(fmu, tmp_path):
    """Any tool can build the binary from sources/: here FMPy's CMake-based builder."""
    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed (an optional external tool)")
    from fmpy.build import build_platform_binary

    folder = tmp_path / "source_only"
    with zipfile.ZipFile(fmu) as src:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                src.extract(item, folder)
    (tmp_path / "cmake").mkdir()
    build_platform_binary(folder, build_dir=tmp_path / "cmake")
    assert (folder / "binaries" / "linux64" / "DelayedReferenceControl.so").is_file()
    copy = shutil.make_archive(str(tmp_path / "rebuilt"), "zip", folder)
    t = np.arange(0.0, 1.5 + 1e-9, 1e-3)
    signal = np.array([(x, *strain(x)) for x in t], dtype=[("time", float)] + [(s, float) for s in STRAINS])
    a = simulate_fmu(str(copy), stop_time=1.5, step_size=1e-3, output_interval=1e-3, input=signal)
    b = simulate_fmu(str(fmu), stop_time=1.5, step_size=1e-3, output_interval=1e-3, input=signal)
    assert np.max(np.abs(a["tau"])) > 1e-3
    for name in OUTPUTS:
        np.testing.assert_array_equal(a[name], b[name])


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize("name, value, text", [
    ("I_cut", -1.0, "I_cut = -1 rejected: must be in [0, inf)"),
    ("psi", float("nan"), "psi = nan rejected: must be a finite number in (0, inf)"),
    ("k_crank", float("inf"), "k_crank = inf rejected: must be a finite number"),
    ("t_motion", 0.0, "t_motion = 0 rejected: must be in (0, inf)"),
    ("accel_fraction", 0.6, "accel_fraction = 0.6 rejected: must be in (0, 0.5]"),
    ("profile", "sine", "profile = 'sine' rejected: must be one of 'trapezoidal', 'poly345', 'cycloidal'"),
])
def test_a_bad_parameter_is_refused_with_its_name_value_and_range(fmu, unzipped, name, value, text):
    s = Slave(unzipped, fmu)
    s.slave.setupExperiment(startTime=0.0)
    expect_error(lambda: s.set(name, value), s, text)
    # after fmi2Error only getters, SetFMUstate, Reset and Free: Reset recovers
    expect_error(lambda: s.slave.enterInitializationMode(), s, "not allowed in phase error")
    s.slave.reset()
    s.start()
    assert s.run(0, 700)[-1, 2] != 0.0
    s.free()


def test_a_bad_input_stops_the_run_and_a_saved_state_recovers_it(fmu, unzipped):
    s = Slave(unzipped, fmu)
    s.start()
    s.run(0, 600)
    saved = s.slave.getFMUstate()
    expect_error(lambda: s.slave.setReal([s.vr["strain_crank"]], [float("nan")]), s,
                 "strain_crank = nan rejected: must be a finite number in [-0.01, 0.01]")
    expect_error(lambda: s.slave.doStep(0.6, 1e-3), s, "fmi2DoStep: not allowed in phase error")
    s.slave.setFMUstate(saved)
    expect_error(lambda: s.set("strain_follower", 0.02), s, "strain_follower = 0.02 rejected: must be in [-0.01, 0.01]")
    s.slave.setFMUstate(saved)
    expect_error(lambda: s.set("k_crank", 1.0), s, "k_crank is a fixed parameter")
    s.slave.setFMUstate(saved)
    expect_error(lambda: s.set("tau", 1.0), s, "tau is an output")
    s.slave.setFMUstate(saved)
    out = s.run(600, 400)
    s.free()
    ref = Slave(unzipped, fmu)
    ref.start()
    np.testing.assert_array_equal(ref.run(0, 1000)[600:], out)
    ref.free()


@pytest.mark.parametrize("t, h, text", [
    (0.1, 0.0, "communicationStepSize = 0 s rejected: must be a finite number in (0, inf)"),
    (0.1, -1e-3, "communicationStepSize = -0.001 s rejected"),
    (0.1, float("nan"), "communicationStepSize = nan s rejected"),
    (0.05, 1e-3, "currentCommunicationPoint = 0.05 s rejected: the FMU is at t = 0.1 s (time must not go backwards)"),
    (0.2, 1e-3, "(steps must be contiguous)"),
])
def test_bad_steps_are_refused(fmu, unzipped, t, h, text):
    s = Slave(unzipped, fmu)
    s.start()
    s.run(0, 100)
    expect_error(lambda: s.slave.doStep(t, h), s, text)
    s.free()


def test_calls_out_of_order_are_refused(fmu, unzipped):
    s = Slave(unzipped, fmu)
    expect_error(lambda: s.slave.doStep(0.0, 1e-3), s, "fmi2DoStep: not allowed in phase instantiated")
    s.slave.reset()
    s.slave.setupExperiment(startTime=0.0)
    expect_error(lambda: s.slave.exitInitializationMode(), s, "fmi2ExitInitializationMode: not allowed")
    s.slave.reset()
    s.start()
    expect_error(lambda: s.slave.setupExperiment(startTime=0.0), s, "not allowed in phase step mode")
    s.slave.reset()
    s.start()
    s.slave.terminate()
    expect_error(lambda: s.slave.doStep(0.0, 1e-3), s, "not allowed in phase terminated")
    s.free()


def test_inconsistent_parameters_are_refused_at_initialization(fmu, unzipped):
    s = Slave(unzipped, fmu)
    s.slave.setupExperiment(startTime=0.0)
    s.set("q_end", 0.0)
    s.slave.enterInitializationMode()
    expect_error(lambda: s.slave.exitInitializationMode(), s, "q_end = q_start = 0 rad with drc_enabled")
    s.slave.reset()
    s.slave.setupExperiment(startTime=0.0)
    s.set("C[1,1]", -1.0)
    s.slave.enterInitializationMode()
    expect_error(lambda: s.slave.exitInitializationMode(), s, "C must be symmetric positive semi-definite")
    s.free()


def test_a_start_time_too_large_for_the_sample_grid_is_refused(fmu, unzipped):
    s = Slave(unzipped, fmu)
    s.slave.setupExperiment(startTime=1e300)
    s.slave.enterInitializationMode()
    expect_error(lambda: s.slave.exitInitializationMode(), s, "startTime = 1e+300 s rejected: too large")
    s.free()


def test_fmpy_cli_exits_non_zero_and_prints_the_reason_without_debug_logging(fmu, tmp_path):
    fmpy = shutil.which("fmpy")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,strain_crank,strain_follower\n0,0,0\n0.5,nan,0\n1,0,0\n")
    cases = [(["--input-file", str(bad)], "[ERROR] fmi2SetReal: strain_crank = nan rejected"),
             (["--start-values", "profile", "sine"], "[ERROR] fmi2SetString: profile = 'sine' rejected: must "
                                                     "be one of 'trapezoidal', 'poly345', 'cycloidal'"),
             (["--start-values", "I_cut", "-1"], "[ERROR] fmi2SetReal: I_cut = -1 rejected: must be in [0, inf)")]
    for args, text in cases:
        proc = subprocess.run([fmpy, "simulate", str(fmu), *args, "--output-file", str(tmp_path / "o.csv")],
                              capture_output=True, text=True)
        assert proc.returncode != 0, proc.stdout
        assert text in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    # FMPy doubles the DefaultExperiment's 1 ms until a run has <= 1000 intervals (4 ms for 4 s)
    for args, rows in (([], 1002), (["--output-interval", "1e-3"], 4002)):
        good = subprocess.run([fmpy, "simulate", str(fmu), *args, "--output-file", str(tmp_path / "o.csv")],
                              capture_output=True, text=True)
        assert good.returncode == 0 and len((tmp_path / "o.csv").read_text().splitlines()) == rows


# -------------------------------------------------------- state and reload
def test_state_and_serialized_state_replay_bit_exactly(fmu, unzipped):
    s = Slave(unzipped, fmu)
    s.start()
    s.run(0, 650)                               # inside the move: tau != 0
    state = s.slave.getFMUstate()
    blob = s.slave.serializeFMUstate(state)
    first = s.run(650, 900)
    s.slave.setFMUstate(state)
    again = s.run(650, 900)
    s.slave.freeFMUstate(state)
    other = Slave(unzipped, fmu, "other")         # a second instance takes the serialized state
    other.start()
    restored = other.slave.deSerializeFMUstate(blob)
    other.slave.setFMUstate(restored)
    third = other.run(650, 900)
    assert np.max(np.abs(first[:, 2])) > 1e-3
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, third)
    expect_error(lambda: other.slave.deSerializeFMUstate(blob[:-1]), other, "a state of this FMU has")
    other.free()
    s.free()


def test_reset_gives_the_run_again(fmu, unzipped):
    s = Slave(unzipped, fmu)
    s.start(k_crank=-80.0)
    first = s.run(0, 1500)
    s.slave.reset()
    s.start(k_crank=-80.0)
    np.testing.assert_array_equal(first, s.run(0, 1500))
    s.free()


def test_many_instances_are_independent_and_1000_cycles_run(fmu, unzipped):
    slaves = [Slave(unzipped, fmu, f"drc{i}") for i in range(5)]
    for i, s in enumerate(slaves):
        s.start(k_crank=-20.0 * (i + 1))
    runs = [s.run(0, 1300) for s in slaves]
    peaks = [np.max(np.abs(r[:, 2])) for r in runs]
    assert all(a < b for a, b in zip(peaks, peaks[1:]))           # more gain, more delay
    alone = Slave(unzipped, fmu)
    alone.start(k_crank=-60.0)
    np.testing.assert_array_equal(alone.run(0, 1300), runs[2])
    for s in [*slaves, alone]:
        s.free()
    s = Slave(unzipped, fmu)                      # one loaded library, 1000 instances in turn
    for _ in range(1000):
        s.start()
        assert s.run(0, 2)[-1, 3] == 2e-3
        s.slave.fmi2FreeInstance(s.slave.component)
        s.slave.instantiate(loggingOn=False, callbacks=s._callbacks)
    s.free()


def test_simulate_fmu_on_the_same_path_20_times_equals_the_python_core(fmu):
    t = np.arange(0.0, 2.0 + 1e-9, 1e-3)
    eps = np.array([strain(x) for x in t])
    signal = np.array([(x, *e) for x, e in zip(t, eps)], dtype=[("time", float)] + [(s, float) for s in STRAINS])
    ref = simulate(DelayedReferenceControl(parameter_set("b")), t, eps[:-1])
    for _ in range(20):
        r = simulate_fmu(str(fmu), stop_time=2.0, step_size=1e-3, output_interval=1e-3, input=signal)
        for i, name in enumerate(OUTPUTS):
            np.testing.assert_array_equal(r[name], ref[:, i], err_msg=name)
