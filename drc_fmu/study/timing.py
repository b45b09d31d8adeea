"""What a study costs on idle cores, estimated from a sample of its runs timed in one process.

A study's wall time on a shared machine says little about the machine alone; CPU time per run
does (it excludes the time the run waited for a core). :func:`sample` runs a seeded sample of the
study's stage-one points and of its stage-two points (the configurations a finished run of the
study selected, from its ``summary.json``) one after another in this process, without Dask, and
records the CPU and wall time of each; :func:`estimate` scales the means to the study's run counts
and divides by the cores (the sweep is embarrassingly parallel: one single-threaded worker per
core). What the estimate leaves out: Dask's start-up and scheduling (about 2 s,
benchmarks/bench_dask.py), the selection between the stages and the tables and figures, which
``run_study`` draws in the calling process after the sweeps (timed separately by the caller).

``python -m drc_fmu.study.timing RUN_DIR OUT.json [N_ONE N_TWO]`` writes the record.
"""

from __future__ import annotations

import json
import random
import time
from pathlib import Path

import numpy as np

from . import design
from .runner import run_point

SEED = 20261220


def sample(summary: dict, n_one: int = 30, n_two: int = 10, study: str = "default", seed: int = SEED) -> list[dict]:
    """CPU and wall time [s] of `n_one` stage-one and `n_two` stage-two points of `study`, drawn with `seed`."""
    s = design.study(study)
    one, two = design.stage_one(s), design.stage_two(s, summary["selected"])
    rng = random.Random(seed)
    points = [("one", p) for p in rng.sample(one, min(n_one, len(one)))]
    points += [("two", p) for p in rng.sample(two, min(n_two, len(two)))]
    out = []
    for stage, (method, condition) in points:
        w0, c0 = time.perf_counter(), time.process_time()
        r = run_point(method, condition)
        out.append({"stage": stage, "label": r["label"], "condition": r["condition"],
                    "cpu": time.process_time() - c0, "wall": time.perf_counter() - w0})
    return out


def estimate(runs: list[dict], n_one: int, n_two: int, cores: int = 2) -> dict:
    """Mean CPU per run of each stage [s] and the sweeps' CPU total and wall on `cores` idle cores [s]."""
    mean = {st: float(np.mean([r["cpu"] for r in runs if r["stage"] == st])) for st in ("one", "two")}
    total = n_one * mean["one"] + n_two * mean["two"]
    return {"cpu_per_run_one": mean["one"], "cpu_per_run_two": mean["two"], "runs_one": n_one, "runs_two": n_two,
            "sweep_cpu": total, "cores": cores, "sweep_wall_idle": total / cores}


def record(run_dir, path, n_one: int = 30, n_two: int = 10, study: str = "default") -> dict:
    """Time a sample of the study run in `run_dir` and write runs + estimate as JSON to `path`."""
    import os

    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    s = design.study(study)
    load_before = os.getloadavg()[0]
    runs = sample(summary, n_one, n_two, study)
    out = {"command": f"python -m drc_fmu.study.timing {run_dir} {path} {n_one} {n_two}",
           "load_average_1min": [load_before, os.getloadavg()[0]],
           **estimate(runs, len(design.stage_one(s)), len(design.stage_two(s, summary["selected"]))), "runs": runs}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return out


if __name__ == "__main__":
    import sys

    if len(sys.argv) not in (3, 5):
        raise SystemExit("usage: python -m drc_fmu.study.timing RUN_DIR OUT.json [N_ONE N_TWO]")
    record(sys.argv[1], sys.argv[2], *(int(x) for x in sys.argv[3:]))
