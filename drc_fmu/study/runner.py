"""One point of the study: a method under a condition -> its metrics.

Every run: the paper's move (0 -> 0.7 rad from t = 0.5 s), 1 ms Jacobi coupling, nonlinear
plant, `STOP_TIME` s. Metrics (`drc_cosim.metrics.comparison_metrics`), the same for every run:

- peak |dynamic strain| per gauge from the planned start t_start on;
- residual: peak and RMS |dynamic strain| over ONE fixed window [`WINDOW_START`, `STOP_TIME`]
  for every run of the study: the planned end (1.1 s) plus `ADDED_BUDGET`, the largest added
  time the study admits in a comparison (a run that arrives later is not compared);
- added time: arrival of the crank in the 1 mrad band minus the planned end (1.1 s);
- peak tau [s] and peak motor torque [N.m].

Dynamic strain uses the static strain of the condition's own plant (payload and EI change it).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from functools import lru_cache

from .conditions import CONDITIONS, Condition
from .loop import plant_block, run_loop
from .methods import label, paper_move, planned_end, reference_block

ADDED_BUDGET = 0.6
"""Largest added time [s] compared; sets the residual window start."""
STOP_TIME = 3.0
"""End of every run [s]: 1.3 s of residual window after the budget."""
GAUGES = ("crank", "follower")


def window_start() -> float:
    """Start of the study's common residual window [s]: planned end + `ADDED_BUDGET`."""
    move = paper_move()
    return move.t_start + move.t_motion + ADDED_BUDGET


def point_id(method: dict, condition: str) -> str:
    """Stable identifier of a (method, condition) point: what resumption matches on.

    It hashes the method and the condition's *definition* (every field), so a results file
    written before a condition was changed is not mistaken for the new condition's results.
    """
    from dataclasses import asdict

    cond = asdict(CONDITIONS[condition]) if condition in CONDITIONS else condition
    text = json.dumps({"method": method, "condition": cond}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


@lru_cache(maxsize=None)
def _static_tables(condition_name: str):
    from drc_fmu.paper.job import static_strain_tables

    return static_strain_tables(params=CONDITIONS[condition_name].four_bar_params())


def run_point(method: dict, condition: str | Condition, stop_time: float = STOP_TIME) -> dict:
    """Simulate `method` under `condition` (a name of `CONDITIONS` or a Condition); return a flat record.

    A run that fails (the plant's Newton iterations diverge, a DRC stall) is a record with
    ``"error"`` set and NaN metrics, never an exception: a sweep goes on.
    """
    from drc_cosim.metrics import comparison_metrics

    cond = CONDITIONS[condition] if isinstance(condition, str) else condition
    record = {"id": point_id(method, cond.name), "condition": cond.name, "method": method,
              "family": method["family"], "label": label(method), "error": None}
    t0 = time.perf_counter()
    try:
        reference, feedback, planner = reference_block(method)
        plant = plant_block(cond.four_bar_params(), cond.servo_gains())
        res = run_loop(reference, plant, feedback, stop_time, disturbance=cond.disturbance(),
                       gauge_transform=cond.gauge_transform(), planner=planner)
        tables = _static_tables(cond.name) if isinstance(condition, str) else None
        if tables is None:
            from drc_fmu.paper.job import static_strain_tables

            tables = static_strain_tables(params=cond.four_bar_params())
        move = paper_move()
        run = {"t": res["time"], "q": res["plant.q"], "q_ref": res["DRC.q_ref"], "tau": res["DRC.tau"],
               "torque": res["plant.motor_torque"],
               "gauges": {g: (res[f"plant.strain_{g}"], *tables[g]) for g in GAUGES}}
        (m,) = comparison_metrics([run], q_start=move.q_start, q_end=move.q_end, t_start=move.t_start,
                                  t_motion=planned_end(method) - move.t_start, window_start=window_start())
        # peak from the planned start: a pre-move kick (condition initial_vibration) is the same for
        # every method and is not what the methods are judged on (elsewhere the rest before the
        # start is static equilibrium, dynamic strain 0, so this changes nothing)
        from drc_cosim.metrics import dynamic_strain

        moving = res["time"] >= move.t_start
        for g in GAUGES:
            dyn = dynamic_strain(res[f"plant.strain_{g}"], res["plant.q"], *tables[g])
            m[f"peak_{g}"] = float(abs(dyn[moving]).max())
        keep = ["added_time", "arrival", "peak_tau", "peak_torque", "final_error", "settling_time"]
        for g in GAUGES:
            keep += [f"peak_{g}", f"residual_common_{g}", f"residual_rms_common_{g}", f"rms_{g}"]
        record.update({k: float(m[k]) for k in keep})
    except Exception as e:  # noqa: BLE001 - one diverging point must not stop a sweep; it is recorded
        record["error"] = f"{type(e).__name__}: {e}"
    record["wall"] = time.perf_counter() - t0
    return record


def finite(record: dict, key: str) -> bool:
    """True when the record has a finite value for `key`."""
    v = record.get(key)
    return isinstance(v, float) and math.isfinite(v)
