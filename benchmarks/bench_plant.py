"""Wall time of the plant on the paper's maneuver (4 s at 1 ms), next to the Radau reference.

    python benchmarks/bench_plant.py [--fmu fmus/FlexibleFourBar.fmu] [--reference-seconds 0.8]

Prints, per path (Python API nonlinear / linear, FMU through FMPy's FMU2Slave nonlinear / linear),
the wall time per simulated second, the factor faster than real time, and the factor faster than
the scipy Radau reference (rtol 1e-9) of the same equations, measured in the same process over
``--reference-seconds`` of the same maneuver (it is too slow for the whole 4 s) and scaled per
simulated second. One core; best of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from drc_fmu.control.motion import MotionLaw
from drc_fmu.plant.model import Plant
from drc_fmu.plant.reference import simulate_reference

T_END, DT = 4.0, 1e-3
LAW = MotionLaw()  # paper: 0 -> 0.7 rad in 0.6 s from t = 0.5 s, trapezoidal speed


def reference_at(t):
    return LAW.at(t)[0]


def time_api(model: str) -> float:
    plant = Plant(model)
    steps = int(round(T_END / DT))
    start = time.perf_counter()
    for k in range(steps):
        t = k * DT
        plant.step(t, DT, {"q_ref": reference_at(t)})
    return time.perf_counter() - start


def time_fmu(path: Path, model: str) -> float:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier="FlexibleFourBar",
                    instanceName=f"bench_{model}")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setString([vr["model"]], [model])
    fmu.exitInitializationMode()
    outputs = [vr[n] for n in ("q", "strain_crank", "strain_follower")]
    steps = int(round(T_END / DT))
    start = time.perf_counter()
    for k in range(steps):
        t = k * DT
        fmu.setReal([vr["q_ref"]], [reference_at(t)])
        fmu.doStep(t, DT)
        fmu.getReal(outputs)
    elapsed = time.perf_counter() - start
    fmu.terminate()
    fmu.freeInstance()
    return elapsed


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", type=Path, default=Path(__file__).resolve().parents[1] / "fmus" / "FlexibleFourBar.fmu")
    parser.add_argument("--reference-seconds", type=float, default=0.8)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)

    start = time.perf_counter()
    simulate_reference(reference_at, args.reference_seconds)
    reference_per_second = (time.perf_counter() - start) / args.reference_seconds
    print(f"Radau reference (rtol 1e-9): {reference_per_second:8.3f} s wall per simulated second "
          f"(over {args.reference_seconds:g} s of the maneuver)")

    rows = [("Python API", "nonlinear", lambda: time_api("nonlinear")),
            ("Python API", "linear", lambda: time_api("linear"))]
    if args.fmu.exists():
        rows += [("FMU (FMU2Slave)", "nonlinear", lambda: time_fmu(args.fmu, "nonlinear")),
                 ("FMU (FMU2Slave)", "linear", lambda: time_fmu(args.fmu, "linear"))]
    else:
        print(f"(no FMU at {args.fmu}: build it with python -m drc_fmu.fmi.build)")
    print(f"{'path':16s} {'model':10s} {'s/sim s':>9s} {'x real time':>12s} {'x vs Radau':>11s}")
    for path, model, run in rows:
        wall = min(run() for _ in range(args.repeat)) / T_END
        print(f"{path:16s} {model:10s} {wall:9.4f} {1.0 / wall:12.1f} {reference_per_second / wall:11.0f}")


if __name__ == "__main__":
    main()
