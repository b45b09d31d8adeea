"""What a study costs on idle cores, estimated from a sample of its runs timed one at a time.

A study's wall time on a shared machine says little about the machine alone; CPU time per run
does (it excludes the time the run waited for a core). :func:`sample` runs a seeded sample of the
study's stage-one points and of its stage-two points (the configurations a finished run of the
study selected, from its ``summary.json``) one after another on a one-worker LocalCluster (the
sweep's workers' conditions: one BLAS thread, `drc_fmu.study.sweep.CLUSTER_CONFIG`), and records the
CPU time of the thread that ran each (the record's ``cpu``) and its wall time. Each condition's
static-strain tables, which a sweep computes once per condition, are computed apart and timed
apart. :func:`estimate` scales the means to the study's run counts, adds the tables, and divides
by the cores (the sweep is embarrassingly parallel: one single-threaded worker per core). What the
estimate leaves out: Dask's start-up and scheduling (a few seconds, benchmarks/bench_study.py), the
selection between the stages and the tables and figures (timed by ``run_study``).

``python -m drc_fmu.study.timing RUN_DIR OUT.json [N_ONE N_TWO]`` writes the record.
"""

from __future__ import annotations

import json
import random
import time
from pathlib import Path

import numpy as np

from . import design
from .runner import run_point, static_tables

SEED = 20261220


def _tables_cpu(condition) -> tuple[dict, float]:
    c0 = time.thread_time()
    tables = static_tables(condition)
    return tables, time.thread_time() - c0


def sample(summary: dict, n_one: int = 30, n_two: int = 10, study: str = "default",
           seed: int = SEED) -> tuple[list[dict], dict]:
    """CPU and wall time [s] of `n_one` stage-one and `n_two` stage-two points of `study`, drawn with `seed`,
    and the CPU time [s] of each of their conditions' static tables (by condition name)."""
    from .sweep import dask_client

    s = design.study(study)
    one, two = design.stage_one(s), design.stage_two(s, summary["selected"])
    rng = random.Random(seed)
    points = [("one", p) for p in rng.sample(one, min(n_one, len(one)))]
    points += [("two", p) for p in rng.sample(two, min(n_two, len(two)))]
    out = []
    with dask_client(workers=1) as client:
        conditions = list(dict.fromkeys(c for _, (_, c) in points))
        timed = client.gather([client.submit(_tables_cpu, c, pure=False) for c in conditions])
        tables = dict(zip(conditions, (t for t, _ in timed)))
        for stage, (method, condition) in points:
            r = client.submit(run_point, method, condition, s.stop_time, tables[condition], pure=False).result()
            out.append({"stage": stage, "label": r["label"], "condition": r["condition"],
                        "cpu": r["cpu"], "wall": r["wall"]})
    return out, {c.name: cpu for c, (_, cpu) in zip(conditions, timed)}


def estimate(runs: list[dict], n_one: int, n_two: int, cores: int = 2, tables: dict | None = None,
             n_conditions: int = 0) -> dict:
    """Mean CPU per run of each stage [s] and the sweeps' CPU total and wall on `cores` idle cores [s].

    `tables` (CPU [s] of some conditions' static tables) adds `n_conditions` times their mean.
    """
    mean = {st: float(np.mean([r["cpu"] for r in runs if r["stage"] == st])) for st in ("one", "two")}
    table = float(np.mean(list(tables.values()))) if tables else 0.0
    total = n_one * mean["one"] + n_two * mean["two"] + n_conditions * table
    return {"cpu_per_run_one": mean["one"], "cpu_per_run_two": mean["two"], "runs_one": n_one, "runs_two": n_two,
            "cpu_per_condition_tables": table, "conditions": n_conditions,
            "sweep_cpu": total, "cores": cores, "sweep_wall_idle": total / cores}


def record(run_dir, path, n_one: int = 30, n_two: int = 10, study: str = "default") -> dict:
    """Time a sample of the study run in `run_dir` and write runs + estimate as JSON to `path`."""
    import os

    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    s = design.study(study)
    load_before = os.getloadavg()[0]
    runs, tables = sample(summary, n_one, n_two, study)
    out = {"command": f"python -m drc_fmu.study.timing {run_dir} {path} {n_one} {n_two}",
           "load_average_1min": [load_before, os.getloadavg()[0]],
           **estimate(runs, len(design.stage_one(s)), len(design.stage_two(s, summary["selected"])),
                      tables=tables, n_conditions=len(s.conditions)),
           "tables_cpu": tables, "runs": runs}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return out


if __name__ == "__main__":
    import sys

    if len(sys.argv) not in (3, 5):
        raise SystemExit("usage: python -m drc_fmu.study.timing RUN_DIR OUT.json [N_ONE N_TWO]")
    record(sys.argv[1], sys.argv[2], *(int(x) for x in sys.argv[3:]))
