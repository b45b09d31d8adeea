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
Always: the cost of building a plant (``Plant(params, servo)``, two ``reset()``, the first step) with
the per-parameter cache (`drc_fmu.plant.prepared`) empty and served from it.
``--cold`` measures the cold start in fresh processes: compiling the kernel library, and the first
``Plant()`` + first step with an empty and with a warm library cache; with ``--fmu``, also the FMU's
instantiate-to-first-step time. ``--json FILE`` writes everything measured as a record (the one
docs/plant-performance.md quotes), with the targets as PASS/FAIL and the machine's load.

BLAS runs single-threaded here (``OPENBLAS_NUM_THREADS=1`` unless set): the plant's matrices are
31 x 31 at (1, 2, 7), where idle BLAS threads only spin, and process time counts their spinning.

    python benchmarks/bench_plant.py --meshes 1,2,2 1,2,7 2,4,14 --seconds 1.5 --repeat 3 \
        --fmu fmus/FlexibleFourBar.fmu --callgrind --cold --json docs/data/bench_plant.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from drc_fmu.control.motion import MotionLaw  # noqa: E402  (after the BLAS thread setting)
from drc_fmu.mechanics.fourbar import FourBarParams  # noqa: E402
from drc_fmu.plant.model import Plant  # noqa: E402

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


def construction(repeat: int) -> dict:
    """CPU seconds of ``Plant(params, servo)`` + two ``reset()`` (what a study run pays before its
    first step) with the per-parameter cache empty (`drc_fmu.plant.prepared.clear`: what every run
    paid before the cache) and served from it, best of `repeat`, and their ratio."""
    from drc_fmu.plant import prepared
    from drc_fmu.plant.servo import ServoGains

    def build(cold: bool):
        if cold:
            prepared.clear()
        start = time.process_time()
        plant = Plant(params=FourBarParams(), servo=ServoGains())
        plant.reset()
        plant.reset()
        plant.step_vector(0.0, STEP, 0.0, 0.0)   # the first step makes the drive's coefficients
        return time.process_time() - start

    build(True)   # imports, the kernel library
    cold = min(build(True) for _ in range(repeat))
    warm = min(build(False) for _ in range(repeat))
    return {"empty_cache_ms": _round(cold * 1e3), "cached_ms": _round(warm * 1e3), "ratio": _round(cold / warm)}


def callgrind_instructions(mesh, steps: int, geometric: bool = True, profile: dict | None = None,
                           curvature: bool = True) -> float:
    """Instructions per step in the compiled step (libffi's call into it, inclusive), by callgrind;
    ``geometric=False``: the plant without geometric stiffness, ``curvature=False`` without curvature
    stiffening (what each term costs). `profile`, if
    given, receives the kernel library's functions' own instructions per step (the compiler's
    inlining decides which functions appear: e.g. ``advance`` holds the integrator and the solves)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, __file__,
               "--driver", ",".join(map(str, mesh)), str(steps), "vector", "", "1" if geometric else "0",
               "1" if curvature else "0"]
        subprocess.run(cmd, check=True, capture_output=True)
        text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                              check=True, capture_output=True, text=True).stdout
        if profile is not None:
            own = subprocess.run(["callgrind_annotate", "--threshold=100", str(out)],
                                 check=True, capture_output=True, text=True).stdout
            for count, name in re.findall(r"^\s*([\d,]+) .*?:([\w.]+) \[\S*drc_plant-", own, re.MULTILINE):
                value = int(count.replace(",", "")) / steps
                if value >= 100:
                    profile[name.split(".")[0]] = round(profile.get(name.split(".")[0], 0) + value)
    found = re.search(r"^\s*([\d,]+) .*:ffi_call ", text, re.MULTILINE)
    if not found:
        raise RuntimeError("callgrind saw no call into the compiled step")
    return int(found.group(1).replace(",", "")) / steps


def total_instructions(mesh, mode: str, steps: tuple[int, int] = (200, 700), fmu: Path | None = None) -> float:
    """Instructions per step of the whole call (Python and C), from two runs of different lengths."""
    counts = []
    for n in steps:
        cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable, __file__,
               "--driver", ",".join(map(str, mesh)), str(n), mode, str(fmu or "")]
        err = subprocess.run(cmd, check=True, capture_output=True, text=True).stderr
        counts.append(int(re.search(r"I\s+refs:\s+([\d,]+)", err).group(1).replace(",", "")))
    return (counts[1] - counts[0]) / (steps[1] - steps[0])


def driver(mesh: str, steps: int, mode: str = "vector", fmu: str = "", geometric: str = "1",
           curvature: str = "1") -> None:
    """What --callgrind runs: `steps` steps of the move (``vector``: compiled step_vector, ``dict``:
    compiled step, ``python``: the oracle's step, ``fmu``: the plant FMU at `fmu` through FMPy);
    ``geometric`` "0": without geometric stiffness, ``curvature`` "0": without curvature stiffening."""
    elements = tuple(int(n) for n in mesh.split(","))
    refs = references(steps * STEP)
    if mode == "fmu":
        fmu_steps(Path(fmu), elements, refs)
        return
    plant = Plant(params=FourBarParams(elements=elements, geometric_stiffness=geometric != "0",
                                       curvature_stiffening=curvature != "0"),
                  kernel=mode != "python")
    if mode == "vector":
        for k, q in enumerate(refs):
            plant.step_vector(k * STEP, STEP, q, 0.0)
    else:
        for k, q in enumerate(refs):
            plant.step(k * STEP, STEP, {"q_ref": q})


def fmu_steps(path: Path, mesh, refs) -> float:
    """Instantiate the plant FMU at `mesh`, step it through `refs`; CPU time of the steps [s]."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [vr[n] for n in ("q", "qd", "strain_crank", "strain_follower", "strain_coupler", "motor_torque",
                               "follower_angle")]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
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


def _fresh(code: str, env: dict | None = None, args: tuple = ()) -> dict:
    """Run `code` in a fresh interpreter; it prints a JSON dict of wall and CPU seconds."""
    out = subprocess.run([sys.executable, "-c", code, *args], check=True, capture_output=True, text=True,
                         env={**os.environ, **(env or {})}).stdout
    return json.loads(out.strip().splitlines()[-1])


_FIRST_STEP = """
import json, os, time, resource
t0, c0 = time.perf_counter(), time.process_time()
from drc_fmu.plant.model import Plant
t1 = time.perf_counter()
plant = Plant(kernel=True)
t2 = time.perf_counter()
plant.step_vector(0.0, 1e-3, 0.0, 0.0)
t3 = time.perf_counter()
children = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"import_s": t1 - t0, "plant_s": t2 - t1, "first_step_s": t3 - t2, "total_s": t3 - t0,
                  "compiler_cpu_s": children.ru_utime + children.ru_stime}))
"""

_FMU_FIRST = """
import json, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
unzipped = extract(path)
t0 = time.perf_counter()
fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="cold")
fmu.instantiate(); fmu.setupExperiment(startTime=0.0); fmu.enterInitializationMode(); fmu.exitInitializationMode()
t1 = time.perf_counter()
fmu.doStep(0.0, 1e-3)
t2 = time.perf_counter()
print(json.dumps({"instantiate_to_initialized_s": t1 - t0, "first_step_s": t2 - t1}))
"""


def cold_start(fmu: Path | None) -> dict:
    """Wall seconds of the kernel's cold start, each in a fresh process (see the module docstring)."""
    from drc_fmu.plant import kernel

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        kernel.compile_library(Path(tmp) / "lib")
        record = {"compile_library_s": time.perf_counter() - start}
        # an empty per-user cache: the first Plant compiles the library; then the same with it cached
        env = {"DRC_COSIM_CACHE": str(Path(tmp) / "cache")}
        record["first_use_empty_cache"] = _fresh(_FIRST_STEP, env)
        record["first_use_warm_cache"] = _fresh(_FIRST_STEP, env)
    if fmu is not None:
        record["fmu_first_use"] = _fresh(_FMU_FIRST, args=(str(fmu),))
    return record


def _round(value: float, digits: int = 3) -> float:
    return float(f"{value:.{digits}g}")


def _target(name: str, figure: float, target: float, unit: str) -> dict:
    return {"what": name, "figure": _round(figure), "target": target, "unit": unit,
            "verdict": "PASS" if figure >= target else "FAIL"}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=["1,2,2", "1,2,7", "2,4,14"])
    parser.add_argument("--seconds", type=float, default=1.5, help="simulated time per run [s]")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--fmu", type=Path, help="the plant FMU to time through FMPy")
    parser.add_argument("--callgrind", action="store_true", help="count instructions per step")
    parser.add_argument("--cold", action="store_true", help="measure the cold start in fresh processes")
    parser.add_argument("--reference-seconds", type=float, default=0.0)
    parser.add_argument("--json", type=Path, help="write the record here (docs/data/bench_plant.json)")
    parser.add_argument("--driver", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.driver:
        driver(args.driver[0], int(args.driver[1]), *args.driver[2:])
        return
    refs = references(args.seconds)
    load_before = os.getloadavg()
    print(f"plant step, paper move, {len(refs)} steps of 1 ms, CPU time best of {args.repeat}; "
          f"load average {load_before[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'mesh':9s} {'path':15s} {'us/step':>9s} {'x real time':>12s} {'python/this':>12s}")
    meshes = {}
    for text in args.meshes:
        mesh = tuple(int(n) for n in text.split(","))
        python = time_plant(mesh, False, False, refs, max(1, args.repeat - 1))
        rows = [("python", python), ("kernel", time_plant(mesh, True, False, refs, args.repeat)),
                ("kernel_vector", time_plant(mesh, True, True, refs, args.repeat))]
        if args.fmu:
            rows.append(("fmu_fmpy", min(fmu_steps(args.fmu, mesh, refs) for _ in range(args.repeat)) / len(refs)))
        entry = meshes[text] = {}
        for name, cost in rows:
            print(f"{text:9s} {name:15s} {cost * 1e6:9.2f} {STEP / cost:12.1f} {python / cost:12.1f}")
            entry[name] = {"us_per_step": _round(cost * 1e6), "x_real_time": _round(STEP / cost),
                           "python_ratio": _round(python / cost)}
        if args.callgrind:
            profile = {}
            c_step = callgrind_instructions(mesh, 1500, profile=profile)
            modes = ("python", "dict", "vector") + (("fmu",) if args.fmu else ())
            counts = {mode: total_instructions(mesh, mode, fmu=args.fmu) for mode in modes}
            c_linear = callgrind_instructions(mesh, 1500, geometric=False)
            entry["instructions_per_step"] = {"c_step": round(c_step),
                                              "c_step_without_geometric_stiffness": round(c_linear), **{
                {"dict": "kernel", "vector": "kernel_vector", "fmu": "fmu_fmpy"}.get(m, m): round(c)
                for m, c in counts.items()}}
            entry["instructions_per_step"]["python_ratio"] = _round(counts["python"] / counts["vector"])
            entry["c_step_profile"] = dict(sorted(profile.items(), key=lambda kv: -kv[1]))
            print(f"{text:9s} instructions per step: C step {c_step:.0f} ({c_linear:.0f} without geometric "
                  "stiffness); whole call: " + ", ".join(
                f"{m} {c:.0f}" for m, c in counts.items()) + f" (python/vector {counts['python'] / counts['vector']:.1f})")
    built = construction(max(args.repeat, 5))
    print(f"Plant(params, servo) + 2 reset() + first step: {built['empty_cache_ms']} ms with the parameter cache "
          f"empty, {built['cached_ms']} ms served from it ({built['ratio']}x)")
    linear = time_plant((1, 2, 7), None, True, refs, args.repeat, model="linear")
    print(f"{'1,2,7':9s} {'linear vector':15s} {linear * 1e6:9.2f} {STEP / linear:12.1f}")
    record = {"command": "python benchmarks/bench_plant.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "simulated_seconds": args.seconds, "steps": len(refs), "repeat": args.repeat,
              "timing": "process CPU time per 1 ms step, best of repeat; ratios within this run",
              "meshes": meshes, "construction_1_2_7": built,
              "linear_1_2_7": {"us_per_step": _round(linear * 1e6), "x_real_time": _round(STEP / linear)}}
    if args.reference_seconds > 0:
        from drc_fmu.plant.reference import simulate_reference

        start = time.process_time()
        simulate_reference(lambda t: LAW.at(t)[0], args.reference_seconds)
        cost = (time.process_time() - start) / (args.reference_seconds / STEP)
        print(f"{'1,2,7':9s} {'Radau 1e-9':15s} {cost * 1e6:9.0f} {STEP / cost:12.3f}")
        record["radau_1_2_7"] = {"us_per_step": _round(cost * 1e6), "x_real_time": _round(STEP / cost)}
    main_mesh = meshes.get("1,2,7")
    if main_mesh:
        targets = {"python_api": _target("nonlinear plant at (1, 2, 7) through Plant.step_vector (Python API)",
                                         main_mesh["kernel_vector"]["x_real_time"], 100, "x real time"),
                   "python_api_dict": _target("nonlinear plant at (1, 2, 7) through Plant.step (Block API, dicts)",
                                              main_mesh["kernel"]["x_real_time"], 100, "x real time")}
        if "fmu_fmpy" in main_mesh:
            targets["fmu"] = _target("plant FMU at (1, 2, 7) through FMPy (setReal, doStep, getReal)",
                                     main_mesh["fmu_fmpy"]["x_real_time"], 30, "x real time")
        record["targets"] = targets
        for t in targets.values():
            print(f"target {t['what']}: {t['figure']} {t['unit']} (>= {t['target']}): {t['verdict']}")
        counts = main_mesh.get("instructions_per_step")
        if counts:
            # the machine's pace on this code: what a step's instruction count costs here
            rate = counts["kernel_vector"] / main_mesh["kernel_vector"]["us_per_step"]
            record["instructions_per_us"] = _round(rate)
            print(f"this machine ran {rate:.0f} instructions per microsecond on the kernel's step")
    if args.cold:
        cold = record["cold_start"] = {k: (_round(v) if isinstance(v, float) else
                                          {kk: _round(vv) for kk, vv in v.items()})
                                       for k, v in cold_start(args.fmu).items()}
        print("cold start [s]:", json.dumps(cold))
    load_after = os.getloadavg()
    record["machine"] = {"cores": os.cpu_count(), "load_average_start": [round(x, 2) for x in load_before],
                         "load_average_end": [round(x, 2) for x in load_after],
                         "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
