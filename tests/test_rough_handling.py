"""Rough handling of the plant FMU (and the DRC under random strains), the way a careless importer would treat them.

Every answer must be a clear FMI status plus a log line naming what was wrong, never a
crash and never a silent NaN. The glue's policy (drc_fmu/fmi/glue.py): the fmi2Set* call
given a bad value returns fmi2Error (status 3) with a message naming the variable, its value
and the allowed range; every fmi2DoStep is refused the same way until the value is fixed, the
FMU reset or an earlier state restored; outputs keep their last valid values.

Policy for finite but absurd values (1e30):
- a DRC strain of 1e30 is rejected like any out-of-range value: the strain inputs are
  declared in [-0.01, 0.01] (beyond any foil gauge and 5 times the yield strain of steel;
  accepted, one such sample would set tau ~ 3e28 s and freeze q_ref at q_start).
- a plant q_ref of 1e30 rad is physically absurd (it would demand a saturated torque and
  drive the linkage through its toggle positions at +-2.87 rad); the plant declares
  q_ref in [-pi, pi] (modelDescription min/max) and rejects anything outside it.

Each scenario runs in a fresh interpreter (all pythonfmu FMUs in one process share one
interpreter); the hypothesis test keeps one worker process alive for all its examples.
"""

import json
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import FMU_PRELUDE, PROJECT, run_json

pytestmark = pytest.mark.fmu

ERROR = 3   # fmi2Error: this instance refuses; reset or an earlier state recovers

# per FMU: the input to abuse, a valid value for it, a parameter out of range, and a
# parameter change that makes two instances visibly different
# (the DRC FMU is a native C FMU since issue 9, strict about calls after fmi2Error: its rough handling is
# tests/test_conformance_drc*.py; the random-strain test at the end still runs it)
MODELS = {
    "FlexibleFourBar": dict(input="q_ref", ok=0.05, bad_param=("payload_mass", -1.0),
                            other=("payload_mass", 0.5), watch=["q", "strain_crank", "strain_follower"]),
}




def drive(fmu, body, timeout=600):
    return run_json(FMU_PRELUDE.format(fmu=fmu) + textwrap.dedent(body) + "\nprint(json.dumps(out))", timeout=timeout)


@pytest.fixture(params=list(MODELS))
def model(request, fmu_dir):
    path = fmu_dir / f"{request.param}.fmu"
    if not path.exists():
        pytest.skip(f"{request.param}.fmu is not built (its script is missing)")
    return request.param, path, MODELS[request.param]


def declared_range(fmu, name):
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    for sv in root.iter("ScalarVariable"):
        if sv.get("name") == name:
            real = sv.find("Real")
            lo, hi = real.get("min"), real.get("max")
            return (None if lo is None else float(lo)), (None if hi is None else float(hi))
    raise KeyError(name)


# ------------------------------------------------------------------- bad values mid-run


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_input_mid_run_is_rejected_then_recovers(model, bad):
    name, fmu, m = model
    out = drive(fmu, f"""
    ramp = lambda t: {m['ok']!r} * min(t / 0.2, 1.0)
    f = new("a"); init(f)
    before = run(f, 0.0, 20, 1e-3, {m['watch']!r}, lambda t: {{{m['input']!r}: ramp(t)}})
    out["set"] = call(lambda: put(f, {{{m['input']!r}: float({bad!r})}}))
    out["step"] = call(lambda: f.doStep(0.02, 1e-3))
    out["kept"] = [before[-1], get(f, {m['watch']!r})]
    out["value"] = [get(f, [{m['input']!r}])[0], ramp(0.019)]
    put(f, {{{m['input']!r}: ramp(0.02)}})
    out["again"] = call(lambda: f.doStep(0.02, 1e-3))
    out["finite"] = all(math.isfinite(x) for x in get(f, {m['watch']!r}))
    """)
    status, messages = out["set"]
    assert status == ERROR and any(m["input"] in msg and "rejected" in msg for msg in messages), messages
    status, messages = out["step"]
    assert status == ERROR and any(m["input"] in msg for msg in messages), messages
    assert out["kept"][0] == out["kept"][1]  # outputs untouched by the refused step
    assert out["value"][0] == out["value"][1]  # the rejected value never reached the FMU
    assert out["again"][0] == 0 and out["finite"]


def test_after_fmi2error_a_master_recovers_by_state_restore_or_reset(model):
    """FMI 2.0's ways out of fmi2Error: fmi2SetFMUstate to a state saved before, or fmi2Reset."""
    name, fmu, m = model
    out = drive(fmu, f"""
    inputs = lambda t: {{{m['input']!r}: {m['ok']!r} * min(t / 0.2, 1.0)}}
    f = new("a"); init(f)
    run(f, 0.0, 100, 1e-3, {m['watch']!r}, inputs)
    saved = f.getFMUstate()
    out["clean"] = run(f, 0.1, 100, 1e-3, {m['watch']!r}, inputs)
    f.setFMUstate(saved)
    out["bad"] = call(lambda: put(f, {{{m['input']!r}: float("nan")}}))
    out["refused"] = call(lambda: f.doStep(0.1, 1e-3))[0]
    out["restore"] = call(lambda: f.setFMUstate(saved))[0]
    out["restored"] = run(f, 0.1, 100, 1e-3, {m['watch']!r}, inputs)
    out["bad_again"] = call(lambda: put(f, {{{m['input']!r}: float("nan")}}))[0]
    out["reset"] = call(lambda: f.reset())[0]
    init(f)
    out["after_reset"] = run(f, 0.0, 100, 1e-3, {m['watch']!r}, inputs)[-1]
    f.reset(); init(f)
    out["fresh"] = run(f, 0.0, 100, 1e-3, {m['watch']!r}, inputs)[-1]
    """)
    assert out["bad"][0] == ERROR and out["refused"] == ERROR and out["bad_again"] == ERROR
    assert out["restore"] == 0 and out["restored"] == out["clean"]   # bit-exact from the saved state
    assert out["reset"] == 0 and out["after_reset"] == out["fresh"]


def test_huge_finite_input_follows_the_documented_policy(model):
    name, fmu, m = model
    lo, hi = declared_range(fmu, m["input"])
    out = drive(fmu, f"""
    f = new("a"); init(f)
    out["before"] = run(f, 0.0, 600, 1e-3, {m['watch']!r},
                        lambda t: {{{m['input']!r}: {m['ok']!r} * min(t / 0.2, 1.0)}})[-1]
    out["set"] = call(lambda: put(f, {{{m['input']!r}: 1e30}}))
    out["step"] = call(lambda: f.doStep(0.6, 1e-3))
    out["after"] = get(f, {m['watch']!r})
    out["rows"] = []
    out["statuses"] = []
    for k in range(400):
        s = call(lambda: f.doStep(0.601 + k * 1e-3, 1e-3))
        out["statuses"].append(s)
        if s[0] != 0:
            break
        out["rows"].append(get(f, {m['watch']!r}))
    """)
    # both FMUs declare a range for this input (the DRC |strain| <= 0.01, the plant q_ref in [-pi, pi])
    assert hi is not None and hi < 1e30, f"{name} declares no upper bound for {m['input']}"
    status, messages = out["set"]
    assert any(m["input"] in msg and "1e+30" in msg and f"{hi:g}" in msg for msg in messages), messages
    assert out["step"][0] == ERROR and out["after"] == out["before"]


def test_parameter_out_of_range_is_named_and_blocks_stepping(model):
    name, fmu, m = model
    param, value = m["bad_param"]
    out = drive(fmu, f"""
    f = new("a"); f.setupExperiment(startTime=0.0); f.enterInitializationMode()
    out["set"] = call(lambda: put(f, {{{param!r}: {value!r}}}))
    out["exit"] = call(lambda: f.exitInitializationMode())
    out["step"] = call(lambda: f.doStep(0.0, 1e-3))
    out["after_init"] = call(lambda: put(f, {{{param!r}: 1.0}}))
    """)
    status, messages = out["set"]
    assert status == ERROR and any(param in msg and "rejected" in msg and "[" in msg for msg in messages), messages
    assert out["step"][0] == ERROR and any(param in msg for msg in out["step"][1])
    assert any("fixed parameter" in msg for msg in out["after_init"][1])


# ------------------------------------------------------------------------ call order


def test_step_out_of_order_is_refused_with_a_reason(model):
    name, fmu, m = model
    out = drive(fmu, """
    f = new("a"); f.setupExperiment(startTime=0.0)
    out["before_init"] = call(lambda: f.doStep(0.0, 1e-3))
    f.enterInitializationMode()
    out["in_init"] = call(lambda: f.doStep(0.0, 1e-3))
    f.exitInitializationMode()
    out["negative"] = call(lambda: f.doStep(0.0, -1e-3))
    out["zero"] = call(lambda: f.doStep(0.0, 0.0))
    out["ok1"] = call(lambda: f.doStep(0.0, 1e-3))
    out["ok2"] = call(lambda: f.doStep(1e-3, 1e-3))
    out["backwards"] = call(lambda: f.doStep(0.0, 1e-3))
    out["gap"] = call(lambda: f.doStep(0.5, 1e-3))
    out["ok3"] = call(lambda: f.doStep(2e-3, 1e-3))
    f.terminate()
    out["after_terminate"] = call(lambda: f.doStep(3e-3, 1e-3))
    """)
    expect = {"before_init": "before initialization", "in_init": "initialization mode",
              "negative": "step size", "zero": "step size", "backwards": "backwards", "gap": "does not match",
              "after_terminate": "fmi2Terminate"}
    for label, text in expect.items():
        status, messages = out[label]
        assert status == ERROR and any(text in msg for msg in messages), (label, out[label])
    # a refused call leaves the FMU usable: the valid calls in between all succeeded
    assert [out[k][0] for k in ("ok1", "ok2", "ok3")] == [0, 0, 0]


# --------------------------------------------------------- instances, reset, FMU state


def test_two_instances_in_one_process_are_independent(model):
    name, fmu, m = model
    param, value = m["other"]
    body = f"""
    inputs = lambda t: {{{m['input']!r}: {m['ok']!r} * min(t / 0.2, 1.0)}}
    a, b = new("a"), new("b")
    init(a); init(b, {{{param!r}: {value!r}}})
    ra, rb = [], []
    for k in range(1500):
        t = k * 1e-3
        for f, r in ((a, ra), (b, rb)):
            put(f, inputs(t)); f.doStep(t, 1e-3); r.append(get(f, {m['watch']!r}))
    a.terminate(); a.freeInstance()
    c = new("c"); init(c, {{{param!r}: {value!r}}})
    rc = run(c, 0.0, 1500, 1e-3, {m['watch']!r}, inputs)
    out.update(a=ra, b=rb, c=rc)
    """
    out = drive(fmu, body)
    alone = drive(fmu, f"""
    f = new("solo"); init(f)
    out["a"] = run(f, 0.0, 1500, 1e-3, {m['watch']!r}, lambda t: {{{m['input']!r}: {m['ok']!r} * min(t / 0.2, 1.0)}})
    """)
    assert out["a"] == alone["a"]  # interleaving with a second instance changed nothing
    assert out["b"] == out["c"]  # nor did freeing the first one
    assert out["a"] != out["b"]  # and the parameter really is per instance


def test_reset_and_second_run_repeat_the_first_bit_exactly(model):
    name, fmu, m = model
    out = drive(fmu, f"""
    inputs = lambda t: {{{m['input']!r}: {m['ok']!r} * min(t / 0.2, 1.0)}}
    f = new("a"); init(f, {{{m['other'][0]!r}: {m['other'][1]!r}}})
    out["first"] = run(f, 0.0, 1200, 1e-3, {m['watch']!r}, inputs)
    f.terminate()
    out["reset"] = call(lambda: f.reset())
    out["param_after_reset"] = get(f, [{m['other'][0]!r}])[0]
    init(f, {{{m['other'][0]!r}: {m['other'][1]!r}}})
    out["second"] = run(f, 0.0, 1200, 1e-3, {m['watch']!r}, inputs)
    """)
    assert out["reset"][0] == 0
    assert out["param_after_reset"] != m["other"][1]  # reset went back to the declared start value
    assert out["first"] == out["second"]


def test_state_saved_at_one_second_replays_the_rest_identically(model):
    name, fmu, m = model
    out = drive(fmu, f"""
    inputs = lambda t: {{{m['input']!r}: {m['ok']!r} * math.sin(7.0 * t)}}
    f = new("a"); init(f)
    run(f, 0.0, 1000, 1e-3, {m['watch']!r}, inputs)
    s = f.getFMUstate()
    blob = bytes(f.serializeFMUstate(s))
    out["rest"] = run(f, 1.0, 800, 1e-3, {m['watch']!r}, inputs)
    f.setFMUstate(s)
    out["replay"] = run(f, 1.0, 800, 1e-3, {m['watch']!r}, inputs)
    f.terminate(); f.reset(); init(f)
    f.setFMUstate(f.deSerializeFMUstate(blob))
    out["from_bytes"] = run(f, 1.0, 800, 1e-3, {m['watch']!r}, inputs)
    """)
    assert out["rest"] == out["replay"] == out["from_bytes"]
    assert np.ptp(np.array(out["rest"])[:, 0]) > 0  # the rest of the run is not trivially constant


# ------------------------------------------------------------- DRC under random strains


WORKER = """
f = new("drc")
for line in sys.stdin:
    job = json.loads(line)
    f.reset(); init(f)
    h, hold = job["h"], job["hold"]
    taus, worst, statuses = [], 0.0, set()
    for k in range(job["n"]):
        eps = job["eps"][min(k // hold, len(job["eps"]) - 1)]
        put(f, {"strain_crank": eps[0], "strain_follower": eps[1]})
        statuses.add(call(lambda: f.doStep(k * h, h))[0])
        tau = get(f, ["tau"])[0]
        worst = max(worst, abs(tau)) if math.isfinite(tau) else float("nan")
    print(json.dumps({"worst": worst, "statuses": sorted(statuses)}), flush=True)
"""


@pytest.fixture(scope="module")
def drc_worker(fmu_dir):
    fmu = fmu_dir / "DelayedReferenceControl.fmu"
    if not fmu.exists():
        pytest.skip("DelayedReferenceControl.fmu is not built")
    proc = subprocess.Popen([sys.executable, "-c", FMU_PRELUDE.format(fmu=fmu) + WORKER], cwd=PROJECT, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    yield proc
    proc.stdin.close()
    proc.wait(timeout=60)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(amplitude=st.floats(1e-7, 1e-2),
       eps=st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=1, max_size=60),
       hold=st.integers(1, 80))
def test_drc_tau_stays_within_its_bound_for_bounded_strains(drc_worker, amplitude, eps, hold):
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl

    eps = [(amplitude * c, amplitude * f) for c, f in eps]
    drc_worker.stdin.write(json.dumps({"h": 1e-3, "n": 1800, "hold": hold, "eps": eps}) + "\n")
    drc_worker.stdin.flush()
    result = json.loads(drc_worker.stdout.readline())
    params = parameter_set("b")   # the DRC FMU's defaults
    strain_max = np.max(np.abs(np.array(eps)), axis=0)
    bound = DelayedReferenceControl(params).tau_bound(strain_max)
    assert result["statuses"] == [0]
    assert np.isfinite(result["worst"])
    assert result["worst"] <= bound * (1 + 1e-6) + 1e-15
