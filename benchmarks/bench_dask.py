"""Dask overhead of the comparison study's sweep against a plain loop in this process.

    python benchmarks/bench_dask.py [--runs 16] [--workers 2]

Runs the same `--runs` study points (trapezoids of different durations, nominal plant, 3 s)
three ways, each into a fresh results file: a plain loop in this process
(``run_sweep(plain=True)``), a one-worker LocalCluster and a `--workers` LocalCluster (cluster
start-up included: that is what a user waits for). Prints wall times, runs per second, the
Dask overhead per run (1 worker vs plain) and the speed-up of `--workers` workers over plain.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from drc_fmu.study.sweep import run_sweep


def points(n):
    return [({"family": "trapezoid", "t_motion": round(0.6 + 0.01 * i, 2)}, "nominal") for i in range(n)]


def timed(pts, **kwargs):
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        records = run_sweep(pts, Path(tmp) / "runs.jsonl", quiet=True, **kwargs)
        wall = time.perf_counter() - t0
    assert len(records) == len(pts) and not any(r["error"] for r in records)
    return wall, sum(r["wall"] for r in records)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=16)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    pts = points(args.runs)
    plain, plain_cpu = timed(pts, plain=True)
    one, one_cpu = timed(pts, workers=1)
    many, many_cpu = timed(pts, workers=args.workers)
    print(f"{args.runs} runs of 3 s (nominal plant, 1 ms step)")
    print(f"{'path':26s} {'wall [s]':>9s} {'runs/s':>8s} {'sum of run walls [s]':>21s}")
    for name, wall, cpu in (("plain loop", plain, plain_cpu), ("LocalCluster, 1 worker", one, one_cpu),
                            (f"LocalCluster, {args.workers} workers", many, many_cpu)):
        print(f"{name:26s} {wall:9.2f} {args.runs / wall:8.2f} {cpu:21.2f}")
    print(f"Dask overhead (1 worker vs plain): {one - plain:+.2f} s in total, {(one - plain) / args.runs * 1e3:+.0f} ms "
          f"per run, ratio {one / plain:.2f}")
    print(f"speed-up of {args.workers} workers over the plain loop: {plain / many:.2f}x")


if __name__ == "__main__":
    main()
