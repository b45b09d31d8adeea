"""From run records to answers: time matching, held-out selection, the goal's figures, Pareto fronts.

Time matching (docs/comparison.md). A feedback run d under condition c took added time
Delta = added_time(d, c). The time-matched alternative of open-loop family f is the member of f
(designed on the nominal model, or robustly over the declared band: a planned duration T and its
shaper) that *under the same condition c* takes the same added time: the metric of f is
interpolated linearly in added time between the two members of f (ordered by T) that bracket
Delta. Matching under c credits neither side with time it did not spend. A family that cannot be
as fast as d (every member slower) is not a candidate for d.

Factor of a feedback configuration d on a metric m over a set of conditions C:

    factor(d, m, C) = min_f mean_c m_f(Delta(d, c), c) / mean_c m(d, c),

f over the open-loop families: the best single open-loop family an engineer could pick, averaged
like d (> 1: d is better). It is computed per metric (the best family for the crank's residual may
not be the best for the follower's), which favours the alternatives.

Held-out evaluation. Every feedback family's configurations are run on the selection conditions
(`conditions.SELECTION`) and ONE configuration per family is selected there
(:func:`select`); only the selected ones are run on the report conditions, and the goal's figures
(:func:`goal_figures`) come from the report conditions only.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from .methods import FEEDBACK, OPEN_LOOP
from .runner import ADDED_BUDGET, GAUGES, finite

RESIDUAL = tuple(f"residual_rms_common_{g}" for g in GAUGES)
PEAK = tuple(f"peak_{g}" for g in GAUGES)
METRICS = PEAK + RESIDUAL
"""The numbers the study compares (dynamic strain [1])."""
SHORT = {**{f"peak_{g}": f"peak {g}" for g in GAUGES}, **{f"residual_rms_common_{g}": f"residual RMS {g}" for g in GAUGES}}

PEAK_ALLOWANCE = 1.05
"""A selected configuration's peak dynamic strain may exceed its alternative's by at most 5 %."""
DQ_CAP = 5e-4
"""Largest |dq| [rad] the goal admits (0.5 mrad, half the 1 mrad arrival band)."""
TAU_CAP = 0.5
"""Largest delay tau [s] the goal admits."""


def usable(r) -> bool:
    """A record that ran and arrived within the budget (so its residual window is at rest)."""
    return not r.get("error") and finite(r, "added_time") and r["added_time"] <= ADDED_BUDGET


def index(records) -> dict:
    """{(label, condition): record}."""
    return {(r["label"], r["condition"]): r for r in records}


def family_curve(records, family: str, condition: str):
    """(added time, {metric: values}) of an open-loop family's members under a condition, by T."""
    rs = sorted((r for r in records if r["family"] == family and r["condition"] == condition and usable(r)),
                key=lambda r: r["method"]["t_motion"])
    return np.array([r["added_time"] for r in rs]), {m: np.array([r[m] for r in rs]) for m in METRICS}


class Curves:
    """Open-loop family curves, computed once per (family, condition)."""

    def __init__(self, records):
        self.records = [r for r in records if r["family"] in OPEN_LOOP]
        self._cache = {}
        self.families = tuple(sorted({r["family"] for r in self.records}, key=OPEN_LOOP.index))

    def curve(self, family, condition):
        key = (family, condition)
        if key not in self._cache:
            self._cache[key] = family_curve(self.records, family, condition)
        return self._cache[key]

    def matched(self, family: str, condition: str, added: float) -> dict | None:
        """Metrics of `family` interpolated at `added` time [s] under `condition`; None if out of reach."""
        x, ys = self.curve(family, condition)
        if x.size < 2 or added < x.min():
            return None
        beyond = np.flatnonzero(x >= added)
        if beyond.size == 0:
            return None
        i = int(beyond[0])
        if i == 0:
            return {m: float(ys[m][0]) for m in METRICS}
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


def compare_on(per_c: dict, conditions, curves: Curves) -> dict | None:
    """A configuration's means over `conditions` against the best time-matched family per metric.

    `per_c` maps condition -> record. None when a record is missing or unusable under a condition.
    Returns ``{m: mean, f"alt_{m}": best family's mean, f"best_{m}": its name, f"factor_{m}": alt / mean,
    "added_time": mean, "peak_tau": max, "peak_dq": max}``.
    """
    if not all(c in per_c and usable(per_c[c]) for c in conditions):
        return None
    rs = [per_c[c] for c in conditions]
    row = {"added_time": float(np.mean([r["added_time"] for r in rs])),
           "peak_tau": float(max(r["peak_tau"] for r in rs)),
           "peak_dq": float(max(r.get("peak_dq", 0.0) for r in rs))}
    alternatives = {}
    for f in curves.families:
        ms = [curves.matched(f, c, per_c[c]["added_time"]) for c in conditions]
        if all(m is not None for m in ms):
            alternatives[f] = {k: float(np.mean([m[k] for m in ms])) for k in METRICS}
    for k in METRICS:
        mine = float(np.mean([r[k] for r in rs]))
        row[k] = mine
        if alternatives:
            f, alt = min(((f, a[k]) for f, a in alternatives.items()), key=lambda s: s[1])
            row[f"best_{k}"], row[f"alt_{k}"] = f, alt
            row[f"factor_{k}"] = alt / mine if mine > 0 else math.inf
        else:
            row[f"best_{k}"], row[f"alt_{k}"], row[f"factor_{k}"] = "", float("nan"), float("nan")
    # the peak against the alternative that wins the residual (the one a reader compares with)
    f_res = row.get(f"best_{RESIDUAL[0]}")
    if f_res in alternatives:
        row["peak_ratio"] = max(row[p] / alternatives[f_res][p] for p in PEAK)
    else:
        row["peak_ratio"] = float("nan")
    return row


def worse_residual_factor(row) -> float:
    """The smaller of the gauges' residual factors (a method must win on both gauges)."""
    return min(row.get(f"factor_{k}", float("nan")) for k in RESIDUAL)


def feasible(row) -> bool:
    """Within the goal's limits: peak <= `PEAK_ALLOWANCE` x the alternative's, |dq| and tau capped."""
    return (math.isfinite(row.get("peak_ratio", float("nan"))) and row["peak_ratio"] <= PEAK_ALLOWANCE
            and row["peak_dq"] <= DQ_CAP and row["peak_tau"] <= TAU_CAP)


def by_configuration(records) -> dict:
    """{label: {condition: record}} of the feedback records."""
    out = defaultdict(dict)
    for r in records:
        if r["family"] in FEEDBACK:
            out[r["label"]][r["condition"]] = r
    return out


def select(records, selection, curves: Curves | None = None) -> dict:
    """Per feedback family, the configuration picked on the `selection` conditions only.

    The rule: among configurations usable under every selection condition, the feasible ones
    (:func:`feasible`) first, then the largest worse-gauge residual factor; ties broken by label.
    Returns ``{family: {"label", "method", "row", "feasible", "candidates"}}``.
    """
    curves = Curves(records) if curves is None else curves
    per_family = defaultdict(list)
    for lab, per_c in by_configuration(records).items():
        row = compare_on(per_c, selection, curves)
        if row is None:
            continue
        any_r = next(iter(per_c.values()))
        per_family[any_r["family"]].append((lab, any_r["method"], row))
    out = {}
    for fam, cands in per_family.items():
        lab, method, row = max(cands, key=lambda c: (feasible(c[2]), _finite_or(worse_residual_factor(c[2])),
                                                    c[0]))
        out[fam] = {"label": lab, "method": method, "row": row, "feasible": feasible(row),
                    "candidates": len(cands)}
    return out


def _finite_or(x, default=-math.inf):
    return x if isinstance(x, float) and math.isfinite(x) else default


GOAL = {"model": 3.0, "model_noisy": 2.0, "initial_vibration": 10.0, "disturbance": 2.0,
        "follower_allowance": 1.2, "noise_floor": 0.15e-6}
"""The goal's thresholds: residual factors on both gauges (model errors, with noise), crank factors
(initial vibration, after a pulse) with the follower no more than 20 % worse, the crank residual RMS
[1] on the nominal plant with 2 µε gauge noise."""


def goal_figures(records, label: str, groups: dict, curves: Curves | None = None) -> dict:
    """Every figure of the goal for one configuration, on the report conditions.

    `groups` names the condition sets: ``model``, ``model_noisy`` (tuples of conditions),
    ``initial_vibration``, ``disturbance``, ``noise_floor`` (one condition each) and ``all`` (every
    condition the configuration must run under without a stall, within the |dq| and tau caps).
    Returns ``{group: row or value, "checks": {name: (value, threshold, passed)}}``.
    """
    curves = Curves(records) if curves is None else curves
    per_c = by_configuration(records).get(label, {})
    out, checks, flat = {}, {}, {}

    def check(name, key, value, threshold, passed):
        checks[name] = (value, threshold, passed)
        flat[key] = value

    for key, short in (("model", "model"), ("model_noisy", "noisy")):
        conds = groups.get(key)
        row = compare_on(per_c, conds, curves) if conds else None
        out[key] = row
        if row is not None:
            for k, g in zip(RESIDUAL, GAUGES):
                check(f"{key}: {SHORT[k]} factor", f"{short}_residual_{g}", row[f"factor_{k}"], GOAL[key],
                      row[f"factor_{k}"] >= GOAL[key])
                flat[f"{short}_alternative_{g}"] = row[f"best_{k}"]
            flat[f"{short}_added_time"] = row["added_time"]
            if key == "model":
                check("model: peak / alternative's", "model_peak_ratio", row["peak_ratio"], PEAK_ALLOWANCE,
                      row["peak_ratio"] <= PEAK_ALLOWANCE)
    for key in ("initial_vibration", "disturbance"):
        c = groups.get(key)
        row = compare_on(per_c, (c,), curves) if c else None
        out[key] = row
        if row is not None:
            crank, follower = RESIDUAL[0], RESIDUAL[1]
            check(f"{key}: crank factor", f"{key}_crank", row[f"factor_{crank}"], GOAL[key],
                  row[f"factor_{crank}"] >= GOAL[key])
            check(f"{key}: follower factor", f"{key}_follower", row[f"factor_{follower}"],
                  1.0 / GOAL["follower_allowance"], row[f"factor_{follower}"] >= 1.0 / GOAL["follower_allowance"])
    c = groups.get("noise_floor")
    if c and c in per_c and usable(per_c[c]):
        v = per_c[c][RESIDUAL[0]]
        out["noise_floor"] = v
        check("noise floor: crank residual RMS [1]", "noise_floor_crank", v, GOAL["noise_floor"],
              v <= GOAL["noise_floor"])
    conds = groups.get("all", ())
    rs = [per_c.get(c) for c in conds]
    ran = [r for r in rs if r is not None]
    missing = len(rs) - len(ran)
    bad = [r["condition"] for r in ran if r.get("error") or not r.get("arrived", True)]
    dq = max((r.get("peak_dq", 0.0) for r in ran if not r.get("error")), default=float("nan"))
    tau = max((r["peak_tau"] for r in ran if not r.get("error")), default=float("nan"))
    check("every condition: runs that failed or stalled", "failed", len(bad) + missing, 0, not bad and not missing)
    check("every condition: largest dq magnitude [rad]", "peak_dq", dq, DQ_CAP, dq <= DQ_CAP)
    check("every condition: peak tau [s]", "peak_tau", tau, TAU_CAP, tau <= TAU_CAP)
    out["failed"] = bad
    out["checks"] = checks
    out["figures"] = flat
    return out


def condition_rows(records, labels, conditions, curves: Curves | None = None) -> list[dict]:
    """Per configuration and condition: its metrics and the best time-matched family's (with factors)."""
    curves = Curves(records) if curves is None else curves
    configs = by_configuration(records)
    rows = []
    for lab in labels:
        for c in conditions:
            r = configs.get(lab, {}).get(c)
            if r is None:
                continue
            row = {"condition": c, "method": lab, "error": r.get("error") or ("" if usable(r) else "late")}
            cmp = compare_on({c: r}, (c,), curves) if usable(r) else None
            if cmp:
                row.update(cmp)
                for g in GAUGES:
                    row[f"decay_{g}"] = r.get(f"decay_{g}", float("nan"))
            rows.append(row)
    return rows


def reference_rows(records, labels) -> list[dict]:
    """Rows (condition, method label, metrics) for the methods named in `labels`, in that order."""
    keep = [r for r in records if r["label"] in labels and not r.get("error")]
    order = {m: i for i, m in enumerate(labels)}
    rows = [{"condition": r["condition"], "method": r["label"], "added_time": r["added_time"],
             "peak_tau": r["peak_tau"], **{k: r[k] for k in METRICS},
             **{f"decay_{g}": r.get(f"decay_{g}", float("nan")) for g in GAUGES}} for r in keep]
    return sorted(rows, key=lambda r: (r["condition"], order[r["method"]]))
