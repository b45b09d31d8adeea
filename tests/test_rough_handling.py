"""Rough handling of the plant FMU (and the DRC under random strains), the way a careless importer would treat them.

Every answer must be a clear FMI status plus a log line naming what was wrong, never a
crash and never a silent NaN. The policy of both FMUs (docs/fmi.md): the fmi2Set* call
given a bad value returns fmi2Error (status 3) with a message naming the variable, its value
and the allowed range; the instance then refuses every call but getters until it is reset or an
earlier state is restored; outputs keep their last valid values.

Policy for finite but absurd values (1e30):
- a DRC strain of 1e30 is rejected like any out-of-range value: the strain inputs are
  declared in [-0.01, 0.01] (beyond any foil gauge and 5 times the yield strain of steel;
  accepted, one such sample would set tau ~ 3e28 s and freeze q_ref at q_start).
- a plant q_ref of 1e30 rad is physically absurd (it would demand a saturated torque and
  drive the linkage through its toggle positions at +-2.87 rad); the plant declares
  q_ref in [-2.7569, 2.7569] rad (transmission angle >= 10 degrees) (modelDescription min/max) and rejects anything outside it.

Each scenario (tests/drivers/rough_scenarios.py) runs in a fresh interpreter (all Python FMUs
in one process share one interpreter); the hypothesis test keeps one worker process alive for all
its examples.
"""

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import DRIVERS, PROJECT, drive_scenario, drive_scenario_cases

pytestmark = pytest.mark.fmu

ERROR = 3   # fmi2Error: this instance refuses; reset or an earlier state recovers

# per FMU: the input to abuse, a valid value for it, a parameter out of range, and a
# parameter change that makes two instances visibly different
# (the DRC FMU is a native C FMU, strict about calls after fmi2Error: its rough handling is
# tests/test_conformance_drc*.py; the random-strain test at the end still runs it)
MODELS = {
    "FlexibleFourBar": dict(input="q_ref", ok=0.05, bad_param=("payload_mass", -1.0),
                            other=("payload_mass", 0.5), watch=["q", "strain_crank", "strain_follower"]),
}




def drive(fmu, scenario, m=None, **args):
    """A scenario of tests/drivers/rough_scenarios.py; `m` (a MODELS entry) gives input, ok, watch."""
    if m is not None:
        args = dict(input=m["input"], ok=m["ok"], watch=m["watch"], **args)
    return drive_scenario("rough_scenarios", fmu, scenario, **args)


@pytest.fixture(params=list(MODELS))
def model(request, fmu_dir):
    return request.param, fmu_dir / f"{request.param}.fmu", MODELS[request.param]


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


NON_FINITE = ["nan", "inf", "-inf"]


@pytest.fixture(scope="module")
def non_finite_runs(fmu_dir):
    """model name -> {bad value -> result}: the three cases of one model run in one fresh interpreter (its start
    is most of a case's time), each on an instance of its own from its own unzipped copy, one after the other."""
    done = {}

    def result(name, bad):
        if name not in done:
            m = MODELS[name]
            cases = [dict(input=m["input"], ok=m["ok"], watch=m["watch"], bad=b) for b in NON_FINITE]
            done[name] = dict(zip(NON_FINITE, drive_scenario_cases("rough_scenarios", fmu_dir / f"{name}.fmu",
                                                                   "non_finite_input", cases)))
        return done[name][bad]
    return result


@pytest.mark.parametrize("bad", NON_FINITE)
def test_non_finite_input_mid_run_is_rejected_then_recovers(model, bad, non_finite_runs):
    name, fmu, m = model
    out = non_finite_runs(name, bad)
    status, messages = out["set"]
    assert status == ERROR and any(m["input"] in msg and "rejected" in msg for msg in messages), messages
    status, messages = out["step"]
    assert status == ERROR and any("not allowed in phase error" in msg for msg in messages), messages
    assert out["kept"][0] == out["kept"][1]  # outputs untouched by the refused step
    assert out["value"][0] == out["value"][1]  # the rejected value never reached the FMU
    assert out["again"][0] == 0 and out["finite"]


def test_after_fmi2error_a_master_recovers_by_state_restore_or_reset(model):
    """FMI 2.0's ways out of fmi2Error: fmi2SetFMUstate to a state saved before, or fmi2Reset."""
    name, fmu, m = model
    out = drive(fmu, "recovery", m)
    assert out["bad"][0] == ERROR and out["refused"] == ERROR and out["bad_again"] == ERROR
    assert out["restore"] == 0 and out["restored"] == out["clean"]   # bit-exact from the saved state
    assert out["reset"] == 0 and out["after_reset"] == out["fresh"]


def test_huge_finite_input_follows_the_documented_policy(model):
    name, fmu, m = model
    lo, hi = declared_range(fmu, m["input"])
    out = drive(fmu, "huge_input", m)
    # both FMUs declare a range for this input (the DRC |strain| <= 0.01, the plant q_ref in [-2.7569, 2.7569])
    assert hi is not None and hi < 1e30, f"{name} declares no upper bound for {m['input']}"
    status, messages = out["set"]
    assert any(m["input"] in msg and "1e+30" in msg and f"{hi:g}" in msg for msg in messages), messages
    assert out["step"][0] == ERROR and out["after"] == out["before"]


def test_parameter_out_of_range_is_named_and_blocks_stepping(model):
    name, fmu, m = model
    param, value = m["bad_param"]
    out = drive(fmu, "bad_parameter", param=param, value=value)
    status, messages = out["set"]
    assert status == ERROR and any(param in msg and "rejected" in msg and "[" in msg for msg in messages), messages
    assert out["exit"][0] == ERROR and out["step"][0] == ERROR
    assert any("not allowed in phase error" in msg for msg in out["step"][1])
    assert any(f"{param} is a fixed parameter" in msg for msg in out["after_init"][1])


# ------------------------------------------------------------------------ call order


def test_step_out_of_order_is_refused_with_a_reason(model):
    name, fmu, m = model
    out = drive(fmu, "call_order")
    expect = {"before_init": "not allowed in phase instantiated", "in_init": "not allowed in phase initialization",
              "negative": "communicationStepSize = -0.001 s rejected", "zero": "communicationStepSize = 0 s rejected",
              "backwards": "time must not go backwards", "gap": "steps must be contiguous",
              "after_terminate": "not allowed in phase terminated"}
    for label, text in expect.items():
        status, messages = out[label]
        assert status == ERROR and any(text in msg for msg in messages), (label, out[label])
    # after each refusal the state of the last good step restores the run: the valid calls succeed
    assert [out[k][0] for k in ("ok1", "ok2", "ok3")] == [0, 0, 0]


# --------------------------------------------------------- instances, reset, FMU state


def test_two_instances_in_one_process_are_independent(model):
    name, fmu, m = model
    param, value = m["other"]
    out = drive(fmu, "two_instances", m, param=param, value=value)
    alone = drive(fmu, "alone", m)
    assert out["a"] == alone["a"]  # interleaving with a second instance changed nothing
    assert out["b"] == out["c"]  # nor did freeing the first one
    assert out["a"] != out["b"]  # and the parameter really is per instance


def test_reset_and_second_run_repeat_the_first_bit_exactly(model):
    name, fmu, m = model
    out = drive(fmu, "reset_repeats", m, param=m["other"][0], value=m["other"][1])
    assert out["reset"][0] == 0
    assert out["param_after_reset"] != m["other"][1]  # reset went back to the declared start value
    assert out["first"] == out["second"]


def test_state_saved_at_one_second_replays_the_rest_identically(model):
    name, fmu, m = model
    out = drive(fmu, "replay", m)
    assert out["rest"] == out["replay"] == out["from_bytes"]
    assert np.ptp(np.array(out["rest"])[:, 0]) > 0  # the rest of the run is not trivially constant


# ------------------------------------------------------------- DRC under random strains


@pytest.fixture(scope="module")
def drc_worker(fmu_dir):
    fmu = fmu_dir / "DelayedReferenceControl.fmu"
    proc = subprocess.Popen([sys.executable, str(DRIVERS / "rough_scenarios.py"), "drc-worker", str(fmu)], cwd=PROJECT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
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
