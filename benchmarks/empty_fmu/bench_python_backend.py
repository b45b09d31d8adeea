"""Per-step cost of the Python backend: empty Python FMUs against the empty C FMU, through FMPy.

Run::

    python benchmarks/empty_fmu/bench_python_backend.py [--rounds 15] [--json PATH] [--old 18717b8 | --no-old]

What it builds (in a temporary folder) and measures:

- ``Empty.fmu`` (``benchmarks/empty_fmu``: C, does nothing) and the native DRC FMU;
- ``EmptyPython.fmu``: ``empty_python.py``, a do-nothing ``FmuModel``, built by this checkout's
  builder (the C core + the Python backend, ``drc_fmu/fmi/python/model.c``);
- ``EmptyBridge.fmu``: ``empty_pythonfmu.py``, a do-nothing pythonfmu ``Fmi2Slave``, built by the
  builder of commit ``--old`` (default 18717b8, the last with the former C bridge,
  ``drc_fmu/fmi/export/bridge*.c``), from ``git archive``;
- the plant FMU ``FlexibleFourBar`` of this checkout and of ``--old`` (the whole model).

1. **Time through FMPy's FMU2Slave**, every FMU in ONE process (the one FMPy, the one
   interpreter), interleaved rounds (median): per step ``setReal`` of the inputs, ``doStep``,
   ``getReal`` of 5 outputs, as a master does. The process's CPU time (``time.process_time``),
   not wall time: on a shared machine the wall time also counts the waits for a core. The
   Python backend's overhead is EmptyPython minus Empty: what a Python model costs beyond
   FMPy's own ctypes calls (aim: <= 8 us). The plant rows give its real-time factor through
   FMPy (1 ms steps: 1000 us / us-per-step).
2. **Instructions per step** (``valgrind --tool=callgrind``, deterministic) in the C host of
   ``tests/hosts`` (no FMPy): fmi2SetReal + fmi2DoStep + fmi2GetReal inclusive, per step.

On a shared machine only the ratios of the same process mean something; the load average is
printed with the figures. ``--json PATH`` writes them with the command (a record under
docs/data, which docs quote through their markers).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PROJECT = HERE.parents[1]
STRAINS = PROJECT / "fmus" / "examples" / "strains.csv"
OLD_COMMIT = "18717b8"
EMPTY_IO = (("u1", "u2"), ("y1", "y2", "y3", "y4", "y5"))
PLANT_IO = (("q_ref", "torque_disturbance"), ("q", "qd", "strain_crank", "strain_follower", "motor_torque"))
DRC_IO = (("strain_crank", "strain_follower"), ("q_ref", "qd_ref", "tau", "l", "beta"))


# ------------------------------------------------------------------ FMPy timing (a fresh process)

def _timer(path: str, inputs, outputs, rows):
    """A function running one round of `rows` steps of 1 ms on a fresh start of the FMU at `path`."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    u, y = [vr[n] for n in inputs], [vr[n] for n in outputs]
    state = {"initialized": False}

    def one_round() -> float:
        if state["initialized"]:
            fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        state["initialized"] = True
        set_real, do_step, get_real = fmu.setReal, fmu.doStep, fmu.getReal
        t0 = time.process_time()
        for k, row in enumerate(rows):
            set_real(u, row)
            do_step(k * 1e-3, 1e-3)
            get_real(y)
        return (time.process_time() - t0) / len(rows)
    return one_round


def measure(specs: dict, rounds: int) -> dict:
    """Median seconds per step of each FMU of `specs` (name -> (path, inputs, outputs, rows)), and
    the median over rounds of each FMU's ratio to "Empty" in the same round."""
    timers = {name: _timer(*spec) for name, spec in specs.items()}
    times = {name: [] for name in timers}
    for r in range(rounds):
        for name in (list(timers) if r % 2 == 0 else list(timers)[::-1]):
            times[name].append(timers[name]())
    ratios = {name: statistics.median(a / e for a, e in zip(times[name], times["Empty"])) for name in times}
    return {"median_s": {name: statistics.median(v) for name, v in times.items()}, "ratio_to_empty": ratios,
            "rounds": rounds}


def run_measure(specs: dict, rounds: int) -> dict:
    """`measure` in a fresh interpreter that imports only FMPy and numpy (nothing of this project)."""
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(specs, f)
    try:
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--measure", f.name,
                               "--rounds", str(rounds)], capture_output=True, text=True, cwd=tempfile.gettempdir())
    finally:
        os.unlink(f.name)
    if proc.returncode != 0:
        raise RuntimeError(f"timing process failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ building

def build_current(tmp: Path) -> dict[str, Path]:
    from drc_fmu.fmi.build import build, build_python_fmu
    from drc_fmu.fmi.native_build import build as build_drc

    spec = importlib.util.spec_from_file_location("empty_fmu_build", HERE / "build.py")
    empty = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(empty)
    out = tmp / "current"
    return {"Empty": empty.build(tmp / "empty"),
            "DRC": Path(build_drc(out, force=True, quiet=True)),
            "EmptyPython": build_python_fmu(HERE / "empty_python.py", out / "EmptyPython.fmu", model="EmptyPython",
                                            force=True, cache=out / ".build"),
            "plant": build(out=out, only=["FlexibleFourBar"], force=True)[0]}


def build_old(tmp: Path, commit: str) -> dict[str, Path]:
    """EmptyBridge.fmu and the plant FMU built by commit `commit`'s builder (from ``git archive``)."""
    tree = tmp / "old_tree"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(PROJECT), "archive", commit, "drc_fmu"], capture_output=True)
    if archive.returncode != 0:
        raise RuntimeError(f"git archive {commit} failed: {archive.stderr.decode()[-500:]}")
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
    out = tmp / "old"
    code = (f"import sys; sys.path.insert(0, {str(tree)!r})\n"
            "from drc_fmu.fmi.build import build, build_pythonfmu\n"
            f"print(build_pythonfmu({str(HERE / 'empty_pythonfmu.py')!r}, {str(out / 'EmptyBridge.fmu')!r}))\n"
            f"print(build(['FlexibleFourBar'], out={str(out)!r}, force=True, quiet=True)[0])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(tree))
    if proc.returncode != 0:
        raise RuntimeError(f"building with {commit}'s builder failed:\n{proc.stderr[-3000:]}")
    return {"EmptyBridge": out / "EmptyBridge.fmu", "plant_old": out / "FlexibleFourBar.fmu"}


# ------------------------------------------------------------------ callgrind in the C host

def instructions_per_step(host: Path, fmu: Path, io, tmp: Path, steps: int = 2000) -> float:
    """fmi2SetReal + fmi2DoStep + fmi2GetReal inclusive instructions per step in the C host."""
    sys.path.insert(0, str(PROJECT / "tests"))
    from hosts import read_model, unzip

    unzipped = unzip(fmu, tmp / f"cg_{fmu.stem}_{fmu.parent.name}")
    model = read_model(unzipped)
    inputs, outputs = io
    table = tmp / f"cg_{fmu.stem}.csv"
    table.write_text("time," + ",".join(str(model.vr(n)) for n in inputs) + "\n0," + ",".join("0" for _ in inputs)
                     + f"\n{steps * 1e-3},0.001,0\n")
    out = tmp / f"cg_{fmu.stem}_{fmu.parent.name}.out"
    args = [str(host), str(unzipped), model.model_identifier, model.guid, "--stop", repr(steps * 1e-3), "--quiet",
            "--input", str(table), "--record", ",".join(str(model.vr(n)) for n in outputs),
            "--output", str(tmp / "cg_out.csv")]
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *args], check=True,
                   capture_output=True)
    text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)], check=True,
                          capture_output=True, text=True).stdout
    total = 0
    for fn in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal"):
        m = re.search(rf"^\s*([\d,]+) \([\s\d.]+%\)\s+\S*:{fn}\b", text, re.MULTILINE)
        total += int(m.group(1).replace(",", "")) if m else 0
    return total / steps


# ------------------------------------------------------------------ main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15, help="interleaved FMPy rounds")
    ap.add_argument("--old", default=OLD_COMMIT, help="commit whose builder makes the old-bridge FMUs")
    ap.add_argument("--no-old", action="store_true", help="skip the old-bridge FMUs (no git history needed)")
    ap.add_argument("--no-callgrind", action="store_true", help="skip the instruction counts")
    ap.add_argument("--json", type=Path, help="write the figures (and this command) to this file")
    ap.add_argument("--measure", help=argparse.SUPPRESS)   # internal: the timing process
    args = ap.parse_args(argv)
    if args.measure:
        print(json.dumps(measure(json.loads(Path(args.measure).read_text()), args.rounds)))
        return 0

    import numpy as np

    strains = np.loadtxt(STRAINS, delimiter=",", skiprows=1)[:, 1:].tolist()          # 3001 rows
    ramp = [[0.05 * min(1.0, k / 300), 0.0] for k in range(600)]                     # 0.6 s, moving
    with tempfile.TemporaryDirectory(prefix="bench_python_backend_") as tmp:
        tmp = Path(tmp)
        fmus = {**build_current(tmp), **({} if args.no_old else build_old(tmp, args.old))}
        io = {"Empty": (EMPTY_IO, strains), "DRC": (DRC_IO, strains), "EmptyPython": (EMPTY_IO, strains),
              "EmptyBridge": (EMPTY_IO, strains), "plant": (PLANT_IO, ramp), "plant_old": (PLANT_IO, ramp)}
        specs = {name: (str(fmus[name]), *io[name][0], io[name][1]) for name in io if name in fmus}
        load = os.getloadavg()[0]
        timing = run_measure(specs, args.rounds)
        us = {k: v * 1e6 for k, v in timing["median_s"].items()}
        ratio = timing["ratio_to_empty"]
        result = {
            "command": "python benchmarks/empty_fmu/bench_python_backend.py"
                       + (f" --rounds {args.rounds}" if args.rounds != 15 else "")
                       + (" --no-old" if args.no_old else "") + (f" --json {args.json}" if args.json else ""),
            "old_commit": args.old, "load_average": round(load, 1), "cpus": os.cpu_count(),
            "fmpy_cpu_us_per_step": {k: round(v, 2) for k, v in us.items()},
            "ratio_to_empty": {k: round(v, 3) for k, v in ratio.items()},
            "backend_overhead_us": {k: round(us[k] - us["Empty"], 2)
                                    for k in ("EmptyPython", "EmptyBridge") if k in us},
            "plant_real_time_factor": {k: round(1000.0 / us[k], 1) for k in ("plant", "plant_old") if k in us},
        }
        if "EmptyBridge" in us:
            result["bridge_over_backend"] = round(ratio["EmptyBridge"] / ratio["EmptyPython"], 2)
        if not args.no_callgrind:
            sys.path.insert(0, str(PROJECT / "tests"))
            from hosts import compile_host

            host = compile_host(tmp)
            result["callgrind_instructions_per_step"] = {
                name: round(instructions_per_step(host, fmus[name], EMPTY_IO, tmp))
                for name in ("Empty", "EmptyPython", "EmptyBridge") if name in fmus}
    print(f"FMPy FMU2Slave, setReal + doStep + getReal per 1 ms step, {args.rounds} interleaved rounds in one "
          f"process (load average {load:.1f} on {os.cpu_count()} CPUs) [us of CPU time per step, median]")
    labels = {"Empty": "empty C FMU", "DRC": "DRC, native C", "EmptyPython": "empty Python FMU (C core backend)",
              "EmptyBridge": f"empty Python FMU (old bridge, {args.old})", "plant": "plant FMU",
              "plant_old": f"plant FMU ({args.old})"}
    for name, label in labels.items():
        if name in us:
            print(f"  {label:40s} {us[name]:8.2f}   x{ratio[name]:.2f} of empty C")
    overhead, factor = result["backend_overhead_us"], result["plant_real_time_factor"]
    print(f"Python backend overhead (empty Python - empty C): {overhead['EmptyPython']:.2f} us/step (aim <= 8)"
          + (f"; old bridge: {overhead['EmptyBridge']:.2f} us/step" if "EmptyBridge" in overhead else ""))
    print(f"plant real-time factor through FMPy (CPU time): {factor['plant']}x"
          + (f" ({args.old}: {factor['plant_old']}x)" if "plant_old" in factor else ""))
    if "callgrind_instructions_per_step" in result:
        cg = result["callgrind_instructions_per_step"]
        print("C host, callgrind, set + doStep + get inclusive [instructions/step]: "
              + ", ".join(f"{k} {v}" for k, v in cg.items()))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
