"""FMI 2.0 conformance of the native DRC FMU: checkers, declared structure, statuses, call sequences.

Written as a third party would: the ``.fmu`` file (built once per module as ``drc-cosim build``
builds it), FMPy's ctypes wrapper ``FMU2Slave``, ``fmpy validate``, ``fmutool -check``, and the
ranges the FMU itself declares in its modelDescription. What "correct status" means here is
FMI 2.0 plus what the DRC FMU promises (docs/design.md §4): a bad value (NaN, inf, outside the
declared min/max, an unknown enumeration name) in fmi2Set* is fmi2Error with the variable's
name in the log; a zero, negative or non-finite step, a step from a time that is not the
FMU's, or a call out of order is fmi2Error; after fmi2Error a host may only read, reset, restore
an earlier state or free, and fmi2Reset and fmi2SetFMUstate recover.

The hypothesis state machine drives random call sequences through ctypes and checks each
status against that oracle; the libFuzzer harness (benchmarks/fuzz, docs/conformance.md) does
the same on the C sources with ASan/UBSan, without an oracle but far longer.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

pytestmark = pytest.mark.fmu

INPUTS = ("strain_crank", "strain_follower")
OUTPUTS = ("q_ref", "qd_ref", "tau", "l", "beta", "dq", "strain_dyn_crank", "strain_dyn_follower")
OK, WARNING, DISCARD, ERROR, FATAL = range(5)


@pytest.fixture(scope="module")
def drc_fmu(drc_fmu_file) -> Path:
    """The DRC FMU, built by ``drc-cosim build`` once per test run (a failing build fails the tests)."""
    return drc_fmu_file


@pytest.fixture(scope="module")
def unzipped(drc_fmu, tmp_path_factory) -> str:
    from fmpy import extract

    return extract(str(drc_fmu), unzipdir=str(tmp_path_factory.mktemp("unzipped")))


@pytest.fixture(scope="module")
def md(drc_fmu):
    from fmpy import read_model_description

    return read_model_description(str(drc_fmu))


# FMPy's logger proxy (fmpy.logging.addLoggerProxy, which formats the varargs in C) keeps ONE
# process-global pointer to the Python logger it wraps, and every FMU2Slave instantiated later
# with FMPy's default callbacks logs through it. A logger handed to it must therefore live as long
# as the process and behave like FMPy's default for instances that are not ours: a per-instance
# logger, freed with its instance, crashes the next FMU in the process that logs (SIGSEGV).
_LOGS: dict[str, list[tuple[int, str]]] = {}
_CALLBACKS = None


def _route(component, instance, status, category, message):
    from fmpy.fmi1 import printLogMessage

    log = _LOGS.get(instance.decode("utf-8", "replace"))
    if log is None:
        printLogMessage(component, instance, status, category, message)
    else:
        log.append((status, message.decode("utf-8", "replace")))


def _callbacks():
    """The module's one set of callbacks, created once and never freed (see above)."""
    global _CALLBACKS
    if _CALLBACKS is None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy.logging import addLoggerProxy

        _CALLBACKS = fmi2CallbackFunctions()
        _CALLBACKS.logger = fmi2CallbackLoggerTYPE(_route)
        _CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        _CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(_CALLBACKS))
    return _CALLBACKS


class Instance:
    """One FMU2Slave whose calls return the FMI status instead of raising, with the FMU's log."""

    _count = 0

    def __init__(self, md, unzipped: str, name: str = "drc"):
        from fmpy.fmi2 import FMU2Slave

        Instance._count += 1
        self.name = f"{name}-{Instance._count}"          # unique: the log is routed by instance name
        self.log: list[tuple[int, str]] = _LOGS.setdefault(self.name, [])
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=self.name)
        self.fmu.instantiate(callbacks=_callbacks())

    def call(self, method: str, *args):
        """(status, result) of ``FMU2Slave.<method>(*args)``; FMPy raises on status > Warning."""
        from fmpy.fmi1 import FMICallException

        try:
            return OK, getattr(self.fmu, method)(*args)
        except FMICallException as exc:
            return exc.status, None

    def start(self, start_values=None, t0: float = 0.0) -> None:
        assert self.call("setupExperiment", None, t0)[0] == OK, self.log
        for name, value in (start_values or {}).items():
            setter = "setBoolean" if isinstance(value, bool) else "setString" if isinstance(value, str) else "setReal"
            assert self.call(setter, [self.vr[name]], [value])[0] == OK, (name, value, self.log)
        assert self.call("enterInitializationMode")[0] == OK, self.log
        assert self.call("exitInitializationMode")[0] == OK, self.log

    def outputs(self) -> list[float]:
        status, values = self.call("getReal", [self.vr[k] for k in OUTPUTS])
        assert status == OK, self.log
        return values

    def messages(self) -> str:
        return "\n".join(m for _, m in self.log)

    def free(self) -> None:
        self.fmu.freeInstance()
        _LOGS.pop(self.name, None)


# ------------------------------------------------------------------------------ checkers

def test_fmpy_validate_finds_no_problem(drc_fmu):
    proc = subprocess.run([sys.executable, "-c", "from fmpy.cli import main; main()", "validate", str(drc_fmu)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr


@pytest.mark.skipif(shutil.which("fmutool") is None,
                    reason="fmutool (fmu-manipulation-toolbox, optional external) not installed")
def test_fmutool_check_passes(drc_fmu):
    proc = subprocess.run(["fmutool", "-input", str(drc_fmu), "-check"], capture_output=True, text=True,
                          timeout=120)
    shown = proc.stdout + proc.stderr
    assert proc.returncode == 0, shown
    assert "This FMU seems to be compliant with FMI-2.0" in shown, shown
    assert "No semantic error" in shown, shown


def test_capabilities_declared(drc_fmu):
    root = ET.fromstring(zipfile_read(drc_fmu, "modelDescription.xml"))
    cs = root.find("CoSimulation")
    for flag in ("canGetAndSetFMUstate", "canSerializeFMUstate", "canHandleVariableCommunicationStepSize"):
        assert cs.get(flag) == "true", flag
    assert cs.get("needsExecutionTool", "false") == "false"
    assert cs.get("canBeInstantiatedOnlyOncePerProcess", "false") == "false"
    names = {f.get("name") for f in cs.iter("File")}
    assert names, "a source FMU lists its <SourceFiles>"
    with zipfile.ZipFile(drc_fmu) as z:
        assert {f"sources/{n}" for n in names} <= set(z.namelist())


def zipfile_read(path: Path, member: str) -> bytes:
    with zipfile.ZipFile(path) as z:
        return z.read(member)


def test_declared_dependencies_are_true(md, unzipped):
    """Every output declares its dependencies; an input it does not list cannot change it at once."""
    deps = {}
    for unknown in md.outputs:
        assert unknown.dependencies is not None, f"{unknown.variable.name}: no dependencies attribute"
        deps[unknown.variable.name] = {d.name for d in unknown.dependencies}
    assert set(deps) == set(OUTPUTS)
    fmu = Instance(md, unzipped)
    try:
        fmu.start()
        for k in range(700):                                  # into the move
            fmu.call("setReal", [fmu.vr[n] for n in INPUTS], [2e-4, -1e-4])
            assert fmu.call("doStep", k * 1e-3, 1e-3)[0] == OK, fmu.messages()
        before = dict(zip(OUTPUTS, fmu.outputs()))
        fmu.call("setReal", [fmu.vr[n] for n in INPUTS], [-5e-4, 5e-4])
        after = dict(zip(OUTPUTS, fmu.outputs()))
        for name in OUTPUTS:
            if not deps[name] & set(INPUTS):
                assert after[name] == before[name], f"{name} declares no input dependency but changed"
    finally:
        fmu.free()


# ------------------------------------------------------------------------------ statuses

def real_parameters(md):
    return [v for v in md.modelVariables if v.type == "Real" and v.causality in ("parameter", "input")]


def test_every_bad_real_is_refused_with_its_name(md, unzipped):
    """NaN, +-inf and values beyond the declared min/max: fmi2Error, and the log names the variable."""
    failures = []
    fmu = Instance(md, unzipped)
    try:
        for v in real_parameters(md):
            bad = [math.nan, math.inf, -math.inf]
            if v.min is not None:
                bad.append(float(v.min) - max(1.0, abs(float(v.min))))
            if v.max is not None:
                bad.append(float(v.max) + max(1.0, abs(float(v.max))))
            for value in bad:
                assert fmu.call("reset")[0] == OK
                fmu.call("setupExperiment", None, 0.0)
                fmu.log.clear()
                status, _ = fmu.call("setReal", [v.valueReference], [value])
                if status != ERROR or v.name not in fmu.messages():
                    failures.append(f"{v.name} = {value!r}: status {status}, log {fmu.messages()!r}")
    finally:
        fmu.free()
    assert not failures, "\n".join(failures)


def test_unknown_profile_is_refused_with_the_choices(md, unzipped):
    profile = next(v for v in md.modelVariables if v.name == "profile")
    fmu = Instance(md, unzipped)
    try:
        fmu.call("setupExperiment", None, 0.0)
        value = "trapezodal"
        setter = "setString" if profile.type == "String" else "setInteger"
        status, _ = fmu.call(setter, [profile.valueReference], [value if setter == "setString" else 99])
        assert status == ERROR, fmu.messages()
        assert "profile" in fmu.messages() and "trapezoidal" in fmu.messages(), fmu.messages()
    finally:
        fmu.free()


def test_out_of_order_calls_and_bad_steps_are_refused_and_reset_recovers(md, unzipped):
    fmu = Instance(md, unzipped)
    try:
        assert fmu.call("doStep", 0.0, 1e-3)[0] == ERROR, "doStep before initialization"
        assert fmu.call("reset")[0] == OK
        fmu.start()
        reference = []
        for k in range(5):
            assert fmu.call("doStep", k * 1e-3, 1e-3)[0] == OK
            reference.append(fmu.outputs())
        for t, h in ((5e-3, 0.0), (5e-3, -1e-3), (5e-3, math.nan), (5e-3, math.inf), (2e-3, 1e-3)):
            assert fmu.call("doStep", t, h)[0] == ERROR, f"doStep({t}, {h}) accepted"
            assert fmu.call("reset")[0] == OK, fmu.messages()
            fmu.start()
            again = []
            for k in range(5):
                assert fmu.call("doStep", k * 1e-3, 1e-3)[0] == OK, fmu.messages()
                again.append(fmu.outputs())
            assert again == reference, "a reset instance does not run like a fresh one"
        assert fmu.call("enterInitializationMode")[0] == ERROR, "enterInitializationMode in step mode"
    finally:
        fmu.free()


# ------------------------------------------------------------------------------ call sequences

STRAIN = st.one_of(st.floats(-2e-3, 2e-3), st.sampled_from([0.0, -0.0, 5e-324]),
                   st.sampled_from([math.nan, math.inf, -math.inf]))
STEP = st.one_of(st.sampled_from([1e-3, 2.5e-4, 3.7e-3, 1e-2]), st.floats(1e-6, 2e-2),
                 st.sampled_from([0.0, -1e-3, math.nan, math.inf]))


class CallSequence(RuleBasedStateMachine):
    """Random FMI call sequences on one instance; every status against the oracle of the docstring."""

    md = unzipped = None        # set by the test

    @initialize()
    def start(self):
        self.fmu = Instance(self.md, self.unzipped, "sequence")
        self.fmu.start()
        self.time, self.errored, self.strains = 0.0, False, [0.0, 0.0]
        self.saved = None               # (state, time, outputs, first step after: (strains, t, h, outputs))
        self.recording = False          # the next good step is the first after the saved state

    def teardown(self):
        fmu = getattr(self, "fmu", None)
        if fmu is not None:
            if self.saved is not None:
                fmu.call("freeFMUstate", self.saved[0])
            fmu.free()

    @precondition(lambda self: not self.errored)
    @rule(values=st.tuples(STRAIN, STRAIN))
    def set_strains(self, values):
        status, _ = self.fmu.call("setReal", [self.fmu.vr[n] for n in INPUTS], list(values))
        finite = all(math.isfinite(x) for x in values)
        assert status == (OK if finite else ERROR), (values, status, self.fmu.messages())
        if finite:
            self.strains = list(values)
        else:
            assert any(n in self.fmu.messages() for n in INPUTS), self.fmu.messages()
            self.errored = True

    @precondition(lambda self: not self.errored)
    @rule(h=STEP, skew=st.sampled_from([0.0, 0.0, 0.0, -1e-3]))
    def do_step(self, h, skew):
        t = self.time + skew
        status, _ = self.fmu.call("doStep", t, h)
        good = math.isfinite(h) and h > 0 and skew == 0.0
        assert status == (OK if good else ERROR), (t, h, status, self.fmu.messages())
        if not good:
            self.errored = True
            return
        self.time = t + h
        if self.recording:
            self.saved = (*self.saved[:3], (list(self.strains), t, h, self.fmu.outputs()), self.saved[4])
            self.recording = False

    @precondition(lambda self: not self.errored)
    @rule()
    def save_state(self):
        if self.saved is not None:
            assert self.fmu.call("freeFMUstate", self.saved[0])[0] == OK
        status, state = self.fmu.call("getFMUstate")
        assert status == OK, self.fmu.messages()
        self.saved = (state, self.time, self.fmu.outputs(), None, list(self.strains))
        self.recording = True

    @precondition(lambda self: self.saved is not None)
    @rule(serialize=st.booleans())
    def restore_state(self, serialize):
        state = self.saved[0]
        if serialize:                   # through bytes, as a host that writes states to disk
            status, data = self.fmu.call("serializeFMUstate", state)
            assert status == OK, self.fmu.messages()
            status, state = self.fmu.call("deSerializeFMUstate", data)
            assert status == OK, self.fmu.messages()
        assert self.fmu.call("setFMUstate", state)[0] == OK, self.fmu.messages()
        if serialize:
            assert self.fmu.call("freeFMUstate", state)[0] == OK
        # an FMU state holds the input values too: the strains are those of the save again
        self.errored, self.time, self.strains = False, self.saved[1], list(self.saved[4])
        self.recording = self.saved[3] is None
        assert self.fmu.outputs() == self.saved[2], "restored state gives other outputs"
        replay = self.saved[3]
        if replay is not None:          # the first step after the save, again: bit for bit
            strains, t, h, outputs = replay
            assert self.fmu.call("setReal", [self.fmu.vr[n] for n in INPUTS], strains)[0] == OK
            assert self.fmu.call("doStep", t, h)[0] == OK, self.fmu.messages()
            assert self.fmu.outputs() == outputs, "replay after restore differs"
            self.time, self.strains = t + h, strains

    @rule()
    def reset(self):
        assert self.fmu.call("reset")[0] == OK, self.fmu.messages()
        self.fmu.start()          # a saved FMU state outlives fmi2Reset: restore_state may still use it
        self.time, self.errored, self.strains = 0.0, False, [0.0, 0.0]
        self.recording = False
        assert self.fmu.outputs()[2] == 0.0, "tau after reset"

    @invariant()
    def outputs_readable_and_finite(self):
        if hasattr(self, "fmu") and not self.errored:
            assert all(math.isfinite(x) for x in self.fmu.outputs()), self.fmu.messages()


def test_random_call_sequences_get_the_right_statuses(md, unzipped):
    CallSequence.md, CallSequence.unzipped = md, unzipped
    run = CallSequence.TestCase
    # derandomized: CI runs the same sequences every time (a failure reproduces); 60 x 40 calls
    run.settings = settings(max_examples=60, stateful_step_count=40, deadline=None, derandomize=True,
                            suppress_health_check=[HealthCheck.too_slow])
    run("runTest").runTest()


# ------------------------------------------------------------------------------ fuzz findings
# Found by benchmarks/fuzz (libFuzzer + UBSan/ASan, docs/conformance.md), reported as strict
# xfail tests, fixed in 566f3b9 (1, 2) and bc7cacb (3); kept as regression tests.
# 1. drc_step converted the number of sample instants (t + h - t0) / sample_period to int64
#    without a bound; beyond 2^63 that is undefined behaviour (UBSan: "outside the range of
#    representable values of type 'long'"); on x86-64 it gave INT64_MIN, no sample was processed
#    and fmi2DoStep returned fmi2OK with the previous outputs: a silently wrong result, from a
#    huge step or from sample_period = 1e-300, which the declared range (0, 1] admitted.

def test_a_step_too_long_to_count_its_samples_is_refused(md, unzipped):
    fmu = Instance(md, unzipped)
    try:
        fmu.start()
        status, _ = fmu.call("doStep", 0.0, 1e300)
        assert status == ERROR and "communicationStepSize" in fmu.messages(), (status, fmu.messages())
    finally:
        fmu.free()


def test_a_sample_period_too_small_to_count_samples_is_refused(md, unzipped):
    fmu = Instance(md, unzipped)
    try:
        fmu.call("setupExperiment", None, 0.0)
        set_status, _ = fmu.call("setReal", [fmu.vr["sample_period"]], [1e-300])
        step_status = None
        if set_status == OK:
            fmu.call("enterInitializationMode")
            fmu.call("exitInitializationMode")
            step_status, _ = fmu.call("doStep", 0.0, 1e-3)
        assert ERROR in (set_status, step_status), (set_status, step_status, fmu.messages())
        assert "sample_period" in fmu.messages(), fmu.messages()
    finally:
        fmu.free()


# 2. FMI 2.0 makes the logger's `message` a printf format (its varargs follow). fmi2_glue.c passed
#    its pre-formatted text, which quotes a rejected String value, AS the format: a profile value
#    with % directives was expanded by the host's logger (FMPy's logger proxy, the C host and the
#    fuzz harness all vsnprintf it): "%d-%x" printed stack contents, "%s...%n" crashed fmpy
#    (SIGSEGV, exit 139). Found as an ASan SEGV in the harness logger, from fmi2SetString's fail().

def test_a_string_value_is_logged_verbatim_not_as_a_format(drc_fmu, tmp_path):
    value = "%s" * 12 + "%n"
    proc = subprocess.run([sys.executable, "-c", "from fmpy.cli import main; main()", "simulate", str(drc_fmu),
                           "--start-values", "profile", value, "--output-file", str(tmp_path / "out.csv")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, f"exit {proc.returncode}: {proc.stdout[-500:]} {proc.stderr[-500:]}"
    assert value in proc.stdout, proc.stdout


# 3. fmi2DeSerializeFMUstate checked only the magic number and the size, then fmi2SetFMUstate
#    copied the bytes over the instance's whole state: a corrupted state (a file damaged on disk,
#    or a state of another build of the same size) was accepted and the next calls used its fields
#    as they were. Found by benchmarks/fuzz after the fixes above (UBSan in fmi2GetString,
#    fmi2_glue.c: "nan is outside the range of representable values of type 'int'":
#    PROFILE_NAMES[(int)value] with the profile slot NaN); natively the importer died with SIGSEGV.
#    Fixed: a checksum over the saved state, and every field checked before a restored state is
#    used (fmi2_glue.c state_problem).
#    tests/hosts/corrupt_state.py overwrites each 8-byte slot with NaN, 1e9 and -1 in turn.

@pytest.mark.parametrize("rehash", [False, True], ids=["corrupted", "crafted"])
def test_a_corrupted_serialized_state_never_crashes_the_importer(drc_fmu, rehash):
    driver = Path(__file__).with_name("hosts") / "corrupt_state.py"
    proc = subprocess.run([sys.executable, str(driver), str(drc_fmu), *(["--rehash"] if rehash else [])],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode}; last cases:\n{proc.stdout[-600:]}\n{proc.stderr[-600:]}"
    summary = [line for line in proc.stdout.splitlines() if line.startswith("accepted ") and " of " in line]
    assert summary, proc.stdout[-600:]
    accepted, cases = (int(x) for x in summary[-1].split()[1::2])
    assert cases > 100
    if not rehash:
        assert accepted == 0, summary   # the checksum refuses every damaged copy
    else:
        # a crafted state with a valid checksum passes only where the value is allowed in its slot
        # (an output, an in-range parameter): the field checks refuse the rest
        assert 0 < accepted < cases / 2, summary
