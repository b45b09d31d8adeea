"""Count crashes of processes that load the plant FMU: at reload, at exit, in every kind of host.

    python benchmarks/abort_counts.py                      # 200 fmpy, 50 libcosim, 50 C host, 20 reloads (~6 min)
    python benchmarks/abort_counts.py --fmpy 25 --libcosim 10 --c-host 10 --reload 20
    python benchmarks/abort_counts.py --fmu /tmp/old/FlexibleFourBar.fmu --fmpy 200   # an FMU built elsewhere

Each run is a fresh process started the way a user starts it, with no workaround of this
project (no ``os._exit``, no unzip-once, no preload):

``fmpy``      ``python -m fmpy simulate FlexibleFourBar.fmu --stop-time 0.2``
``libcosim``  ``python -m drc_cosim.libcosim_run paper_b --out X.csv`` (both FMUs of the paper scenario)
``libcosim-user``  ``tests/user_style/libcosim_user.py``: a libcosimpy script whose execution is freed
              by libcosimpy at interpreter shutdown; a run that prints "fatal" counts as failed
``c-host``    the generic C host of ``tests/hosts`` (no Python in the program; the FMU's binary
              brings libpython in itself): 0.1 s of the plant, twice (``--cycles 2``: instantiate,
              run, free, instantiate again, the second run bit-identical to the first);
              ``--c-host-preload LIBPYTHON`` for a binary that needs ``LD_PRELOAD`` (pythonfmu's)
``reload``    ONE Python process calling ``fmpy.simulate_fmu(<the .fmu path>)`` N times (FMPy
              unzips into a new temporary folder and deletes it on every call); the count is
              the number of calls that completed

A run is counted as an *abort* when it ends by a signal (SIGSEGV, SIGABRT: "corrupted
double-linked list", ...), as *failed* when it exits non-zero otherwise, and is printed with
its stderr tail either way. Runs go ``--jobs`` at a time under ``nice``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

PROJECT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(PROJECT))

RELOAD = textwrap.dedent("""
    import sys, fmpy
    path, n = sys.argv[1], int(sys.argv[2])
    for i in range(n):
        r = fmpy.simulate_fmu(path, stop_time=0.05, output_interval=0.01)
        assert len(r) == 6, len(r)
        print("call", i + 1, "ok", flush=True)
""")


def _outcome(proc: subprocess.CompletedProcess) -> str:
    if proc.returncode < 0:
        return f"abort ({signal.Signals(-proc.returncode).name})"
    return "ok" if proc.returncode == 0 else f"failed (exit {proc.returncode})"


def _run(cmd: list[str], cwd: Path, env=None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(["nice", "-n", "10", *cmd], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def fmpy_run(fmu: Path, tmp: Path, k: int) -> subprocess.CompletedProcess:
    return _run([sys.executable, "-m", "fmpy", "simulate", str(fmu), "--stop-time", "0.2",
                 "--output-file", str(tmp / f"fmpy_{k}.csv")], tmp)


def libcosim_run(fmu: Path, tmp: Path, k: int) -> subprocess.CompletedProcess:
    return _run([sys.executable, "-m", "drc_cosim.libcosim_run", "paper_b", "--fmu-dir", str(fmu.parent),
                 "--out", str(tmp / f"libcosim_{k}.csv")], PROJECT)


def libcosim_user_run(fmu: Path, tmp: Path, k: int) -> subprocess.CompletedProcess:
    proc = _run([sys.executable, str(PROJECT / "tests" / "user_style" / "libcosim_user.py"),
                 str(fmu.parent / "DelayedReferenceControl.fmu"), str(fmu), "0.3"], tmp)
    if proc.returncode == 0 and "fatal" in (proc.stdout + proc.stderr).lower():
        return subprocess.CompletedProcess(proc.args, 98, proc.stdout, proc.stderr + "\n(a fatal message: exit 98)")
    return proc


def c_host_run(host: Path, unzipped: Path, tmp: Path, k: int, preload: str | None, stop: float,
               cycles: int) -> subprocess.CompletedProcess:
    from tests.hosts import run_host

    work = tmp / f"host_{k}"
    work.mkdir()
    wrapper = ["env", f"LD_PRELOAD={preload}"] if preload else []
    run = run_host(host, unzipped, record=["q", "strain_crank"], stop=stop, step=1e-3, cycles=cycles,
                   wrapper=[*wrapper, "nice", "-n", "10"], work_dir=work, timeout=300)
    return subprocess.CompletedProcess(["fmi2_host"], run.returncode, run.stdout, run.stderr)


def count(name: str, n: int, job, jobs: int) -> dict:
    t0 = time.perf_counter()
    outcomes: dict[str, int] = {}
    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
        for k, proc in enumerate(pool.map(job, range(n))):
            outcome = _outcome(proc)
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
            if outcome != "ok":
                tail = "\n    ".join(proc.stderr.strip().splitlines()[-4:])
                print(f"  {name} run {k}: {outcome}\n    {tail}", flush=True)
    aborts = sum(v for o, v in outcomes.items() if o.startswith("abort"))
    failed = sum(v for o, v in outcomes.items() if o.startswith("failed"))
    print(f"{name:9s} runs {n:4d}  exit 0 {outcomes.get('ok', 0):4d}  aborts {aborts:3d}  other failures {failed:3d}"
          f"  ({time.perf_counter() - t0:.0f} s)  {outcomes}", flush=True)
    return {"runs": n, "ok": outcomes.get("ok", 0), "aborts": aborts, "failed": failed}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", type=Path, default=PROJECT / "fmus" / "FlexibleFourBar.fmu")
    parser.add_argument("--fmpy", type=int, default=200, help="runs of `python -m fmpy simulate`")
    parser.add_argument("--libcosim", type=int, default=50, help="runs of the libcosim runner")
    parser.add_argument("--libcosim-user", type=int, default=20,
                        help="runs of tests/user_style/libcosim_user.py (freed at interpreter shutdown)")
    parser.add_argument("--c-host", type=int, default=50, help="runs of the C host")
    parser.add_argument("--reload", type=int, default=20, help="simulate_fmu calls in one process")
    parser.add_argument("--c-host-preload", metavar="LIBPYTHON", default=None,
                        help="run the C host with LD_PRELOAD=LIBPYTHON (what pythonfmu's own binary needs)")
    parser.add_argument("--c-host-stop", type=float, default=0.1, help="simulated time per C host cycle [s]")
    parser.add_argument("--c-host-cycles", type=int, default=2, help="instantiate...free cycles per C host run")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="write the counts (and this command) to this file")
    args = parser.parse_args(argv)
    fmu = args.fmu.resolve()
    results = {}
    with tempfile.TemporaryDirectory(prefix="abort_counts_") as tmp:
        tmp = Path(tmp)
        if args.fmpy:
            results["fmpy"] = count("fmpy", args.fmpy, lambda k: fmpy_run(fmu, tmp, k), args.jobs)
        if args.libcosim:
            results["libcosim"] = count("libcosim", args.libcosim, lambda k: libcosim_run(fmu, tmp, k), args.jobs)
        if args.libcosim_user:
            results["libcosim-user"] = count("libcosim-user", args.libcosim_user,
                                             lambda k: libcosim_user_run(fmu, tmp, k), args.jobs)
        if args.c_host:
            from fmpy import extract

            from tests.hosts import compile_host

            host = compile_host(tmp)
            unzipped = Path(extract(str(fmu), str(tmp / "unzipped")))
            results["c-host"] = count("c-host", args.c_host, lambda k: c_host_run(host, unzipped, tmp, k, args.c_host_preload,
                                                                args.c_host_stop, args.c_host_cycles),
                                      args.jobs)
        if args.reload:
            proc = _run([sys.executable, "-c", RELOAD, str(fmu), str(args.reload)], tmp)
            done = proc.stdout.count(" ok")
            print(f"reload    simulate_fmu calls in one process: {done} of {args.reload} completed, "
                  f"process {_outcome(proc)}", flush=True)
            if proc.returncode:
                print("    " + "\n    ".join(proc.stderr.strip().splitlines()[-6:]))
            results["reload"] = {"runs": args.reload, "ok": done, "aborts": int(proc.returncode < 0),
                                 "failed": args.reload - done}
    bad = sum(r["aborts"] + r["failed"] for r in results.values())
    print("all clean" if not bad else f"{bad} bad runs")
    if args.json:
        options = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()
                           if k in ("fmpy", "libcosim", "libcosim_user", "c_host", "reload"))
        args.json.write_text(json.dumps({"command": f"python benchmarks/abort_counts.py {options} --json {args.json}",
                                         "load_average": round(os.getloadavg()[0], 1), **results}, indent=2) + "\n")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
