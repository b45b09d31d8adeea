"""Scenarios of tests/test_fmi_glue.py: the glue probe FMU (tests/glue/glue_probe.py: y integrates
gain * u) driven through FMPy's FMU2Slave. Each returns a dict of ``[status, error messages]``
pairs (`fmu_session` ``call``) and values::

    python tests/drivers/glue_scenarios.py GlueProbe.fmu bad_values
"""

from __future__ import annotations

import sys

from fmu_session import scenario_main


def _initialized(s, name="probe", t0=0.0, gain=None):
    f = s.new(name)
    f.setupExperiment(startTime=t0)
    f.enterInitializationMode()
    if gain is not None:
        f.setReal([s.vr["gain"]], [gain])
    f.exitInitializationMode()
    return f


def y(s, f):
    return f.getReal([s.vr["y"]])[0]


def bad_values(s) -> dict:
    """A step before initialization; gain -1 refused (the instance then in error: the next step
    refused); after fmi2Reset mode "c" refused and, after another reset, mode "b" taken."""
    f = s.new("probe")
    f.setupExperiment(startTime=0.0)
    out = {"step_before_init": s.call(lambda: f.doStep(0.0, 0.1))}
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    out["bad_gain"] = s.call(lambda: f.setReal([s.vr["gain"]], [-1.0]))
    out["refused_by_gain"] = s.call(lambda: f.doStep(0.0, 0.1))
    f.reset()
    out["bad_mode"] = s.call(lambda: f.setString([s.vr["mode"]], ["c"]))
    f.reset()
    out["good_mode"] = s.call(lambda: f.setString([s.vr["mode"]], ["b"]))
    return out


def nan_input(s) -> dict:
    """u = nan after one step with u = 1: refused value and step, kept output, recovery by restoring
    the state saved before; then a zero step, a backwards step and a step after fmi2Terminate."""
    f = _initialized(s)
    f.setReal([s.vr["u"]], [1.0])
    f.doStep(0.0, 0.1)
    saved = f.getFMUstate()
    out = {"nan": s.call(lambda: f.setReal([s.vr["u"]], [float("nan")])),
           "refused": s.call(lambda: f.doStep(0.1, 0.1))}
    out["y_after_refusal"] = y(s, f)
    f.setFMUstate(saved)
    out["recovered"] = s.call(lambda: f.doStep(0.1, 0.1))
    out["y_after_recovery"] = y(s, f)
    out["zero_step"] = s.call(lambda: f.doStep(0.2, 0.0))
    f.setFMUstate(saved)
    f.doStep(0.1, 0.1)
    out["backwards"] = s.call(lambda: f.doStep(0.1, 0.1))
    f.setFMUstate(saved)
    f.terminate()
    out["after_terminate"] = s.call(lambda: f.doStep(0.1, 0.1))
    return out


def rollback(s) -> dict:
    """gain 2, u 1: a state after 0.1 s saved and serialized; two more steps (u 5 in the second)
    run, restored and replayed, restored from bytes; then reset and a second run."""
    f = _initialized(s, gain=2.0)
    f.setReal([s.vr["u"]], [1.0])
    f.doStep(0.0, 0.1)
    state = f.getFMUstate()
    blob = f.serializeFMUstate(state)

    def two_steps():
        f.doStep(0.1, 0.1)
        f.setReal([s.vr["u"]], [5.0])
        f.doStep(0.2, 0.1)
        return y(s, f)

    out = {"y_first": two_steps()}
    f.setFMUstate(state)
    out["y_restored"] = y(s, f)
    out["y_replayed"] = two_steps()
    f.setFMUstate(f.deSerializeFMUstate(blob))
    out["y_deserialized"] = y(s, f)
    f.terminate()
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    out["gain_after_reset"] = f.getReal([s.vr["gain"]])[0]    # getters: from initialization mode on
    f.exitInitializationMode()
    f.setReal([s.vr["u"]], [1.0])
    f.doStep(0.0, 0.1)
    out["y_second_run"] = y(s, f)
    return out


def setup_error(s) -> dict:
    """w[1] = 500 (too big): exitInitializationMode and the first step."""
    f = s.new("probe")
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([s.vr["w[1]"]], [500.0])
    return {"exit": s.call(lambda: f.exitInitializationMode()), "step": s.call(lambda: f.doStep(0.0, 0.1))}


def restore_into_reset(s) -> dict:
    """A state saved at 0.1 s (gain 2) restored into the reset instance, and into one re-initialized
    with gain 1: the state carries its parameters, each replay gives the same y."""
    f = _initialized(s, gain=2.0)
    f.setReal([s.vr["u"]], [1.0])
    f.doStep(0.0, 0.1)
    state = f.getFMUstate()
    f.doStep(0.1, 0.1)
    out = {"y_first": y(s, f)}
    f.terminate()
    f.reset()                                     # start values, no model
    out["restore_fresh"] = s.call(lambda: f.setFMUstate(state))
    out["gain_restored"] = f.getReal([s.vr["gain"]])[0]
    f.setReal([s.vr["u"]], [1.0])
    out["step_after_restore"] = s.call(lambda: f.doStep(0.1, 0.1))
    out["y_replayed"] = y(s, f)
    f.terminate()
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()                    # gain 1 now
    f.setFMUstate(state)
    f.setReal([s.vr["u"]], [1.0])
    f.doStep(0.1, 0.1)
    out["y_other_params"] = y(s, f)
    return out


def long_run(s) -> dict:
    """200 steps of 1 ms from t0 = 8192 s (past 2^13 s t0 + k h and a sum of steps part by ulps),
    then a step that skips one step."""
    t0, h = 8192.0, 1e-3
    f = _initialized(s, t0=t0)
    f.setReal([s.vr["u"]], [1.0])
    statuses = {s.call(lambda k=k: f.doStep(t0 + k * h, h))[0] for k in range(200)}
    return {"statuses": sorted(statuses), "gap": s.call(lambda: f.doStep(t0 + 201 * h, h))}


SCENARIOS = {"bad_values": bad_values, "nan_input": nan_input, "rollback": rollback, "setup_error": setup_error,
             "restore_into_reset": restore_into_reset, "long_run": long_run}

if __name__ == "__main__":
    sys.exit(scenario_main(SCENARIOS, description=__doc__.splitlines()[0]))
