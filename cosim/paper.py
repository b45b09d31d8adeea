"""The paper job: section 4 of Caracciolo, Richiedei, Trevisani (2018) end to end.

``drc-cosim paper -o out/paper`` builds missing or stale FMUs, runs the four scenarios of
``cosim/scenarios/paper.toml`` (inner loop alone, DRC "a", "b", "c") in parallel
processes (spawned fresh, which also keeps the pythonfmu interpreters apart), and writes
into one folder: a CSV and status JSON per run, Figs. 4-7 as PNG, ``summary.csv`` and
``summary.md`` with the metrics of :mod:`cosim.metrics`, and ``eigenvalues.md`` (Table 2).

This is the one module of ``cosim`` that knows the four-bar: it reads the static strain
curve from ``drc_fmu.mechanics.fourbar`` and the controller presets from ``drc_fmu.control.design``.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import threading
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from .report import write_summary
from .scenario import load_raw

PAPER_FILE = Path(__file__).resolve().parent / "scenarios" / "paper.toml"
GAUGE_INDEX = {"crank": 0, "follower": 1, "coupler": 2}  # order of FourBar.strains


def drc_start_values(name: str) -> dict:
    """FMU start values of DRC controller `name` ("a", "b", "c") from ``drc_fmu.control.design``.

    The preset provider the paper scenarios name (``presets = "cosim.paper:drc_start_values"``).
    """
    from drc_fmu.control.design import fmu_start_values, parameter_set

    return fmu_start_values(parameter_set(name))


def static_strain_tables(q_grid=None, params=None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Static gravity strain eps_static(q) of each gauge on a crank-angle grid [rad].

    From the plant model: ``u_s = FourBar.static_equilibrium(q)``, ``eps = strains(q, u_s)``.
    Default grid: -0.1 .. 0.8 rad in 0.01 rad steps (the paper moves over 0 .. 0.7 rad);
    the curve is smooth, so linear interpolation errs by well under a microstrain.
    """
    from drc_fmu.mechanics.fourbar import FourBar

    q_grid = np.arange(-0.1, 0.8 + 1e-9, 0.01) if q_grid is None else np.asarray(q_grid, dtype=float)
    model = FourBar(params=params)
    eps = np.array([model.strains(q, model.static_equilibrium(q)[0]) for q in q_grid])
    return {name: (q_grid, eps[:, i]) for name, i in GAUGE_INDEX.items()}


def plant_parameters(scenario: Path | str, component: str = "plant"):
    """`FourBarParams` of a scenario's plant: its start values over the defaults.

    The static strain that the metrics subtract depends on the geometry, masses and gauge
    positions, so it must come from the plant the run actually used.
    """
    from dataclasses import fields, replace

    from drc_fmu.mechanics.fourbar import FourBarParams

    start = dict(load_raw(scenario)["components"][component].get("start", {}))
    defaults = FourBarParams()
    names = {f.name for f in fields(FourBarParams)} - {"elements"}
    values = {k: float(v) for k, v in start.items() if k in names}
    elements = tuple(int(start.get(f"elements_{link}", n)) for link, n in
                     zip(("crank", "coupler", "follower"), defaults.elements))
    return replace(defaults, elements=elements, **values)


def load_paper(path: Path | str = PAPER_FILE) -> dict:
    """The paper job file: runs (name, scenario path, label), signals and metric settings."""
    path = Path(path).resolve()
    with open(path, "rb") as f:
        job = tomllib.load(f)
    for run in job["runs"]:
        run["scenario"] = str(path.parent / run["scenario"])
    return job


# -- running (worker processes) ----------------------------------------------------------------

_QUEUE = None


def _init_worker(queue) -> None:
    global _QUEUE
    _QUEUE = queue


def _run_one(name: str, scenario: str, out: str, fmu_dir, stop_time) -> dict:
    """Run one scenario in this (fresh) process; progress goes to the parent's queue."""
    from .cli import run_table

    table = load_raw(scenario)
    if stop_time is not None:
        table["stop_time"] = float(stop_time)
    table["name"] = name

    def progress(k, n):
        if _QUEUE is not None:
            _QUEUE.put((name, k, n))

    t0 = time.perf_counter()
    result = run_table(table, Path(out), fmu_dir, progress, timing=True, quiet=True)
    return {"name": name, "completed": result.completed, "steps": result.steps, "t_end": result.t_end,
            "csv": str(result.output), "failure": None if result.failure is None else str(result.failure),
            "wall": time.perf_counter() - t0, "timing": result.timing}


def _progress_display(queue, names, stop: threading.Event) -> None:
    """One status line on stderr: redrawn in place on a terminal, a new line every 2 s otherwise."""
    state = {n: "queued" for n in names}
    last = 0.0
    tty = sys.stderr.isatty()
    period, end = (0.2, "") if tty else (2.0, "\n")
    while not stop.is_set() or not queue.empty():
        try:
            name, k, n = queue.get(timeout=0.1)
            state[name] = f"{100.0 * k / max(n, 1):3.0f}%"
        except Exception:  # noqa: BLE001 - queue.Empty, or the queue closing at the end
            pass
        now = time.monotonic()
        if now - last > period:
            print(("\r" if tty else "") + "  ".join(f"{n}: {s}" for n, s in state.items()), end=end,
                  file=sys.stderr, flush=True)
            last = now
    print(("\r" if tty else "") + "  ".join(f"{n}: {s}" for n, s in state.items()), file=sys.stderr)


def preflight(job: dict, out: Path, fmu_dir=None) -> None:
    """Resolve every run here (files, components, variables) so a bad name fails before any process starts."""
    from .master import Master
    from .scenario import experiment_from_table

    for run in job["runs"]:
        Master(experiment_from_table(load_raw(run["scenario"]), out, fmu_dir), log_sink=None)


def run_all(job: dict, out: Path, jobs: int = 2, fmu_dir=None, stop_time=None) -> list[dict]:
    """Run every run of `job` into `out` with `jobs` processes; return their summaries."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    stop = threading.Event()
    names = [r["name"] for r in job["runs"]]
    display = threading.Thread(target=_progress_display, args=(queue, names, stop), daemon=True)
    display.start()
    try:
        with ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx, initializer=_init_worker,
                                 initargs=(queue,), max_tasks_per_child=1) as pool:
            futures = [pool.submit(_run_one, r["name"], r["scenario"], str(out),
                                   None if fmu_dir is None else str(fmu_dir), stop_time) for r in job["runs"]]
            results = [f.result() for f in futures]
    finally:
        stop.set()
        display.join(timeout=2)
    return results


def run_metrics_of(res, job: dict, tables: dict) -> dict:
    """The metrics of one results table with the paper job's signals and settings."""
    from .metrics import run_metrics

    sig, cfg = job["signals"], job["metrics"]
    gauges = {g: (res[col], *tables[g]) for g, col in sig["gauges"].items()}
    return run_metrics(res[sig.get("time", "time")], res[sig["q"]], res[sig["q_ref"]], res[sig["tau"]], gauges,
                       q_start=cfg["q_start"], q_end=cfg["q_end"], t_start=cfg["t_start"],
                       torque=res[sig["torque"]] if "torque" in sig else None,
                       band=cfg.get("settle_band", 1e-3))


def run_paper(out: Path | str = "out/paper", jobs: int = 2, fmu_dir=None, stop_time=None, build: bool = True,
              job_file: Path | str = PAPER_FILE) -> int:
    """Build, run the four runs, write metrics, figures and eigenvalues; print the summary; return exit code."""
    from .plots import paper_figures
    from .results import read_csv

    t_begin = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if fmu_dir is None and build:
        from drc_fmu.fmi.build import build as build_fmus

        from .cli import buildable

        build_fmus(buildable(), quiet=False)
    t_built = time.perf_counter()
    job = load_paper(job_file)
    preflight(job, out, fmu_dir)
    results = run_all(job, out, jobs, fmu_dir, stop_time)
    t_ran = time.perf_counter()
    failed = [r for r in results if not r["completed"]]
    for r in failed:
        print(f"error: run {r['name']} {r['failure']}", file=sys.stderr)
    tables = {}
    rows, curves = [], []
    for run, r in zip(job["runs"], results):
        res = read_csv(r["csv"])
        if len(res) < 2:
            continue
        params = plant_parameters(run["scenario"])
        if params not in tables:
            tables[params] = static_strain_tables(params=params)
        rows.append({"name": run["name"], "label": run["label"], **run_metrics_of(res, job, tables[params])})
        curves.append((run["label"], res))
    figures = paper_figures(curves, job["signals"], out) if curves else []
    table = write_summary(rows, out) if rows else ""
    try:
        from .eigen import eigen_report

        (out / "eigenvalues.md").write_text(eigen_report() + "\n", encoding="utf-8")
        eigen_note = f"eigenvalues: {out / 'eigenvalues.md'}"
    except Exception as e:  # noqa: BLE001 - the report is an add-on; the runs stand without it
        eigen_note = f"eigenvalue report skipped: {type(e).__name__}: {e}"
    t_end = time.perf_counter()
    print(f"\n{job.get('title', 'paper')}\n\n{table}")
    for r in results:
        print(f"  {r['name']}: {r['steps']} steps, {r['wall']:.2f} s wall"
              + ("" if r["completed"] else f"  FAILED: {r['failure']}"))
    print(f"figures: {', '.join(p.name for p in figures)}; {eigen_note}")
    print(f"time: build {t_built - t_begin:.2f} s, runs {t_ran - t_built:.2f} s ({jobs} processes), "
          f"metrics+plots {t_end - t_ran:.2f} s, total {t_end - t_begin:.2f} s -> {out}")
    return 1 if failed else 0
