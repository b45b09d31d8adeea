"""What the study runs: the methods x conditions of the default study (and of a tiny one for CI).

Open-loop families are swept over the planned duration T (`T_GRID`): that is how they trade
time for vibration. DRC families are swept over their gains (`DRC_GRID`; on the smooth laws
`SMOOTH_DRC_GRID`; on a ZV/ZVD-shaped plan, the DRC in planner-input mode, `SHAPED_DRC_GRID`),
plus the paper's presets, the tuned preset and the tuned DRC on stretched moves. Conditions whose only change
is in the gauges (bias, noise) leave the open-loop runs identical to the nominal ones, so
those are not re-run: :func:`resolve` maps them to the nominal records.
"""

from __future__ import annotations

import itertools

import numpy as np

from .conditions import CONDITIONS, MODEL_ERROR
from .methods import FEEDBACK, OPEN_LOOP, SHAPED_DRC, paper_move

T_GRID = tuple(float(x) for x in np.round(np.arange(0.48, 1.2401, 0.04), 2))
"""Planned durations of the open-loop sweeps [s] (the paper's 0.6 s included)."""
DRC_GRID = {"gain_scale": (0.24, 0.48, 0.72, 0.96, 1.2, 1.5), "psi": (1e-4, 1e-3, 4.5e-3)}
SMOOTH_DRC_GRID = {"gain_scale": (0.48, 0.96, 1.2, 1.5), "psi": (1e-3, 4.5e-3)}
SHAPED_DRC_GRID = {"gain_scale": (0.24, 0.48, 0.96), "psi": (1e-4, 1e-3)}
GOAL_SEARCH_GRID = {"gain_scale": (0.24, 0.36, 0.48, 0.72), "psi": (4.5e-3, 1e-2, 2e-2), "I_cut": (0.15, 1.0)}
"""A finer look, under the goal's conditions only, where the first sweep found the DRC closest to the
goal (low gain, large psi, on every law)."""
SHORTLIST = ({"family": "drc-poly345", "gain_scale": 0.72, "psi": 4.5e-3, "I_cut": 1.0},
             {"family": "drc-cycloidal", "gain_scale": 0.36, "psi": 4.5e-3, "I_cut": 0.15})
"""The goal search's best configurations (peak; residual), also run under every other condition."""
PRESETS = ("a", "b", "c", "tuned")
TUNED_STRETCH = (0.7, 0.8, 0.9)
SENSOR_ONLY = ("gauge_bias_noise",)
"""Conditions that change only what the DRC measures (open-loop runs = nominal runs)."""


def default_methods() -> list[dict]:
    T0 = paper_move().t_motion
    out = [{"family": f, "t_motion": t} for f in OPEN_LOOP for t in T_GRID]
    out += [{"family": "drc", "t_motion": T0, "gain_scale": g, "psi": p, "I_cut": 0.15, "gauge_ratio": 1.0}
            for g, p in itertools.product(*DRC_GRID.values())]
    out += [{"family": f, "t_motion": T0, "gain_scale": g, "psi": p, "I_cut": 0.15, "gauge_ratio": 1.0}
            for f in ("drc-poly345", "drc-cycloidal") for g, p in itertools.product(*SMOOTH_DRC_GRID.values())]
    out += [{"family": f, "t_motion": T0, "gain_scale": g, "psi": p, "I_cut": 0.15, "gauge_ratio": 1.0}
            for f in SHAPED_DRC for g, p in itertools.product(*SHAPED_DRC_GRID.values())]
    out += [{"family": "drc", "t_motion": T0, "preset": name} for name in PRESETS]
    out += [{"family": m["family"], "t_motion": T0, "gain_scale": m["gain_scale"], "psi": m["psi"],
             "I_cut": m["I_cut"], "gauge_ratio": 1.0} for m in SHORTLIST]
    out += [{"family": "drc", "t_motion": t, "preset": "tuned"} for t in TUNED_STRETCH]
    return out


def goal_search_methods() -> list[dict]:
    """The `GOAL_SEARCH_GRID` for the DRC on the three planned laws (not already in the default)."""
    T0 = paper_move().t_motion
    base = {json_key(m) for m in default_methods()}
    out = []
    for f in ("drc", "drc-poly345", "drc-cycloidal"):
        for g, p, i in itertools.product(*GOAL_SEARCH_GRID.values()):
            m = {"family": f, "t_motion": T0, "gain_scale": g, "psi": p, "I_cut": i, "gauge_ratio": 1.0}
            if json_key(m) not in base:
                out.append(m)
    return out


def json_key(method: dict) -> str:
    import json

    return json.dumps(method, sort_keys=True)


def tiny_methods() -> list[dict]:
    """A handful of runs (CI): two trapezoids, a ZV, DRC b."""
    T0 = paper_move().t_motion
    return [{"family": "trapezoid", "t_motion": T0}, {"family": "trapezoid", "t_motion": 0.8},
            {"family": "zv", "t_motion": T0}, {"family": "drc", "t_motion": T0, "preset": "b"}]


STUDIES = {
    "default": (default_methods, tuple(CONDITIONS)),
    "tiny": (tiny_methods, ("nominal", "EI_-20")),
}


def points(study: str = "default", conditions=None) -> list[tuple[dict, str]]:
    """The (method, condition) points to run (sensor-only conditions: feedback methods only)."""
    if study not in STUDIES:
        raise ValueError(f"study = {study!r} must be one of {', '.join(STUDIES)}")
    make, default_conditions = STUDIES[study]
    conds = tuple(conditions) if conditions else default_conditions
    bad = [c for c in conds if c not in CONDITIONS]
    if bad:
        raise ValueError(f"condition(s) {', '.join(bad)} unknown; known: {', '.join(CONDITIONS)}")
    out = []
    for c in conds:
        for m in make():
            if c in SENSOR_ONLY and m["family"] not in FEEDBACK:
                continue
            out.append((m, c))
        if study == "default" and c in ("nominal", *MODEL_ERROR):
            out += [(m, c) for m in goal_search_methods()]
    return out


def resolve(records: list[dict], conditions) -> list[dict]:
    """Records plus, for each sensor-only condition, copies of the nominal open-loop records."""
    out = list(records)
    nominal = [r for r in records if r["condition"] == "nominal" and r["family"] not in FEEDBACK]
    for c in conditions:
        if c in SENSOR_ONLY:
            out += [{**r, "condition": c} for r in nominal]
    return out
