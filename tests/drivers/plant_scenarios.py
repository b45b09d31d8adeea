"""Scenarios of tests/test_plant_fmu.py: the FlexibleFourBar FMU driven through FMPy's FMU2Slave.

Each scenario takes the session of `fmu_session.open_fmu` and returns a JSON-able dict; run one
in a fresh interpreter with::

    python tests/drivers/plant_scenarios.py FlexibleFourBar.fmu holds_still --args '{}'

``python tests/drivers/plant_scenarios.py reloads FMU N`` is different: N calls of
``fmpy.simulate_fmu`` on the FMU path in this one process, printing ``call i ok`` after each.
"""

from __future__ import annotations

import sys

from fmu_session import scenario_main

STRAINS_AND_Q = ["strain_crank", "strain_follower", "strain_coupler", "q"]


def holds_still(s) -> dict:
    """At rest at q0 = q_ref = 0.3 rad for 0.5 s (drift of strains and q), then a state saved, a
    reference step to 0.32 rad run twice from it (same strains both times, and they moved)."""
    f = s.new("plant")
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([s.vr["q0"], s.vr["q_ref"]], [0.3, 0.3])
    f.exitInitializationMode()
    start = s.get(f, STRAINS_AND_Q)
    worst = 0.0
    for k in range(500):
        f.doStep(k * 1e-3, 1e-3)
        worst = max(worst, max(abs(a - b) for a, b in zip(s.get(f, STRAINS_AND_Q), start)))
    state = f.getFMUstate()
    runs = []
    for _ in range(2):
        if runs:                            # the second run starts from the saved state
            f.setFMUstate(state)
        f.setReal([s.vr["q_ref"]], [0.32])
        strains = []
        for k in range(50):
            f.doStep(0.5 + k * 1e-3, 1e-3)
            strains.append(s.get(f, ["strain_crank"])[0])
        runs.append(strains)
    return {"drift": worst, "same": runs[0] == runs[1], "moved": max(runs[0]) - min(runs[0])}


def unset_reference(s) -> dict:
    """Only q0 = 0.3 rad set; the q_ref the FMU reports, its declared start and the span of q over 0.3 s."""
    f = s.new("plant")
    s.init(f, {"q0": 0.3})
    q_ref = s.get(f, ["q_ref"])[0]
    start = next(float(v.start) for v in s.md.modelVariables if v.name == "q_ref")
    rows = s.run(f, 0.0, 300, 1e-3, ["q", "strain_crank"])
    return {"q_ref": q_ref, "start": start, "q_span": [min(r[0] for r in rows), max(r[0] for r in rows)],
            "warnings": [m for _, status, m in s.LOG if status == 1]}


def bad_parameter(s, name: str, value: float) -> dict:
    """Real parameter `name` set to `value` in initialization mode; statuses and errors of the set,
    exitInitializationMode and the first doStep, and q after them."""
    f = s.new("plant")
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    out = {"set": s.call(lambda: f.setReal([s.vr[name]], [value])),
           "exit": s.call(lambda: f.exitInitializationMode()),
           "step": s.call(lambda: f.doStep(0.0, 1e-3))}
    out["q"] = s.get(f, ["q"])[0]
    return out


def non_finite_reference(s, value: str) -> dict:
    """q_ref = float(`value`) ("nan", "inf") after one good step; the set, the next step, a zero
    step, and the outputs after them."""
    f = s.new("plant")
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, 1e-3)
    return {"set": s.call(lambda: f.setReal([s.vr["q_ref"]], [float(value)])),
            "step": s.call(lambda: f.doStep(1e-3, 1e-3)),
            "zero_step": s.call(lambda: f.doStep(1e-3, 0.0)),
            "outputs": s.get(f, ["q", "strain_crank"])}


def huge_step(s, h: float, integration_step: float) -> dict:
    """One doStep of `h` s with `integration_step`: its status and messages, the seconds it took,
    and q after it."""
    import time

    f = s.new("plant")
    s.init(f, {"integration_step": integration_step})
    t0 = time.perf_counter()
    out = {"step": s.call(lambda: f.doStep(0.0, h)), "seconds": time.perf_counter() - t0}
    out["q"] = s.get(f, ["q"])[0]
    return out


def no_resource_location(s) -> dict:
    """fmi2Instantiate called by hand with an empty resource location (and with none): the
    instance it returns (NULL or not) and the messages; nothing may be looked up in the working folder."""
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    messages = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: messages.append(msg.decode()))
    f = FMU2Slave(guid=s.md.guid, unzipDirectory=s.unzipped, modelIdentifier=s.md.coSimulation.modelIdentifier,
                  instanceName="nowhere")
    out = {}
    for case, location in (("empty", b""), ("none", None)):
        component = f.fmi2Instantiate(b"nowhere", 1, s.md.guid.encode(), location, callbacks, 0, 0)
        out[case] = {"instance": bool(component), "messages": list(messages)}
        messages.clear()
    return out


def crafted_states(s, marker: str) -> dict:
    """A real state after 0.1 s, then copies whose model part is replaced (header size and
    FNV-1a checksum fixed, as an attacker would): a pickle whose __reduce__ runs os.system to
    create `marker`, random garbage, and a well-formed payload with a NaN. Each goes through
    fmi2DeSerializeFMUstate (and fmi2SetFMUstate when accepted); the statuses and messages."""
    import math
    import os
    import pickle
    import struct

    class Exploit:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    def fnv1a(data: bytes) -> int:
        h = 14695981039346656037
        for b in data:
            h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
        return h

    f = s.new("plant")
    s.init(f, {})
    s.run(f, 0.0, 100, 1e-3, ["q"])
    good = f.serializeFMUstate(f.getFMUstate())
    core_end = 16 + 24 + 8 * len(s.vr)

    def crafted(payload: bytes) -> bytes:
        body = good[16:core_end] + payload
        return struct.pack("<IIQ", struct.unpack_from("<I", good)[0], 16 + len(body), fnv1a(body)) + body

    from drc_fmu.fmi import plain
    nan_payload = plain.encode({"time": math.nan})
    out = {"good_size": len(good)}
    for name, payload in (("pickle", pickle.dumps(Exploit())), ("garbage", os.urandom(200)),
                          ("nan", nan_payload), ("truncated", good[core_end:-5])):
        out[name] = s.call(lambda p=payload: f.deSerializeFMUstate(crafted(p)))
        f.reset()
        s.init(f, {})
    out["marker_exists"] = os.path.exists(marker)
    out["good_again"] = s.call(lambda: f.setFMUstate(f.deSerializeFMUstate(good)))
    return out


SCENARIOS = {"crafted_states": crafted_states, "huge_step": huge_step, "no_resource_location": no_resource_location, "holds_still": holds_still, "unset_reference": unset_reference,
             "bad_parameter": bad_parameter,
             "non_finite_reference": non_finite_reference}


def reloads(fmu: str, n: int) -> int:
    """`n` calls of fmpy.simulate_fmu on the FMU path (each unzips, loads, frees, deletes)."""
    import fmpy

    for i in range(n):
        r = fmpy.simulate_fmu(fmu, stop_time=0.05, output_interval=0.01)
        if len(r) != 6 or not abs(r["q"][-1]) < 1.0:
            print(f"call {i + 1} returned {r!r}", file=sys.stderr)
            return 1
        print("call", i + 1, "ok", flush=True)
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["reloads"]:
        sys.exit(reloads(sys.argv[2], int(sys.argv[3])))
    sys.exit(scenario_main(SCENARIOS, description=__doc__.splitlines()[0]))
