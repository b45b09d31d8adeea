"""Speed of the native DRC FMU: callgrind instruction counts and FMPy wall time against an empty C FMU.

Run::

    python benchmarks/bench_drc_native.py [--fmu fmus/DelayedReferenceControl.fmu] [--rounds 9]

Prints three figures (docs/conformance.md quotes them):

1. **Instructions per 1 ms step** in the C host ``tests/hosts/fmi2_host.c`` (no Python), counted by
   ``valgrind --tool=callgrind`` (deterministic, unlike wall time on a shared machine): the
   inclusive count of ``fmi2DoStep`` per call, and the whole per-step cost of the host loop
   (input interpolation, fmi2SetReal, fmi2DoStep, fmi2GetReal of the 5 outputs) from the
   difference of runs of different length, for the DRC FMU and for the empty C FMU of
   ``benchmarks/empty_fmu`` (same interface shape, does nothing). DRC minus empty is what the
   DRC FMU itself costs per step. Given over the whole example record (3 s, the move from 0.5 s
   to 1.1 s) and over the move alone (beta != 0: the full law at every RK4 stage).
2. **Wall time of set + doStep + get through FMPy's FMU2Slave**, the DRC FMU and the empty FMU
   in the same process, interleaved rounds over the same strains (median of the rounds), and
   their ratio (target <= 1.2: the DRC FMU adds little to what FMPy's ctypes calls cost anyway).
3. The same for the **old pythonfmu DRC FMU** (the project's DRC FMU before the native one,
   rebuilt from git history, commit 852150b, with pythonfmu; its own empty-FMU baseline in its
   own process, which exits with ``os._exit`` because pythonfmu 0.7 can abort at interpreter
   exit). If git history is unavailable the README's old figure is printed instead.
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
import textwrap
import time
from pathlib import Path

import numpy as np

PROJECT = Path(__file__).resolve().parents[1]
STRAINS = PROJECT / "fmus" / "examples" / "strains.csv"
OLD_COMMIT = "852150b"                 # last commit with only the pythonfmu DRC FMU
OLD_README_FIGURE = "12.4-13.7 us/step (README before the native FMU)"
sys.path.insert(0, str(PROJECT / "tests"))
from hosts import compile_host, read_model, unzip  # noqa: E402


def load_empty_build():
    spec = importlib.util.spec_from_file_location("empty_fmu_build", PROJECT / "benchmarks" / "empty_fmu" / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def drc_start_values() -> dict:
    from drc_fmu.control.design import preset_start_values

    return preset_start_values("b")


# ------------------------------------------------------------------ callgrind in the C host

def host_args(host: Path, fmu_dir: Path, start_values: dict, stop: float, tmp: Path) -> list[str]:
    model = read_model(fmu_dir)
    args = [str(host), str(fmu_dir), model.model_identifier, model.guid, "--stop", repr(stop), "--quiet"]
    for name, value in start_values.items():
        var = model.variables[name]
        prefix = {"Real": "r", "Boolean": "b", "String": "s"}.get(var.type, "i")
        value = int(value) if prefix == "b" else value
        args += ["--set", f"{prefix}:{var.value_reference}={value}"]
    header = open(STRAINS).readline().strip().split(",")
    names = {"strain_crank": "u1", "strain_follower": "u2"} if model.model_identifier == "Empty" else {}
    vr_header = ["time", *[str(model.vr(names.get(h, h))) for h in header[1:]]]
    inputs = tmp / f"inputs_{model.model_identifier}.csv"
    inputs.write_text(",".join(vr_header) + "\n" + "".join(open(STRAINS).readlines()[1:]))
    outputs = ("q_ref", "qd_ref", "tau", "l", "beta") if model.model_identifier != "Empty" else (
        "y1", "y2", "y3", "y4", "y5")
    return args + ["--input", str(inputs), "--record", ",".join(str(model.vr(n)) for n in outputs)]


def callgrind(args: list[str], out: Path) -> dict[str, int]:
    """Total Ir and inclusive Ir of the fmi2 calls of one host run under callgrind."""
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *args],
                   check=True, capture_output=True)
    text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                          check=True, capture_output=True, text=True).stdout
    total = int(re.search(r"([\d,]+) \(100\.0+%\)\s+PROGRAM TOTALS", text).group(1).replace(",", ""))
    counts = {"total": total}
    for fn in ("fmi2DoStep", "fmi2SetReal", "fmi2GetReal"):
        m = re.search(rf"^\s*([\d,]+) \([\s\d.]+%\)\s+\S*:{fn}\b", text, re.MULTILINE)
        counts[fn] = int(m.group(1).replace(",", "")) if m else 0
    return counts


def instruction_counts(host: Path, fmu_dir: Path, start_values: dict, tmp: Path) -> dict[str, float]:
    """Per-step instruction counts: fmi2DoStep inclusive, and whole loop from run differences."""
    stops = {"none": 0.001, "rest": 0.5, "move_end": 1.1, "all": 3.0}
    runs = {k: callgrind(host_args(host, fmu_dir, start_values, stop, tmp), tmp / f"cg_{fmu_dir.name}_{k}.out")
            for k, stop in stops.items()}
    steps = {k: round(stop / 1e-3) for k, stop in stops.items()}

    def per_step(a, b, key="total"):
        return (runs[b][key] - runs[a][key]) / (steps[b] - steps[a])

    return {"doStep_per_call": runs["all"]["fmi2DoStep"] / steps["all"],
            "doStep_per_call_move": per_step("rest", "move_end", "fmi2DoStep"),
            "set_step_get_per_step": sum(runs["all"][f] for f in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal"))
            / steps["all"],
            "loop_per_step": per_step("none", "all"),
            "loop_per_step_move": per_step("rest", "move_end")}


# ------------------------------------------------------------------ FMPy wall time

FMPY_TIMING = textwrap.dedent('''
    import json, statistics, sys, time
    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def timer(path, start_values, inputs, outputs):
        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        fmu.instantiate()
        u = [vr[n] for n in inputs]
        y = [vr[n] for n in outputs]

        def start():
            fmu.reset()
            fmu.setupExperiment(startTime=0.0)
            for name, value in start_values.items():
                (fmu.setBoolean if isinstance(value, bool) else fmu.setString if isinstance(value, str)
                 else fmu.setReal)([vr[name]], [value])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()

        def one_round(strains):
            start()
            set_real, do_step, get_real = fmu.setReal, fmu.doStep, fmu.getReal
            t0 = time.perf_counter()
            for k, row in enumerate(strains):
                set_real(u, row)
                do_step(k * 1e-3, 1e-3)
                get_real(y)
            return (time.perf_counter() - t0) / len(strains)
        return one_round

    def measure(fmus, strains, rounds):
        """Interleaved rounds, each over the whole record; median seconds per step by FMU."""
        times = {name: [] for name in fmus}
        for r in range(rounds):
            order = list(fmus) if r % 2 == 0 else list(fmus)[::-1]
            for name in order:
                times[name].append(fmus[name](strains))
        return {name: statistics.median(v) for name, v in times.items()}, times
''')


def fmpy_timing_code(fmus: dict[str, tuple[str, dict, tuple, tuple]], rounds: int, clean_exit: bool) -> str:
    strains = np.loadtxt(STRAINS, delimiter=",", skiprows=1)[:, 1:].tolist()
    body = FMPY_TIMING + textwrap.dedent(f'''
        strains = {json.dumps(strains)}
        fmus = {{name: timer(*spec) for name, spec in {fmus!r}.items()}}
        median, times = measure(fmus, strains, {rounds})
        ratios = [t / e for t, e in zip(times[{list(fmus)[1]!r}], times["empty"])]
        print(json.dumps({{"median_s": median, "ratio_median": statistics.median(ratios)}}))
        sys.stdout.flush()
    ''')
    if clean_exit:      # pythonfmu 0.7 may abort in interpreter teardown, after the figures are printed
        body += "import os; os._exit(0)\n"
    return body


def run_fmpy_timing(fmus, rounds: int, clean_exit: bool = False, env=None) -> dict:
    proc = subprocess.run([sys.executable, "-c", fmpy_timing_code(fmus, rounds, clean_exit)],
                          capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
    if proc.returncode != 0:
        raise RuntimeError(f"timing process failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def build_old_pythonfmu_drc(tmp: Path) -> Path | None:
    """The pythonfmu DRC FMU of commit 852150b, built from ``git archive`` (None if git cannot)."""
    tree = tmp / "old_tree"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(PROJECT), "archive", OLD_COMMIT], capture_output=True)
    if archive.returncode != 0:
        return None
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
    code = (f"import sys; sys.path.insert(0, {str(tree)!r})\n"
            "from drc_fmu.fmi.build import build\n"
            f"print(build(['DelayedReferenceControl'], out={str(tmp / 'old')!r}, force=True, quiet=True)[0])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(tree))
    return Path(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0 else None


# ------------------------------------------------------------------ main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu", type=Path, help="DRC FMU (default: built now with drc_fmu.fmi.native_build)")
    ap.add_argument("--rounds", type=int, default=9, help="interleaved FMPy rounds of 3000 steps")
    ap.add_argument("--no-old", action="store_true", help="skip the old pythonfmu FMU")
    ap.add_argument("--json", type=Path, help="write the figures (and this command) to this file")
    args = ap.parse_args(argv)
    record = {"command": "python benchmarks/bench_drc_native.py" + (" --no-old" if args.no_old else "")
              + (f" --rounds {args.rounds}" if args.rounds != 9 else "") + (f" --json {args.json}" if args.json else "")}
    with tempfile.TemporaryDirectory(prefix="bench_drc_native_") as tmp:
        tmp = Path(tmp)
        if args.fmu is None:
            from drc_fmu.fmi.native_build import build
            args.fmu = Path(build(tmp / "drc", force=True, quiet=True))
        empty_fmu = load_empty_build().build(tmp / "empty")
        drc_dir, empty_dir = unzip(args.fmu, tmp / "drc_unzipped"), unzip(empty_fmu, tmp / "empty_unzipped")
        host = compile_host(tmp)
        start_values = drc_start_values()

        print(f"C host + valgrind --tool=callgrind, example strains ({STRAINS.name}), 1 ms steps "
              "[instructions per step]")
        drc = instruction_counts(host, drc_dir, start_values, tmp)
        empty = instruction_counts(host, empty_dir, {}, tmp)
        print(f"  {'':34s} {'DRC':>10s} {'empty':>10s} {'DRC-empty':>10s}")
        record["callgrind_instructions_per_step"] = {
            key: {"DRC": round(drc[key]), "empty": round(empty[key]), "DRC_minus_empty": round(drc[key] - empty[key])}
            for key in drc}
        for key, label in (("doStep_per_call", "fmi2DoStep, whole record"),
                           ("doStep_per_call_move", "fmi2DoStep, during the move"),
                           ("set_step_get_per_step", "set + doStep + get, whole record"),
                           ("loop_per_step", "host loop per step, whole record"),
                           ("loop_per_step_move", "host loop per step, during move")):
            print(f"  {label:34s} {drc[key]:10.0f} {empty[key]:10.0f} {drc[key] - empty[key]:10.0f}")

        print(f"\nFMPy FMU2Slave, set + doStep + get, {args.rounds} interleaved rounds of "
              f"{sum(1 for _ in open(STRAINS)) - 1} steps, same process [us/step, median]")
        inputs, outputs = ("strain_crank", "strain_follower"), ("q_ref", "qd_ref", "tau", "l", "beta")
        empty_spec = (str(empty_fmu), {}, ("u1", "u2"), ("y1", "y2", "y3", "y4", "y5"))
        new = run_fmpy_timing({"empty": empty_spec, "drc": (str(args.fmu), start_values, inputs, outputs)},
                              args.rounds)
        e, d = new["median_s"]["empty"] * 1e6, new["median_s"]["drc"] * 1e6
        print(f"  empty C FMU                 {e:7.2f}")
        print(f"  DRC, native C               {d:7.2f}   ratio to empty {new['ratio_median']:.3f} (target <= 1.2)")
        record["fmpy_wall_us_per_step"] = {"empty": round(e, 2), "DRC": round(d, 2)}
        record["fmpy_ratio_to_empty"] = round(new["ratio_median"], 3)
        record["load_average"] = round(os.getloadavg()[0], 1)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(record, indent=2) + "\n")
        if args.no_old:
            return 0
        old_fmu = build_old_pythonfmu_drc(tmp)
        if old_fmu is None:
            print(f"  DRC, old pythonfmu          {OLD_README_FIGURE}")
            return 0
        old = run_fmpy_timing({"empty": empty_spec, "drc": (str(old_fmu), {}, inputs, outputs)},
                              args.rounds, clean_exit=True)
        eo, do = old["median_s"]["empty"] * 1e6, old["median_s"]["drc"] * 1e6
        print(f"  DRC, old pythonfmu ({OLD_COMMIT}) {do:7.2f}   ratio to empty {old['ratio_median']:.3f} "
              f"(its own process; empty there {eo:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
