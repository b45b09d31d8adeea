"""The paper job: section 4 of Caracciolo, Richiedei, Trevisani (2018) end to end.

``drc-cosim paper -o out/paper`` builds missing or stale FMUs, runs the five scenarios of
``drc_fmu/paper/scenarios/paper.toml`` (inner loop alone, DRC "a", "b", "c", the tuned preset) in parallel
processes (spawned fresh, which also keeps the pythonfmu interpreters apart), and writes
into one folder: a CSV and status JSON per run, Figs. 4-7 as PNG, ``summary.csv`` and
``summary.md`` with the metrics of :mod:`drc_cosim.metrics`, ``static_strain.csv`` (the gravity
strain the metrics subtract) and ``eigenvalues.md`` (Table 2).

This is the one module of ``drc_cosim`` that knows the four-bar: it reads the static strain
curve from ``drc_fmu.mechanics.fourbar``. The maneuver the metrics measure (q_start, q_end,
t_start) is read from each run's resolved DRC start values (its preset, then the DRC FMU's
own defaults, which are ``drc_fmu.control.motion.PAPER_MOVE``), never written here.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from drc_cosim.progress import Reporter, reporter
from .report import write_summary
from drc_cosim.runner import run_table
from drc_cosim.scenario import load_raw, resolve_presets

from . import SCENARIO_DIR

PAPER_FILE = SCENARIO_DIR / "paper.toml"
GAUGE_INDEX = {"crank": 0, "follower": 1, "coupler": 2}  # order of FourBar.strains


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


def write_static_strain(tables: dict, path: Path) -> Path:
    """Write the static gravity strain of each gauge against the crank angle: ``q [rad]`` (3 decimals), strains [1].

    The curve the metrics subtract from the gauge strains ("dynamic strain"), so a reader can
    check what the steady strain after a move is.
    """
    names = list(tables)
    q = tables[names[0]][0]
    lines = ["q," + ",".join(f"static_{n}" for n in names)]
    lines += [f"{qk:.3f}," + ",".join(repr(float(tables[n][1][k])) for n in names) for k, qk in enumerate(q)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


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


MANEUVER_KEYS = ("q_start", "q_end", "t_start", "t_motion")


def maneuver(scenario: Path | str, component: str) -> dict[str, float]:
    """q_start, q_end [rad], t_start and t_motion [s] of the move the DRC component of `scenario` plans.

    From its resolved start values (preset, then explicit values), else the FMU's own
    start values (the DRC FMU's defaults are the paper's move).
    """
    from fmpy import read_model_description

    comp = load_raw(scenario)["components"][component]
    start = resolve_presets(component, comp)
    if any(k not in start for k in MANEUVER_KEYS):
        defaults = {v.name: v.start for v in read_model_description(comp["fmu"], validate=False).modelVariables}
        start = {**defaults, **start}
    return {k: float(start[k]) for k in MANEUVER_KEYS}


def load_paper(path: Path | str = PAPER_FILE) -> dict:
    """The paper job file: runs (name, scenario path, label, maneuver), signals and metric settings.

    Each run's ``maneuver`` comes from its scenario (:func:`maneuver`); ``job["maneuver"]`` is
    the one they share (the job compares runs of the same move; a run that differs is an error).
    """
    path = Path(path).resolve()
    with open(path, "rb") as f:
        job = tomllib.load(f)
    component = job["signals"]["q_ref"].partition(".")[0]  # the component planning the move
    if "gauges" not in job["signals"]:  # the DRC's gauges, read from the plant's strain_<gauge> outputs
        from drc_fmu.control.parameters import PAPER_GAUGES

        plant = job["signals"]["q"].partition(".")[0]
        job["signals"]["gauges"] = {g: f"{plant}.strain_{g}" for g in PAPER_GAUGES}
    for run in job["runs"]:
        run["scenario"] = str(path.parent / run["scenario"])
        run["maneuver"] = maneuver(run["scenario"], component)
    moves = {tuple(r["maneuver"].items()) for r in job["runs"]}
    if len(moves) != 1:
        raise ValueError(f"{path}: the runs plan different moves: " + "; ".join(
            f"{r['name']} {r['maneuver']}" for r in job["runs"]))
    job["maneuver"] = job["runs"][0]["maneuver"]
    return job


# -- running (worker processes) ----------------------------------------------------------------

_QUEUE = None
_STOP = None  # set by the parent on Ctrl-C: a worker that has not started its run yet does not start it


def _init_worker(queue, stop) -> None:
    global _QUEUE, _STOP
    _QUEUE, _STOP = queue, stop


def _run_one(name: str, scenario: str, out: str, fmu_dir, stop_time) -> dict:
    """Run one scenario in this (fresh) process; progress goes to the parent's queue."""
    if _STOP is not None and _STOP.is_set():
        return {"name": name, "completed": False, "steps": 0, "t_end": float("nan"), "csv": None,
                "failure": "not started (interrupted)", "wall": 0.0, "timing": None}
    table = load_raw(scenario)
    if stop_time is not None:
        table["stop_time"] = float(stop_time)
    table["name"] = name
    progress = reporter(_QUEUE, name) if _QUEUE is not None else None
    t0 = time.perf_counter()
    result = run_table(table, Path(out), fmu_dir, progress, timing=True, quiet=True)
    return {"name": name, "completed": result.completed, "steps": result.steps, "t_end": result.t_end,
            "csv": str(result.output), "failure": None if result.failure is None else str(result.failure),
            "wall": time.perf_counter() - t0, "timing": result.timing}


def preflight(job: dict, out: Path, fmu_dir=None) -> None:
    """Resolve every run here (files, components, variables) so a bad name fails before any process starts."""
    from drc_cosim.master import Master
    from drc_cosim.scenario import experiment_from_table

    for run in job["runs"]:
        Master(experiment_from_table(load_raw(run["scenario"]), out, fmu_dir), log_sink=None)


def run_all(job: dict, out: Path, jobs: int = 2, fmu_dir=None, stop_time=None, quiet: bool = False) -> list[dict]:
    """Run every run of `job` into `out` with `jobs` processes; return their summaries."""
    ctx = mp.get_context("spawn")
    queue, stop = ctx.Queue(), ctx.Event()
    progress = Reporter(quiet=quiet).progress([r["name"] for r in job["runs"]])
    progress.listen(queue)
    pool = ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx, initializer=_init_worker,
                               initargs=(queue, stop), max_tasks_per_child=1)
    try:
        futures = [pool.submit(_run_one, r["name"], r["scenario"], str(out),
                               None if fmu_dir is None else str(fmu_dir), stop_time) for r in job["runs"]]
        try:
            results = [f.result() for f in futures]
        except KeyboardInterrupt:
            stop.set()
            raise
        for r in results:
            if not r["completed"]:
                progress.fail(r["name"])
    finally:
        # after Ctrl-C (which reached the running workers too, one process group: they stop at their
        # next communication point and keep their rows) the runs not started yet are not started
        pool.shutdown(wait=True, cancel_futures=True)
        progress.close()
    return results


def run_signals(res, job: dict, tables: dict) -> dict:
    """One run's signals as :func:`drc_fmu.paper.metrics.comparison_metrics` takes them (the job's column names)."""
    sig = job["signals"]
    return {"t": res[sig.get("time", "time")], "q": res[sig["q"]], "q_ref": res[sig["q_ref"]],
            "tau": res[sig["tau"]], "torque": res[sig["torque"]] if "torque" in sig else None,
            "gauges": {g: (res[col], *tables[g]) for g, col in sig["gauges"].items()}}


def run_metrics_of(res, job: dict, tables: dict, move: dict | None = None) -> dict:
    """Per-run metrics of one results table (:func:`drc_fmu.paper.metrics.run_metrics`; residual from its own arrival)."""
    from .metrics import run_metrics

    move = job["maneuver"] if move is None else move
    sig = run_signals(res, job, tables)
    return run_metrics(sig["t"], sig["q"], sig["q_ref"], sig["tau"], sig["gauges"], q_start=move["q_start"],
                       q_end=move["q_end"], t_start=move["t_start"], torque=sig["torque"],
                       band=job.get("metrics", {}).get("settle_band", 1e-3))


def comparison_rows(measured: list[dict], job: dict) -> list[dict]:
    """Metrics of all runs of the job, the residual over ONE window for all of them.

    The window starts at the latest arrival in the settling band among the runs compared
    (`drc_cosim.metrics.common_window_start`): measured from each run's own arrival, a run that
    arrives late is measured after more of its vibration has decayed, which flatters the
    slower method (the inner loop's residual is 61 µε from its own arrival, 34 µε from DRC
    "a"'s). Added time = arrival minus the planned end, so a delay is paid for in the table.
    """
    from .metrics import comparison_metrics

    move = job["maneuver"]
    return comparison_metrics(measured, q_start=move["q_start"], q_end=move["q_end"], t_start=move["t_start"],
                              t_motion=move["t_motion"], band=job.get("metrics", {}).get("settle_band", 1e-3))


def run_paper(out: Path | str = "out/paper", jobs: int = 2, fmu_dir=None, stop_time=None, build: bool = True,
              job_file: Path | str = PAPER_FILE, quiet: bool = False) -> int:
    """Build, run the five runs, write metrics, figures and eigenvalues; print the summary; return exit code.

    Parameters
    ----------
    out : path
        Folder for every file the job writes.
    jobs : int
        Runs in parallel processes.
    fmu_dir : path, optional
        The FMU folder (default: ``drc_fmu.fmi.build.default_fmu_dir()``, i.e. ``$DRC_COSIM_FMU_DIR``
        or ``./fmus``); missing or stale FMUs are built there first unless `build` is False.
    stop_time : float, optional
        Overrides every run's stop time [s].
    quiet : bool
        No progress and no build lines; the summary is still printed.
    """
    from .plots import paper_figures
    from drc_cosim.results import read_csv

    t_begin = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if fmu_dir is None:
        from drc_fmu.fmi.build import default_fmu_dir

        fmu_dir = default_fmu_dir()
    fmu_dir = Path(fmu_dir)
    if build:
        from drc_fmu.fmi.build import build as build_fmus

        build_fmus(out=fmu_dir, quiet=quiet)
    t_built = time.perf_counter()
    job = load_paper(job_file)
    preflight(job, out, fmu_dir)
    results = run_all(job, out, jobs, fmu_dir, stop_time, quiet=quiet)
    t_ran = time.perf_counter()
    failed = [r for r in results if not r["completed"]]
    for r in failed:
        print(f"error: run {r['name']} {r['failure']}", file=sys.stderr)
    tables = {}
    metas, measured, curves, statics = [], [], [], []
    for run, r in zip(job["runs"], results):
        res = read_csv(r["csv"])
        if len(res) < 2:
            continue
        params = plant_parameters(run["scenario"])
        if params not in tables:
            tables[params] = static_strain_tables(params=params)
        metas.append({"name": run["name"], "label": run["label"]})
        measured.append(run_signals(res, job, tables[params]))
        curves.append((run["label"], res))
        statics.append(tables[params])
    rows = [{**meta, **m} for meta, m in zip(metas, comparison_rows(measured, job))] if measured else []
    if statics:
        write_static_strain(statics[0], out / "static_strain.csv")
    band = job.get("metrics", {}).get("settle_band", 1e-3)
    figures = paper_figures(curves, job["signals"], out, move=job["maneuver"], static=statics,
                            band=band) if curves else []
    table = write_summary(rows, out, title=job.get("title", "Metrics")) if rows else ""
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
