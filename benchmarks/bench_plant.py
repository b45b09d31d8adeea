"""Cost of one plant step: the Python model (the oracle) against the compiled step, in one process.

    python benchmarks/bench_plant.py [--meshes 1,2,2 1,2,7 2,4,14] [--seconds 2.5] [--repeat 3]
                                     [--fmu fmus/FlexibleFourBar.fmu] [--callgrind] [--reference-seconds 0]

Per mesh, the paper's move (0 -> 0.7 rad in 0.6 s from t = 0.5 s) at the 1 ms communication step:
microseconds per step and the factor faster than real time of

- ``python``: `Plant(kernel=False).step` (the oracle, what the plant was before the kernel);
- ``kernel``: `Plant().step` (inputs and outputs as dicts, the Block API);
- ``kernel vector``: `Plant().step_vector` (arrays, what the FMU and the master use);

and the ratio python / kernel. Times are process CPU time (``time.process_time``), best of
``--repeat``: on a shared machine wall time measures the neighbours; ratios of the same process
are the comparable figures. ``--fmu`` adds the plant FMU through FMPy's FMU2Slave (setReal,
doStep, getReal per step). ``--callgrind`` runs the compiled step under ``valgrind --tool=callgrind``
and prints the instructions per step spent in the C library and in the whole call (Python and C,
from two runs of different lengths), a measure that neighbours on the machine do not change.
``--reference-seconds`` > 0 adds the scipy Radau reference (rtol 1e-9) over that much of the move.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from drc_fmu.control.motion import MotionLaw
from drc_fmu.mechanics.fourbar import FourBarParams
from drc_fmu.plant.model import Plant

STEP = 1e-3
LAW = MotionLaw()


def references(seconds: float) -> list[float]:
    return [LAW.at(k * STEP)[0] for k in range(int(round(seconds / STEP)))]


def per_step(run, steps: int, repeat: int) -> float:
    """Best CPU time per step [s] of `run()` over `repeat` runs."""
    best = float("inf")
    for _ in range(repeat):
        start = time.process_time()
        run()
        best = min(best, time.process_time() - start)
    return best / steps


def time_plant(mesh, kernel: bool, vector: bool, refs, repeat: int, model: str = "nonlinear") -> float:
    plant = Plant(model, params=FourBarParams(elements=mesh), kernel=kernel)

    def run():
        plant.reset()
        if vector:
            step = plant.step_vector
            for k, q in enumerate(refs):
                step(k * STEP, STEP, q, 0.0)
        else:
            step = plant.step
            for k, q in enumerate(refs):
                step(k * STEP, STEP, {"q_ref": q})

    return per_step(run, len(refs), repeat)


def time_fmu(path: Path, mesh, refs, repeat: int) -> float:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = extract(str(path))
    outputs = [vr[n] for n in ("q", "qd", "strain_crank", "strain_follower", "strain_coupler", "motor_torque",
                               "follower_angle")]

    def run():
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="bench")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setInteger([vr[f"elements_{link}"] for link in ("crank", "coupler", "follower")], list(mesh))
        fmu.exitInitializationMode()
        start = time.process_time()
        for k, q in enumerate(refs):
            fmu.setReal([vr["q_ref"]], [q])
            fmu.doStep(k * STEP, STEP)
            fmu.getReal(outputs)
        elapsed = time.process_time() - start
        fmu.terminate()
        fmu.freeInstance()
        return elapsed

    return min(run() for _ in range(repeat)) / len(refs)


def callgrind_instructions(mesh, steps: int) -> float:
    """Instructions per step in the compiled step (libffi's call into it, inclusive), by callgrind."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, __file__,
               "--driver", ",".join(map(str, mesh)), str(steps)]
        subprocess.run(cmd, check=True, capture_output=True)
        text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                              check=True, capture_output=True, text=True).stdout
    found = re.search(r"^\s*([\d,]+) .*:ffi_call ", text, re.MULTILINE)
    if not found:
        raise RuntimeError("callgrind saw no call into the compiled step")
    return int(found.group(1).replace(",", "")) / steps


def total_instructions(mesh, mode: str, steps: tuple[int, int] = (200, 700)) -> float:
    """Instructions per step of the whole call (Python and C), from two runs of different lengths."""
    counts = []
    for n in steps:
        cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable, __file__,
               "--driver", ",".join(map(str, mesh)), str(n), mode]
        err = subprocess.run(cmd, check=True, capture_output=True, text=True).stderr
        counts.append(int(re.search(r"I\s+refs:\s+([\d,]+)", err).group(1).replace(",", "")))
    return (counts[1] - counts[0]) / (steps[1] - steps[0])


def driver(mesh: str, steps: int, mode: str = "vector") -> None:
    """What --callgrind runs: `steps` steps of the move (``vector``: compiled step_vector, ``dict``:
    compiled step, ``python``: the oracle's step), nothing else through libffi."""
    plant = Plant(params=FourBarParams(elements=tuple(int(n) for n in mesh.split(","))), kernel=mode != "python")
    refs = references(steps * STEP)
    if mode == "vector":
        for k, q in enumerate(refs):
            plant.step_vector(k * STEP, STEP, q, 0.0)
    else:
        for k, q in enumerate(refs):
            plant.step(k * STEP, STEP, {"q_ref": q})


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=["1,2,2", "1,2,7", "2,4,14"])
    parser.add_argument("--seconds", type=float, default=2.5, help="simulated time per run [s]")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--fmu", type=Path, help="the plant FMU to time through FMPy")
    parser.add_argument("--callgrind", action="store_true", help="count instructions per compiled step")
    parser.add_argument("--reference-seconds", type=float, default=0.0)
    parser.add_argument("--driver", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.driver:
        driver(args.driver[0], int(args.driver[1]), *args.driver[2:])
        return
    refs = references(args.seconds)
    print(f"plant step, paper move, {len(refs)} steps of 1 ms, CPU time best of {args.repeat}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'mesh':9s} {'path':15s} {'us/step':>9s} {'x real time':>12s} {'python/this':>12s}")
    for text in args.meshes:
        mesh = tuple(int(n) for n in text.split(","))
        python = time_plant(mesh, False, False, refs, max(1, args.repeat - 1))
        rows = [("python", python), ("kernel", time_plant(mesh, True, False, refs, args.repeat)),
                ("kernel vector", time_plant(mesh, True, True, refs, args.repeat))]
        if args.fmu:
            rows.append(("fmu (FMPy)", time_fmu(args.fmu, mesh, refs, args.repeat)))
        for name, cost in rows:
            print(f"{text:9s} {name:15s} {cost * 1e6:9.2f} {STEP / cost:12.1f} {python / cost:12.1f}")
        if args.callgrind:
            print(f"{text:9s} {'C instructions':15s} {callgrind_instructions(mesh, 1500):9.0f} per step (the compiled step)")
            counts = {mode: total_instructions(mesh, mode) for mode in ("python", "dict", "vector")}
            print(f"{text:9s} {'instructions':15s} per step, all: python {counts['python']:.0f}, kernel "
                  f"{counts['dict']:.0f}, kernel vector {counts['vector']:.0f} (python/kernel "
                  f"{counts['python'] / counts['dict']:.1f})")
    linear = time_plant((1, 2, 7), None, True, refs, args.repeat, model="linear")
    print(f"{'1,2,7':9s} {'linear vector':15s} {linear * 1e6:9.2f} {STEP / linear:12.1f}")
    if args.reference_seconds > 0:
        from drc_fmu.plant.reference import simulate_reference

        start = time.process_time()
        simulate_reference(lambda t: LAW.at(t)[0], args.reference_seconds)
        cost = (time.process_time() - start) / (args.reference_seconds / STEP)
        print(f"{'1,2,7':9s} {'Radau 1e-9':15s} {cost * 1e6:9.0f} {STEP / cost:12.3f}")


if __name__ == "__main__":
    main()
