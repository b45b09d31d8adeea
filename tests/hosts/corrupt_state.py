"""Feed an FMU corrupted serialized states through FMPy, the way a host that reads states back from disk would.

Run: ``python -m hosts.corrupt_state FMU [--rehash] [--steps=600] [--stride=1]`` (from ``tests/``) or
``python tests/hosts/corrupt_state.py FMU ...``.

The FMU runs 0.6 s (``--steps``) with its inputs held at 1e-4 (the DRC: strains into the move;
the plant: q_ref of 0.1 mrad), its state is serialized, and each aligned
8-byte slot after the first 8 bytes is overwritten in turn with NaN, 1e9 and -1 (a double where
the FMU may keep a double, an index, a count or a phase). Each corrupted copy goes through
fmi2DeSerializeFMUstate and fmi2SetFMUstate; when the FMU accepts it, fmi2GetString, fmi2GetReal
and fmi2DoStep follow, as a host would continue. Refusals (fmi2Error) are fine; the instance is
reset after each case. The process exits 0 and prints "accepted N of M" when no call crashed it;
a crash kills it (SIGSEGV: exit -11 seen from Python), which is what the test looks at, from
outside the process.
"""

from __future__ import annotations

import math
import struct
import sys


def fnv1a(data: bytes) -> int:
    """The FMU's state checksum (FNV-1a, 64 bit; drc_fmu/fmi/core/fmi2_core.c)."""
    h = 14695981039346656037
    for b in data:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def main(path: str, rehash: bool = False, steps: int = 600, stride: int = 1) -> int:
    """`rehash`: recompute the checksum (bytes 8-15, over bytes 16-) after corrupting a slot, as a
    deliberately crafted state would, so the FMU's field checks are what stands between it and a crash.
    `steps`: 1 ms steps run before the state is taken; `stride`: every stride-th slot only."""
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    strings = [v.valueReference for v in md.modelVariables if v.type == "String"]
    reals = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="corrupt")
    fmu.instantiate()

    def start():
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()

    start()
    for k in range(steps):
        fmu.setReal(inputs, [1e-4] * len(inputs))
        fmu.doStep(k * 1e-3, 1e-3)
    good = fmu.serializeFMUstate(fmu.getFMUstate())
    cases = accepted = 0
    for offset in range(8, len(good) - 7, 8 * stride):
        for bad in (math.nan, 1e9, -1.0):
            cases += 1
            data = bytearray(good)
            data[offset:offset + 8] = struct.pack("d", bad)
            if rehash and offset >= 16:
                data[8:16] = struct.pack("<Q", fnv1a(bytes(data[16:])))
            try:
                state = fmu.deSerializeFMUstate(bytes(data))
                fmu.setFMUstate(state)
                fmu.freeFMUstate(state)
            except FMICallException:
                fmu.reset()
                start()
                continue
            accepted += 1
            print(f"accepted: slot at byte {offset} = {bad!r}", flush=True)
            for call in (lambda: fmu.getString(strings), lambda: fmu.getReal(reals),
                         lambda: fmu.doStep(steps * 1e-3, 1e-3)):
                try:
                    call()
                except FMICallException:
                    pass
            fmu.reset()
            start()
    fmu.terminate()
    fmu.freeInstance()
    print(f"accepted {accepted} of {cases}")
    return 0


if __name__ == "__main__":
    options = dict(a[2:].split("=", 1) for a in sys.argv[2:] if a.startswith("--") and "=" in a)
    sys.exit(main(sys.argv[1], rehash="--rehash" in sys.argv[2:], steps=int(options.get("steps", 600)),
                  stride=int(options.get("stride", 1))))
