"""From run records to answers: time matching, Pareto fronts, the goal.

Time matching (docs/comparison.md). A DRC run d under condition c took added time
Delta = added_time(d, c). The time-matched alternative of open-loop family f is the member
of f (designed on the nominal model: a planned duration T, shapers on the nominal mode) that
*under the same condition c* takes the same added time: the metric of f is interpolated
linearly in added time between the two members of f (ordered by T) that bracket Delta.
Matching under c, not at nominal, means neither side is credited with time it did not spend.
A family that cannot be as fast as d (every member slower) is not a candidate for d.

The goal's number for a DRC configuration d and a metric m (peak or residual, per gauge):

    improvement(d, m) = 1 - mean_c m(d, c) / min_f mean_c m_f(Delta(d, c), c),

c over the +-20 % model-error conditions (`conditions.MODEL_ERROR`), f over the open-loop
families: the best single open-loop family an engineer could pick, averaged like the DRC.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from .conditions import MODEL_ERROR
from .methods import FEEDBACK, OPEN_LOOP
from .runner import ADDED_BUDGET, finite

METRICS = ("peak_crank", "peak_follower", "residual_common_crank", "residual_common_follower")
"""The four numbers the study compares (dynamic strain [1])."""
SHORT = {"peak_crank": "peak crank", "peak_follower": "peak follower",
         "residual_common_crank": "residual crank", "residual_common_follower": "residual follower"}


def usable(r) -> bool:
    """A record that ran and arrived within the budget (so its residual window is at rest)."""
    return not r.get("error") and finite(r, "added_time") and r["added_time"] <= ADDED_BUDGET


def by_condition(records) -> dict:
    out = defaultdict(list)
    for r in records:
        out[r["condition"]].append(r)
    return out


def family_curve(records, family: str, condition: str):
    """(added time, {metric: values}) of an open-loop family's members under a condition, by T."""
    rs = sorted((r for r in records if r["family"] == family and r["condition"] == condition and usable(r)),
                key=lambda r: r["method"]["t_motion"])
    return np.array([r["added_time"] for r in rs]), {m: np.array([r[m] for r in rs]) for m in METRICS}


def matched(records_c, family: str, condition: str, added: float) -> dict | None:
    """Metrics of open-loop `family` interpolated at `added` time [s] under `condition`; None if out of reach."""
    x, ys = family_curve(records_c, family, condition)
    if x.size < 2 or added < x.min():
        return None
    # first member (in T order) at or beyond `added`, and the one before it
    beyond = np.flatnonzero(x >= added)
    if beyond.size == 0:
        return None
    i = int(beyond[0])
    if i == 0:
        return {m: float(ys[m][0]) for m in METRICS} | {"T": None}
    x0, x1 = x[i - 1], x[i]
    w = 0.0 if x1 == x0 else (added - x0) / (x1 - x0)
    if not 0.0 <= w <= 1.0:   # non-monotone added time between the two members: take the later one
        w = 1.0
    return {m: float((1 - w) * ys[m][i - 1] + w * ys[m][i]) for m in METRICS}


def pareto(points) -> list[tuple[float, float]]:
    """Non-dominated (added time, metric) points, by added time (lower-left front)."""
    front, best = [], math.inf
    for x, y in sorted(points):
        if y < best:
            front.append((x, y))
            best = y
    return front


def goal_table(records, conditions=MODEL_ERROR) -> list[dict]:
    """Per DRC configuration: mean metrics over `conditions`, the best time-matched open-loop
    family per metric and the improvement (module docstring). Configurations that fail or exceed
    the budget in any of the conditions are left out."""
    by_method = defaultdict(dict)
    for r in records:
        if r["family"] in FEEDBACK and r["condition"] in conditions:
            by_method[r["label"]][r["condition"]] = r
    rows = []
    for lab, per_c in sorted(by_method.items()):
        if set(per_c) != set(conditions) or not all(usable(r) for r in per_c.values()):
            continue
        row = {"method": lab, "family": next(iter(per_c.values()))["family"],
               "added_time": float(np.mean([per_c[c]["added_time"] for c in conditions])),
               "peak_tau": float(max(per_c[c]["peak_tau"] for c in conditions))}
        alternatives = {}
        for f in OPEN_LOOP:
            ms = [matched(records, f, c, per_c[c]["added_time"]) for c in conditions]
            if all(m is not None for m in ms):
                alternatives[f] = {k: float(np.mean([m[k] for m in ms])) for k in METRICS}
        for k in METRICS:
            drc = float(np.mean([per_c[c][k] for c in conditions]))
            row[k] = drc
            if alternatives:
                f, alt = min(((f, a[k]) for f, a in alternatives.items()), key=lambda s: s[1])
                row[f"best_{k}"] = f
                row[f"alt_{k}"] = alt
                row[f"improvement_{k}"] = 1.0 - drc / alt if alt > 0 else float("nan")
            else:
                row[f"best_{k}"], row[f"alt_{k}"], row[f"improvement_{k}"] = "", float("nan"), float("nan")
        rows.append(row)
    return rows


PAIRS = {"peak": ("peak_crank", "peak_follower"),
         "residual": ("residual_common_crank", "residual_common_follower")}
"""The goal counts a metric as beaten only on BOTH gauges: a DRC that halves the follower's
0.1 µε residual while doubling the crank's 2 µε one has not reduced the vibration."""


def both_gauges(row, kind: str) -> float:
    """The smaller of the two gauges' improvements for `kind` ("peak" or "residual")."""
    return min(row[f"improvement_{k}"] for k in PAIRS[kind])


def best_configurations(rows) -> dict:
    """For "peak" and "residual": the goal-table row whose worse gauge improves the most."""
    out = {}
    for kind, keys in PAIRS.items():
        cands = [r for r in rows if all(finite(r, f"improvement_{k}") for k in keys)]
        if cands:
            out[kind] = max(cands, key=lambda r: both_gauges(r, kind))
    return out


def condition_table(records, methods_of_interest) -> list[dict]:
    """Rows (condition, method label, metrics) for the methods named in `methods_of_interest`."""
    rows = []
    for r in records:
        if r["label"] in methods_of_interest and not r.get("error"):
            rows.append({"condition": r["condition"], "method": r["label"], "added_time": r["added_time"],
                         "peak_tau": r["peak_tau"], **{k: r[k] for k in METRICS}})
    order = {m: i for i, m in enumerate(methods_of_interest)}
    return sorted(rows, key=lambda r: (r["condition"], order[r["method"]]))


def matched_at_conditions(records, method_label: str, conditions) -> list[dict]:
    """For one DRC configuration: per condition its metrics and every family's time-matched ones."""
    rows = []
    for c in conditions:
        d = next((r for r in records if r["label"] == method_label and r["condition"] == c), None)
        if d is None or not usable(d):
            continue
        row = {"condition": c, "method": method_label, "added_time": d["added_time"],
               **{k: d[k] for k in METRICS}}
        for f in OPEN_LOOP:
            m = matched(records, f, c, d["added_time"])
            for k in METRICS:
                row[f"{f}:{k}"] = m[k] if m else float("nan")
        rows.append(row)
    return rows
