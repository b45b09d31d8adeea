"""Cost of the co-simulation master per step, against a minimal hand loop over the same FMUs.

    python benchmarks/bench_master.py [--steps 4000] [--repeat 3] [--real] [--fmu-dir DIR] [--csv]

Cases (each in this process, one after the other):

1. two test integrators in feedback (doStep is nearly free, so the master's own cost shows);
2. with ``--real`` (needs the FMUs: ``drc-cosim build``): the paper wiring, DRC "b", 12 recorded columns.

For each case, the best of ``--repeat`` runs (the machine is shared: the minimum is the
figure least disturbed by other load):

- the master's wall time per step, timing off, recording in memory (``--csv``: streaming a
  CSV too), and its set-up cost per run (instantiate + initialize + free, a 0-step run);
- a minimal hand loop over the same FMUs: per component one fmi2SetReal, fmi2DoStep and one
  fmi2GetReal of the same variables the master reads (connection sources and recorded columns),
  argument arrays built once, the raw C functions as FMPy loaded them, nothing kept -- the least
  a Jacobi loop recording those signals can do;
- master / minimal, and the master's own cost per step (master - minimal) as a share of the
  minimal step (the issue's target: <= 10 % once the plant step is compiled);
- a timed run's split: doStep per component, get/set, record, rest.

``--callgrind`` counts instructions instead of seconds: valgrind's callgrind on this script,
collecting only during each run (client requests through a two-function C shim), every case
and mode run for N and 2N steps after a warm-up in one process; the difference over N is the
cost per step with set-up cancelled. Immune to the load of a shared machine.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from ctypes import c_double, c_uint
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "fmus"))


def minimal_loop(master, steps: int, h: float) -> float:
    """Wall time per step of a bare Jacobi loop over the master's components and wiring, reading the
    same variables the master reads (connection sources and recorded columns), recording nothing."""
    from drc_cosim.naming import split_name

    comps = master.components
    for comp in comps:
        comp.reset(0.0, steps * h)
    index = {c.name: i for i, c in enumerate(comps)}
    reads = [list(master.loop._reads[c.name]) for c in comps]   # what the master's loop reads per step
    inputs = [[] for _ in comps]
    for src, dst in master.exp.connections:
        (sc, sv), (dc, dv) = split_name(src), split_name(dst)
        si = index[sc]
        inputs[index[dc]].append((comps[index[dc]].variable(dv).valueReference, si, reads[si].index(sv)))
    calls = []
    for i, comp in enumerate(comps):
        fmu = comp.fmu
        rvr = [comp.variable(v).valueReference for v in reads[i]]
        ivr = [vr for vr, _, _ in inputs[i]]
        calls.append((fmu.dll.fmi2SetReal, fmu.dll.fmi2DoStep, fmu.dll.fmi2GetReal, fmu.component,
                      (c_uint * len(ivr))(*ivr), len(ivr), (c_double * len(ivr))(),
                      (c_uint * len(rvr))(*rvr), len(rvr), (c_double * len(rvr))(),
                      [(si, ix) for _, si, ix in inputs[i]]))
    values = []
    for (_, _, get, c, _, _, _, rvr, nr, rbuf, _) in calls:
        get(c, rvr, nr, rbuf)
        values.append(rbuf[:])
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * h
        for (set_, _, _, c, ivr, ni, ibuf, _, _, _, src) in calls:
            if ni:
                ibuf[:] = [values[si][ix] for si, ix in src]
                set_(c, ivr, ni, ibuf)
        for (_, do, _, c, *_rest) in calls:
            if do(c, t, h, 1) > 1:
                raise RuntimeError("doStep failed")
        new = []
        for (_, _, get, c, _, _, _, rvr, nr, rbuf, _) in calls:
            get(c, rvr, nr, rbuf)
            new.append(rbuf[:])
        values = new
    wall = (time.perf_counter() - t0) / steps
    for comp in comps:
        comp.free()
    return wall


def bench(name: str, make, steps: int, repeat: int) -> dict:
    from drc_cosim.master import Master

    exp = make(steps)
    Master(exp, log_sink=None).run()   # warm-up: unzip, load the libraries once
    walls, bases, inits = [], [], []
    for _ in range(repeat):
        m = Master(exp, log_sink=None)
        t0 = time.perf_counter()
        res = m.run()
        walls.append(time.perf_counter() - t0)
        assert res.completed, res.failure
        bases.append(minimal_loop(Master(exp, log_sink=None), steps, exp.step))
        zero = make(0)
        m0 = Master(zero, log_sink=None)
        t0 = time.perf_counter()
        m0.run()
        inits.append(time.perf_counter() - t0)
    init = min(inits)
    per_step = (min(walls) - init) / steps
    base = min(bases)
    timed = Master(exp, log_sink=None).run(timing=True).timing
    n = timed["steps"]
    split = {f"doStep {k}": 1e6 * v / n for k, v in timed["doStep"].items()}
    split["get/set"] = 1e6 * timed["exchange"] / n
    split["record"] = 1e6 * timed["record"] / n
    split["rest"] = 1e6 * (timed["wall"] - init) / n - sum(split.values())
    own = per_step - base
    print(f"\n{name}: {steps} steps, {exp.algorithm}, {len(res.columns) - 1} recorded columns, best of {repeat}")
    print(f"  master per step          {1e6 * per_step:9.2f} us   (set-up per run {1e3 * init:.1f} ms)")
    print(f"  minimal hand loop        {1e6 * base:9.2f} us")
    print(f"  master / minimal         {per_step / base:9.3f}")
    print(f"  master's own cost        {1e6 * own:9.2f} us per step = {100 * own / base:.1f} % of the minimal step")
    print("  timed run (clock reads included):")
    for k, v in split.items():
        print(f"    {k:<22} {v:9.2f} us/step")
    return {"per_step": per_step, "minimal": base, "init": init, "split": split}


def _experiments(tmp: str, real: bool, fmu_dir, csv: bool):
    from build_test_fmus import build

    from drc_cosim.master import ComponentSpec, Experiment
    from drc_cosim.scenario import load_scenario

    import os

    prebuilt = os.environ.get("BENCH_MASTER_INTEGRATOR")  # the callgrind children reuse the parent's build
    fmu = Path(prebuilt) if prebuilt else build(tmp)["CosimTestIntegrator"]
    out = Path(tmp) / "loop.csv" if csv else None

    def integrators(steps, h=1e-3):
        return Experiment([ComponentSpec("A", fmu, {"gain": -1.0, "x0": 1.0}), ComponentSpec("B", fmu)],
                          [("A.y", "B.u"), ("B.y", "A.u")], h, steps * h, output=out)

    def paper(steps):
        exp = load_scenario(ROOT / "drc_fmu" / "paper" / "scenarios" / "paper_b.toml",
                            output_dir=tmp if csv else None, fmu_dir=fmu_dir)
        exp.stop_time = steps * exp.step
        return exp
    cases = {"two test integrators": integrators}
    if real:
        cases[f"paper wiring, DRC b ({fmu_dir or 'FMU folder'})"] = paper
    return cases


_SHIM = r"""
#include <valgrind/callgrind.h>
void cg_start(void) { CALLGRIND_ZERO_STATS; CALLGRIND_TOGGLE_COLLECT; }
void cg_stop(void) { CALLGRIND_TOGGLE_COLLECT; CALLGRIND_DUMP_STATS; }
"""


def _shim(folder: Path):
    """ctypes handle on two callgrind client requests: collect from cg_start() to cg_stop(), then dump."""
    import ctypes
    import subprocess

    src, lib = folder / "cg_shim.c", folder / "cg_shim.so"
    src.write_text(_SHIM)
    subprocess.run(["cc", "-O1", "-shared", "-fPIC", str(src), "-o", str(lib)], check=True)
    return ctypes.CDLL(str(lib))


def _count_in_process(steps: int, real: bool, fmu_dir, csv: bool, folder: Path) -> None:
    """Under callgrind (collection off at start): each case and mode run for `steps` and 2 `steps`
    steps, warmed up first, each run collected alone and dumped (one dump per run, in this order)."""
    from drc_cosim.master import Master

    shim = _shim(folder)
    with tempfile.TemporaryDirectory() as tmp:
        for case, make in _experiments(tmp, real, fmu_dir, csv).items():
            for mode in ("minimal", "master"):
                for n in (0, steps, 2 * steps):   # n = 0: the warm-up, not collected
                    exp = make(max(n, 1))
                    m = Master(exp, log_sink=None)
                    if n:
                        shim.cg_start()
                    if mode == "master":
                        assert m.run().completed
                    else:
                        minimal_loop(m, exp.n_steps, exp.step)
                    if n:
                        shim.cg_stop()


def callgrind(steps: int, real: bool, fmu_dir, csv: bool) -> dict:
    """Instructions per step of the master and of the minimal loop, in one process (see `_count_in_process`)."""
    import os
    import re
    import subprocess

    from build_test_fmus import build

    folder = Path(tempfile.mkdtemp(prefix="bench_master_"))
    # one BLAS thread: OpenBLAS workers spin-wait after every product, instructions that depend on the
    # scheduling and not on the code (86 M of 93 M "extra" instructions in a 400-step paper run)
    env = dict(os.environ, BENCH_MASTER_INTEGRATOR=str(build(folder)["CosimTestIntegrator"]),
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cases = list(_experiments(str(folder), real, fmu_dir, csv))
    out = folder / "cg.out"
    cmd = ["valgrind", "--tool=callgrind", "--collect-atstart=no", f"--callgrind-out-file={out}", sys.executable,
           __file__, "--count", str(steps), str(folder)] + (["--real"] if real else []) + (
           ["--fmu-dir", fmu_dir] if fmu_dir else []) + (["--csv"] if csv else [])
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    dumps = sorted(folder.glob("cg.out.*"), key=lambda p: int(p.suffix[1:]))
    totals = [int(re.search(r"^summary:\s+(\d+)", d.read_text(errors="replace"), re.M).group(1)) for d in dumps]
    it = iter(totals)
    results = {}
    for case in cases:
        per = {}
        for mode in ("minimal", "master"):
            once, twice = next(it), next(it)
            per[mode] = (twice - once) / steps
        own = per["master"] - per["minimal"]
        print(f"\n{case}: instructions per step (callgrind, one process, {steps} -> {2 * steps} steps)")
        print(f"  minimal hand loop        {per['minimal']:12.0f}")
        print(f"  master                   {per['master']:12.0f}")
        print(f"  master's own cost        {own:12.0f} = {100 * own / per['minimal']:.1f} % of the minimal step")
        key = "integrators" if case.startswith("two test integrators") else "paper"
        results[key] = {"case": case, "minimal": round(per["minimal"]), "master": round(per["master"]),
                        "own": round(own), "own_percent": round(100 * own / per["minimal"], 1)}
    return results


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--real", action="store_true", help="also the paper wiring on the built FMUs")
    p.add_argument("--fmu-dir", help="with --real: the FMU folder (default: $DRC_COSIM_FMU_DIR, else ./fmus)")
    p.add_argument("--csv", action="store_true", help="stream each run's CSV to a temporary folder too")
    p.add_argument("--callgrind", action="store_true", help="count instructions per step instead (valgrind)")
    p.add_argument("--json", help="with --callgrind: also write the counts to this JSON file (docs/data record)")
    p.add_argument("--count", nargs=2, metavar=("STEPS", "FOLDER"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.count:
        _count_in_process(int(args.count[0]), args.real, args.fmu_dir, args.csv, Path(args.count[1]))
        return 0
    if args.callgrind:
        results = callgrind(max(1, args.steps // 4), args.real, args.fmu_dir, args.csv)
        if args.json:
            import json

            command = "python benchmarks/bench_master.py --callgrind --steps %d%s --json %s" % (
                args.steps, " --real" if args.real else "", args.json)
            Path(args.json).write_text(json.dumps({"command": command, "unit": "instructions per step",
                                                   "cases": results}, indent=2) + "\n")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        for case, make in _experiments(tmp, args.real, args.fmu_dir, args.csv).items():
            bench(case, make, args.steps, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
