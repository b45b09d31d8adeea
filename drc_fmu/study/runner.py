"""One point of the study: a method under a condition -> its metrics.

Every run: the condition's move (the paper's: 0 -> 0.7 rad from t = 0.5 s), 1 ms Jacobi coupling,
nonlinear plant, `STOP_TIME` s. Metrics, the same for every run (dynamic strain = gauge strain minus
the static strain of the condition's own plant at the measured angle):

- ``peak_<g>``: peak |dynamic strain| per gauge from the planned start on (a kick before the move
  is the same for every method and not what they are judged on);
- ``residual_rms_common_<g>``, ``residual_common_<g>`` (peak), ``decay_<g>`` [1/s], ``logdec_<g>``:
  RMS, peak, decay rate and log decrement (`drc_fmu.study.residual`) of the dynamic strain over the
  condition's residual window, one window for every method under a condition (names as in
  `drc_fmu.paper.metrics.comparison_metrics`): from the planned end (1.1 s) plus `ADDED_BUDGET`, the largest added
  time the study admits in a comparison, to `STOP_TIME`; for a pulse after that instant, from the
  pulse's end plus one first-mode period (`Condition.window_start`);
- ``added_time``: arrival of the crank in the `drc_cosim.metrics.DEFAULT_BAND` (1 mrad) band minus
  the planned end; ``arrived`` False when the run ends outside the band (a stall);
- ``peak_tau`` [s], ``peak_torque`` [N.m], and ``peak_dq`` [rad] (the reference correction's
  largest |dq|) when the reference block outputs ``dq``.

Besides the metrics a record holds ``wall`` and ``cpu`` [s]: the run's wall time and the CPU time of
the thread that ran it (what a run costs, apart from the time it waited for a core).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from functools import lru_cache

import numpy as np

from drc_fmu.control.parameters import PAPER_GAUGES as GAUGES

from .conditions import CONDITIONS, Condition, inputs, transforms
from .loop import plant_block, run_loop
from .methods import first_mode_period, label, paper_move, planned_end, reference_block
from .residual import residual_metrics

ADDED_BUDGET = 0.6
"""Largest added time [s] compared; sets the residual window start."""
STOP_TIME = 3.0
"""End of every run [s]: 1.3 s of residual window after the budget."""
GAUGES = tuple(GAUGES)
"""The gauges the study measures: the paper controller's (their one home, `drc_fmu.control.parameters`)."""


def condition_of(condition: str | Condition) -> Condition:
    """A `Condition` from itself or its name in `CONDITIONS` (ValueError naming the known ones)."""
    if isinstance(condition, Condition):
        return condition
    if condition not in CONDITIONS:
        raise ValueError(f"condition = {condition!r} must be one of {', '.join(CONDITIONS)} "
                         "(or a Condition, e.g. from a study file)")
    return CONDITIONS[condition]


def window_start(condition: str | Condition | None = None) -> float:
    """Start of the residual window of `condition` [s] (default: the common one of the paper's move)."""
    cond = None if condition is None else condition_of(condition)
    move = paper_move() if cond is None else cond.move_law(paper_move())
    common = planned_end(move) + ADDED_BUDGET
    return common if cond is None else cond.window_start(common, first_mode_period())


def point_id(method: dict, condition: str | Condition) -> str:
    """Stable identifier of a (method, condition) point: what resumption matches on.

    It hashes the method and the condition's *definition* (every field), so a results file
    written before a condition was changed is not mistaken for the new condition's results.
    """
    text = json.dumps({"method": method, "condition": condition_of(condition).definition()}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


@lru_cache(maxsize=64)
def _static_tables(cond: Condition, q_lo: float, q_hi: float):
    from drc_fmu.paper.job import static_strain_tables

    grid = np.arange(q_lo - 0.1, q_hi + 0.1 + 1e-9, 0.01)
    return static_strain_tables(q_grid=grid, params=cond.four_bar_params())


def static_tables(condition: str | Condition) -> dict:
    """The static gravity strain of each gauge of `condition`'s plant over its move's angles (+-0.1 rad).

    ``{gauge: (q [rad], strain [1])}`` (`drc_fmu.paper.job.static_strain_tables`), what a run's dynamic
    strain subtracts; cached per process. About a second of static solves per condition: a sweep
    computes each condition's once and hands it to its runs (`drc_fmu.study.sweep`).
    """
    cond = condition_of(condition)
    move = cond.move_law(paper_move())
    return _static_tables(cond, min(move.q_start, move.q_end), max(move.q_start, move.q_end))


def run_point(method: dict, condition: str | Condition, stop_time: float = STOP_TIME, tables: dict | None = None) -> dict:
    """Simulate `method` under `condition` (a name of `CONDITIONS` or a Condition); return a flat record.

    `tables` are the condition's `static_tables` when the caller has them (default: computed here).
    A run that fails (the plant's Newton iterations diverge, a controller refusing its input) is a
    record with ``"error"`` set and no metrics, never an exception: a sweep goes on.
    """
    from drc_cosim.metrics import DEFAULT_BAND, arrival_time, dynamic_strain

    cond = condition_of(condition)
    record = {"id": point_id(method, cond), "condition": cond.name, "method": method,
              "family": method["family"], "label": label(method), "error": None}
    t0, c0 = time.perf_counter(), time.thread_time()
    try:
        move = cond.move_law(paper_move())
        reference, feedback, planner = reference_block(method, move=move)
        plant = plant_block(cond.four_bar_params(), cond.servo_gains())
        res = run_loop(reference, plant, feedback, stop_time, inputs=inputs(cond),
                       transforms=transforms(cond), planner=planner)
        t, q = res["time"], res["plant.q"]
        tables = static_tables(cond) if tables is None else tables
        arrival = arrival_time(t, q, move.q_end, DEFAULT_BAND)
        start = window_start(cond)
        period = first_mode_period()
        m = {"added_time": arrival - planned_end(move), "arrival": arrival, "arrived": math.isfinite(arrival),
             "window_start": start, "peak_tau": float(np.max(np.abs(res["DRC.tau"]))),
             "peak_torque": float(np.max(np.abs(res["plant.motor_torque"]))),
             "final_error": float(q[-1] - move.q_end)}
        if "DRC.dq" in res:
            m["peak_dq"] = float(np.max(np.abs(res["DRC.dq"])))
        moving = t >= move.t_start
        for g in GAUGES:
            dyn = dynamic_strain(res[f"plant.strain_{g}"], q, *tables[g])
            m[f"peak_{g}"] = float(np.max(np.abs(dyn[moving])))
            for k, v in residual_metrics(t, dyn, start, period).items():
                m[{"rms": f"residual_rms_common_{g}", "peak": f"residual_common_{g}"}.get(k, f"{k}_{g}")] = v
        if not all(math.isfinite(v) for k, v in m.items() if k.startswith(("peak_", "residual_"))):
            raise FloatingPointError("a metric is not finite: the run diverged")
        record.update({k: (v if isinstance(v, bool) else float(v)) for k, v in m.items()})
    except Exception as e:  # noqa: BLE001 - one diverging point must not stop a sweep; it is recorded
        record["error"] = f"{type(e).__name__}: {e}"
    record["wall"] = time.perf_counter() - t0
    record["cpu"] = time.thread_time() - c0
    return record


def finite(record: dict, key: str) -> bool:
    """True when the record has a finite value for `key`."""
    v = record.get(key)
    return isinstance(v, float) and math.isfinite(v)
