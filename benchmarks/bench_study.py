"""What a study run costs in a Dask worker against the same run in a plain loop in this process.

    python benchmarks/bench_study.py [--runs 40] [--workers 2] [--seed 1]

A seeded sample of the default study's stage-one points (open-loop families, feedback families
and conditions mixed as in the study) runs through `drc_fmu.study.sweep.run_sweep` three ways,
each into a fresh results file: a plain loop in this process (``plain=True``, with one BLAS thread
as in a worker), a one-worker LocalCluster and a `--workers` LocalCluster with the study's Dask
settings (`drc_fmu.study.sweep.CLUSTER_CONFIG`), and a `--workers` LocalCluster with Dask's
defaults; the CPU that each idle cluster burns by itself is measured too. Before each timed sweep every process that runs
points has run one point of each condition of the sample (the per-condition static tables and
the imports are paid there, and reported apart as the "cold" cost), so the timed sweeps compare
the steady state a 3000-run study is in.

Per path it prints: the wall time and runs/s; per run, the mean wall of a run as the record has
it, the CPU time of the thread that ran it (``cpu``), the CPU of the worker processes (the task
thread plus the worker's event loop and monitors), of this process (the client, a LocalCluster's
scheduler and nannies, the results file) and of nanny processes (a cluster started elsewhere); and
the ratios of run wall and run CPU to
the plain loop's, measured in this same process. The 1-minute load average before and after is
printed with it: seconds on a shared machine are only comparable within one run of this script.
"""

from __future__ import annotations

import os

# the plain loop in the workers' conditions: a Nanny starts its worker with one BLAS/OpenMP thread
for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import random
import tempfile
import time
from pathlib import Path

import psutil  # noqa: E402

from drc_fmu.study import design  # noqa: E402
from drc_fmu.study.runner import run_point  # noqa: E402
from drc_fmu.study.sweep import CLUSTER_CONFIG, dask_client, run_sweep  # noqa: E402


def sample(n: int, seed: int) -> list:
    return random.Random(seed).sample(design.stage_one(design.study("default")), n)


def warm(points) -> float:
    """Run one point of each condition of `points` here; return the CPU time [s] it took."""
    c0 = time.process_time()
    seen = set()
    for m, c in points:
        if c.name not in seen:
            seen.add(c.name)
            run_point(m, c)
    return time.process_time() - c0


def _cpu(procs) -> float:
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def idle(client, seconds: float = 5.0) -> dict:
    """CPU [s per wall s] of this process, the workers and the nannies while the cluster waits for work."""
    me = psutil.Process()
    workers, nannies = _processes(client)
    before = (_cpu([me]), _cpu(workers), _cpu(nannies))
    t0 = time.perf_counter()
    time.sleep(seconds)
    wall = time.perf_counter() - t0
    return dict(zip(("main", "workers", "nannies"),
                    ((a - b) / wall for a, b in zip((_cpu([me]), _cpu(workers), _cpu(nannies)), before))))


def _processes(client) -> tuple[list, list]:
    """The worker processes and their nanny processes (a LocalCluster's nannies live in this process: none)."""
    workers = [psutil.Process(pid) for pid in client.run(os.getpid).values()]
    nannies = {p.parent().pid: p.parent() for p in workers if p.parent().pid != os.getpid()}
    return workers, list(nannies.values())


def timed(points, client=None):
    me = psutil.Process()
    worker_procs, nanny_procs = [], []
    if client is not None:
        worker_procs, nanny_procs = _processes(client)
    before = (_cpu([me]), _cpu(worker_procs), _cpu(nanny_procs))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        records = run_sweep(points, Path(tmp) / "runs.jsonl", quiet=True, plain=client is None, client=client)
        wall = time.perf_counter() - t0
    after = (_cpu([me]), _cpu(worker_procs), _cpu(nanny_procs))
    assert len(records) == len(points) and not any(r["error"] for r in records)
    n = len(points)
    main, work, nanny = (a - b for a, b in zip(after, before))
    if client is None:   # the plain loop runs in this process: its CPU is the runs'
        main, work = 0.0, main
    return {"wall": wall, "run_wall": sum(r["wall"] for r in records) / n, "run_cpu": sum(r["cpu"] for r in records) / n,
            "worker_cpu": work / n, "main_cpu": main / n, "nanny_cpu": nanny / n}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    pts = sample(args.runs, args.seed)
    families = sorted({m["family"] for m, _ in pts})
    print(f"{args.runs} stage-one points of the default study (seed {args.seed}), {len({c.name for _, c in pts})} "
          f"conditions, {len(families)} families; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')} here")
    load0 = os.getloadavg()[0]
    cold = warm(pts)
    rows = [("plain loop", timed(pts))]
    idles = []
    for n, config, tag in ((1, None, ""), (args.workers, None, ""), (args.workers, {}, ", Dask defaults")):
        with dask_client(workers=n, config=config) as client:
            client.run(warm, pts)
            time.sleep(1.0)
            idles.append((f"{n} workers{tag}", idle(client)))
            rows.append((f"LocalCluster, {n} worker{'s' if n > 1 else ''}{tag}", timed(pts, client)))
    load1 = os.getloadavg()[0]
    print(f"cold: one run per condition in this process {cold:.1f} s CPU "
          f"({cold / len({c.name for _, c in pts}):.2f} s per condition: imports, static tables)")
    head = ("path", "wall [s]", "runs/s", "run wall", "run CPU", "workers CPU", "main CPU", "nannies CPU",
            "wall/plain", "CPU/plain")
    print(f"{head[0]:40s}" + "".join(f"{h:>12s}" for h in head[1:]))
    base = rows[0][1]
    for name, r in rows:
        print(f"{name:40s}{r['wall']:12.2f}{args.runs / r['wall']:12.2f}{r['run_wall']:12.3f}{r['run_cpu']:12.3f}"
              f"{r['worker_cpu']:12.3f}{r['main_cpu']:12.3f}{r['nanny_cpu']:12.3f}"
              f"{r['run_wall'] / base['run_wall']:12.2f}{r['run_cpu'] / base['run_cpu']:12.2f}")
    print("per-run columns in s per run; 'workers CPU' is the worker processes' CPU (the plain loop: this process's)")
    print("an idle cluster's own CPU [s per wall s] (this process with the scheduler, nannies and client; workers):")
    for name, r in idles:
        print(f"  {name:28s} main {r['main']:.3f}  workers {r['workers']:.3f}  nannies {r['nannies']:.3f}  "
              f"total {sum(r.values()):.3f} of {os.cpu_count()} cores")
    print(f"(the study's clusters run with {CLUSTER_CONFIG})")
    print(f"load average (1 min): {load0:.2f} before, {load1:.2f} after; {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
