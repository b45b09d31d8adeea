"""Scenarios of tests/test_rough_handling.py: an FMU treated the way a careless importer would.

Model-generic: each scenario is told the input to abuse (`input`), a valid value for it (`ok`,
reached by a 0.2 s ramp ``ok * min(t / 0.2, 1)``), the outputs to watch (`watch`) and, where used,
a parameter and a value. Statuses are ``[status, error messages]`` (`fmu_session` ``call``)::

    python tests/drivers/rough_scenarios.py FlexibleFourBar.fmu non_finite_input \
        --args '{"input": "q_ref", "ok": 0.05, "watch": ["q"], "bad": "nan"}'

``python tests/drivers/rough_scenarios.py drc-worker DRC.fmu`` is a worker: for each JSON job
on stdin (``{"h", "n", "hold", "eps": [[crank, follower], ...]}``, each strain pair held for
`hold` steps) it resets and runs the DRC FMU and prints ``{"worst": max |tau|, "statuses"}``.
"""

from __future__ import annotations

import json
import math
import sys

from fmu_session import open_fmu, scenario_main

H = 1e-3  # communication step [s]


def _ramp(input, ok):
    return lambda t: {input: ok * min(t / 0.2, 1.0)}


def non_finite_input(s, input, ok, watch, bad) -> dict:
    """20 ramp steps, then `input` = float(`bad`): the set, the next step, the outputs kept, the
    input's value, and a step once the input is valid again."""
    ramp = _ramp(input, ok)
    f = s.new("a")
    s.init(f)
    before = s.run(f, 0.0, 20, H, watch, ramp)
    saved = f.getFMUstate()
    out = {"set": s.call(lambda: s.put(f, {input: float(bad)})), "step": s.call(lambda: f.doStep(0.02, H))}
    out["kept"] = [before[-1], s.get(f, watch)]
    out["value"] = [s.get(f, [input])[0], ramp(0.019)[input]]
    f.setFMUstate(saved)                    # FMI 2.0's way out of fmi2Error
    s.put(f, ramp(0.02))
    out["again"] = s.call(lambda: f.doStep(0.02, H))
    out["finite"] = all(math.isfinite(x) for x in s.get(f, watch))
    return out


def recovery(s, input, ok, watch) -> dict:
    """After fmi2Error: a state saved at 0.1 s restored (replay equals the clean run), and a reset."""
    inputs = _ramp(input, ok)
    f = s.new("a")
    s.init(f)
    s.run(f, 0.0, 100, H, watch, inputs)
    saved = f.getFMUstate()
    out = {"clean": s.run(f, 0.1, 100, H, watch, inputs)}
    f.setFMUstate(saved)
    out["bad"] = s.call(lambda: s.put(f, {input: float("nan")}))
    out["refused"] = s.call(lambda: f.doStep(0.1, H))[0]
    out["restore"] = s.call(lambda: f.setFMUstate(saved))[0]
    out["restored"] = s.run(f, 0.1, 100, H, watch, inputs)
    out["bad_again"] = s.call(lambda: s.put(f, {input: float("nan")}))[0]
    out["reset"] = s.call(lambda: f.reset())[0]
    s.init(f)
    out["after_reset"] = s.run(f, 0.0, 100, H, watch, inputs)[-1]
    f.reset()
    s.init(f)
    out["fresh"] = s.run(f, 0.0, 100, H, watch, inputs)[-1]
    return out


def huge_input(s, input, ok, watch) -> dict:
    """0.6 s of ramp, then `input` = 1e30: the set, the step, the outputs, and up to 400 more steps."""
    f = s.new("a")
    s.init(f)
    out = {"before": s.run(f, 0.0, 600, H, watch, _ramp(input, ok))[-1]}
    out["set"] = s.call(lambda: s.put(f, {input: 1e30}))
    out["step"] = s.call(lambda: f.doStep(0.6, H))
    out["after"] = s.get(f, watch)
    out["rows"], out["statuses"] = [], []
    for k in range(400):
        status = s.call(lambda k=k: f.doStep(0.601 + k * H, H))
        out["statuses"].append(status)
        if status[0] != 0:
            break
        out["rows"].append(s.get(f, watch))
    return out


def bad_parameter(s, param, value) -> dict:
    """`param` = `value` in initialization mode; exit and first step after it; on a fresh run, a
    set of `param` after initialization."""
    f = s.new("a")
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    out = {"set": s.call(lambda: s.put(f, {param: value})), "exit": s.call(lambda: f.exitInitializationMode()),
           "step": s.call(lambda: f.doStep(0.0, H))}
    f.reset()
    s.init(f)
    out["after_init"] = s.call(lambda: s.put(f, {param: 1.0}))
    return out


def call_order(s) -> dict:
    """Steps before and in initialization, of negative and zero size, backwards, with a gap, after
    fmi2Terminate; valid steps in between (each refusal recovered from by restoring the state of
    the last good step, as FMI 2.0 has a master do)."""
    f = s.new("a")
    f.setupExperiment(startTime=0.0)
    out = {"before_init": s.call(lambda: f.doStep(0.0, H))}
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    out["in_init"] = s.call(lambda: f.doStep(0.0, H))
    f.reset()
    s.init(f)
    good = f.getFMUstate()
    for label, t, h in (("negative", 0.0, -H), ("zero", 0.0, 0.0), ("ok1", 0.0, H), ("ok2", H, H),
                        ("backwards", 0.0, H), ("gap", 0.5, H), ("ok3", 2 * H, H)):
        out[label] = s.call(lambda t=t, h=h: f.doStep(t, h))
        if out[label][0] == 0:
            good = f.getFMUstate()
        else:
            f.setFMUstate(good)
    f.terminate()
    out["after_terminate"] = s.call(lambda: f.doStep(3 * H, H))
    return out


def two_instances(s, input, ok, watch, param, value) -> dict:
    """a (defaults) and b (`param` = `value`) stepped interleaved for 1.5 s; a freed; c like b alone."""
    inputs = _ramp(input, ok)
    a, b = s.new("a"), s.new("b")
    s.init(a)
    s.init(b, {param: value})
    ra, rb = [], []
    for k in range(1500):
        t = k * H
        for f, rows in ((a, ra), (b, rb)):
            s.put(f, inputs(t))
            f.doStep(t, H)
            rows.append(s.get(f, watch))
    a.terminate()
    a.freeInstance()
    c = s.new("c")
    s.init(c, {param: value})
    return {"a": ra, "b": rb, "c": s.run(c, 0.0, 1500, H, watch, inputs)}


def alone(s, input, ok, watch) -> dict:
    """One instance with the defaults, 1.5 s of ramp."""
    f = s.new("solo")
    s.init(f)
    return {"a": s.run(f, 0.0, 1500, H, watch, _ramp(input, ok))}


def reset_repeats(s, input, ok, watch, param, value) -> dict:
    """1.2 s with `param` = `value`; terminate, reset (the parameter's value after it), same again."""
    inputs = _ramp(input, ok)
    f = s.new("a")
    s.init(f, {param: value})
    out = {"first": s.run(f, 0.0, 1200, H, watch, inputs)}
    f.terminate()
    out["reset"] = s.call(lambda: f.reset())
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()              # getters: from initialization mode on
    out["param_after_reset"] = s.get(f, [param])[0]
    s.put(f, {param: value})
    f.exitInitializationMode()
    out["second"] = s.run(f, 0.0, 1200, H, watch, inputs)
    return out


def replay(s, input, ok, watch) -> dict:
    """Input ok sin(7 t): a state at 1 s, the next 0.8 s run, replayed from the state, and from its
    serialized bytes in a reset instance."""
    def inputs(t):
        return {input: ok * math.sin(7.0 * t)}

    f = s.new("a")
    s.init(f)
    s.run(f, 0.0, 1000, H, watch, inputs)
    state = f.getFMUstate()
    blob = bytes(f.serializeFMUstate(state))
    out = {"rest": s.run(f, 1.0, 800, H, watch, inputs)}
    f.setFMUstate(state)
    out["replay"] = s.run(f, 1.0, 800, H, watch, inputs)
    f.terminate()
    f.reset()
    s.init(f)
    f.setFMUstate(f.deSerializeFMUstate(blob))
    out["from_bytes"] = s.run(f, 1.0, 800, H, watch, inputs)
    return out


SCENARIOS = {"non_finite_input": non_finite_input, "recovery": recovery, "huge_input": huge_input,
             "bad_parameter": bad_parameter, "call_order": call_order, "two_instances": two_instances,
             "alone": alone, "reset_repeats": reset_repeats, "replay": replay}


def drc_worker(fmu: str) -> int:
    """The DRC FMU under piecewise-constant strain records read from stdin (module docstring)."""
    s = open_fmu(fmu)
    f = s.new("drc")
    for line in sys.stdin:
        job = json.loads(line)
        f.reset()
        s.init(f)
        h, hold, eps = job["h"], job["hold"], job["eps"]
        worst, statuses = 0.0, set()
        for k in range(job["n"]):
            crank, follower = eps[min(k // hold, len(eps) - 1)]
            s.put(f, {"strain_crank": crank, "strain_follower": follower})
            statuses.add(s.call(lambda k=k: f.doStep(k * h, h))[0])
            tau = s.get(f, ["tau"])[0]
            worst = max(worst, abs(tau)) if math.isfinite(tau) else float("nan")
        print(json.dumps({"worst": worst, "statuses": sorted(statuses)}), flush=True)
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["drc-worker"]:
        sys.exit(drc_worker(sys.argv[2]))
    sys.exit(scenario_main(SCENARIOS, description=__doc__.splitlines()[0]))
