"""Which open-loop family a feedback configuration is compared with, and what each family costs it.

A study's factor is ``min_f mean_c m_f / mean_c m`` (`drc_fmu.study.analysis`): ONE family, the best
on the mean over a goal group's conditions. When two studies of the same configuration give
different factors, the question is which family set the minimum in each and what adding one family
to a smaller set does. This module answers both from a study's ``runs.jsonl``:

- :func:`ranking`: per goal group and gauge, every open-loop family's time-matched mean and the
  factor it would give, best first;
- :func:`per_condition`: per condition of a group, the best family there and its value;
- :func:`family_effect`: the goal's factors with only `base` families as alternatives, then with
  each other family added alone (the step from one study's family set to a larger one's).

``python -m drc_fmu.study.alternatives RUN_DIR STUDY OUT.json [BASE_STUDY]`` writes them as a record
for the docs (OUT.json and its tables as OUT.md) (BASE_STUDY names the smaller study whose open-loop families are the base, e.g.
``compact``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import analysis, design
from .methods import OPEN_LOOP
from .methods import label as method_label
from .sweep import read_records

GROUPS = ("model", "model_noisy", "initial_vibration", "disturbance")
"""The goal groups whose figures are factors against an open-loop family."""


def _members(v) -> tuple:
    return (v,) if isinstance(v, str) else tuple(v)


def ranking(records, label: str, conditions, curves: analysis.Curves | None = None) -> dict:
    """Per residual metric: ``[(family, time-matched mean [1], factor)]``, best family first.

    Only families that reach the configuration's added time under every condition appear (the
    others are not candidates, as in the factor)."""
    curves = analysis.Curves(records) if curves is None else curves
    per_c = analysis.by_configuration(records)[label]
    out = {}
    for k in analysis.RESIDUAL:
        mine = float(np.mean([per_c[c][k] for c in conditions]))
        rows = []
        for f in curves.families:
            ms = [curves.matched(f, c, per_c[c]["added_time"]) for c in conditions]
            if all(m is not None for m in ms):
                alt = float(np.mean([m[k] for m in ms]))
                rows.append((f, alt, alt / mine if mine > 0 else float("inf")))
        out[k] = {"method": mine, "families": sorted(rows, key=lambda r: r[1])}
    return out


def per_condition(records, label: str, conditions, curves: analysis.Curves | None = None,
                  families=(), base=()) -> dict:
    """Per condition and gauge (``"crank"``, ``"follower"``): the configuration's residual RMS, the best
    family there (``best``, ``best_value``), the best of the families in `base` (``base_best``,
    ``base_value``: what a study with only those would compare with) and each family in `families`;
    plus the configuration's ``added_time`` [s]."""
    curves = analysis.Curves(records) if curves is None else curves
    per_c = analysis.by_configuration(records)[label]
    out = {}
    for c in conditions:
        r = per_c[c]
        row = {"added_time": r["added_time"]}
        for g, k in zip(analysis.GAUGES, analysis.RESIDUAL):
            alts = {f: curves.matched(f, c, r["added_time"]) for f in curves.families}
            alts = {f: m[k] for f, m in alts.items() if m is not None}
            best = min(alts, key=alts.get) if alts else None
            in_base = [f for f in alts if f in set(base)]
            base_best = min(in_base, key=alts.get) if in_base else None
            row[g] = {"method": r[k], "best": best, "best_value": alts.get(best, float("nan")),
                      "base_best": base_best, "base_value": alts.get(base_best, float("nan")),
                      **{f: alts.get(f, float("nan")) for f in families}}
        out[c] = row
    return out


FACTORS = tuple(f"{g}_{gauge}" for g in ("model_residual", "noisy_residual", "initial_vibration", "disturbance")
                for gauge in analysis.GAUGES)
"""The goal's factors against an open-loop family, by their keys in `analysis.goal_figures`' figures
(the keys summary.json's ``figures`` uses)."""


def factors(records, label: str, groups: dict) -> dict:
    """The goal's factors of `label` (`FACTORS` keys present for `groups`), `analysis.goal_figures`'s."""
    figs = analysis.goal_figures(records, label, groups)["figures"]
    return {k: figs[k] for k in FACTORS if k in figs}


def family_effect(records, label: str, groups: dict, base) -> dict:
    """The goal's factors with the open-loop families in `base` only (key ``"base"``), then with each
    other open-loop family of `records` added alone (key ``"+<family>"``)."""
    base = set(base)
    present = [f for f in OPEN_LOOP if any(r["family"] == f for r in records)]

    def only(fams):
        return [r for r in records if r["family"] not in OPEN_LOOP or r["family"] in fams]

    out = {"base": factors(only(base), label, groups), "all": factors(records, label, groups)}
    for f in present:
        if f not in base:
            out[f"+{f}"] = factors(only(base | {f}), label, groups)
    return out


def explain(run_dir, study: str = "default", base_study: str | None = "compact", label: str | None = None) -> dict:
    """Everything above for the headline configuration (or `label`) of the study run in `run_dir`."""
    run_dir = Path(run_dir)
    s = design.study(study)
    # one record per run, labelled from its method, as `drc_fmu.study.compare.run_study` reads them
    unique = {r["id"]: {**r, "label": method_label(r["method"])} for r in read_records(run_dir / "runs.jsonl")}
    records = design.resolve(list(unique.values()), s)
    if label is None:
        summary = json.loads((run_dir / "summary.json").read_text())
        label = summary["selected"][summary["headline"]]["label"]
    curves = analysis.Curves(records)
    out = {"configuration": label, "study": study, "groups": {}}
    base = design.study(base_study).open_loop if base_study else ()
    for g in GROUPS:
        conds = _members(s.groups[g])
        rank = ranking(records, label, conds, curves)
        winners = {rank[k]["families"][0][0] for k in analysis.RESIDUAL if rank[k]["families"]}
        out["groups"][g] = {
            "conditions": list(conds),
            "ranking": {k.rsplit("_", 1)[1]: {"method": v["method"],
                                               "families": [{"family": f, "value": a, "factor": x}
                                                            for f, a, x in v["families"]]}
                        for k, v in rank.items()},
            "per_condition": per_condition(records, label, conds, curves, sorted(winners | set(base)), base)}
    if base_study:
        out["base_study"] = base_study
        out["base_families"] = list(base)
        out["family_effect"] = family_effect(records, label, s.groups, base)
    return out


def _g(x, scale=1.0):
    return "n/a" if not isinstance(x, (int, float)) or not np.isfinite(x) else f"{x * scale:.3g}"


def markdown(result: dict) -> str:
    """Two tables of an :func:`explain` result: the factors as families are added (when it has a
    base study), and per condition the configuration against the best family there."""
    lines = []
    if "family_effect" in result:
        lines += [f"## Goal factors of {result['configuration']} with the {result['base_study']} study's open-loop "
                  f"families ({', '.join(result['base_families'])}), then with one more family each", "",
                  "| alternatives | " + " | ".join(FACTORS) + " |", "|---" * (len(FACTORS) + 1) + "|"]
        for name, row in result["family_effect"].items():
            label = {"base": f"{result['base_study']}'s families", "all": "all (the study's figures)"}.get(name, name)
            lines.append(f"| {label} | " + " | ".join(_g(row.get(k)) for k in FACTORS) + " |")
        lines.append("")
    lines += [f"## {result['configuration']} against the best time-matched family under each condition "
              "(residual RMS [µε]; base: the smaller study's families)", "",
              "| condition | group | added [s] | crank | best family | its value | best base family | its value "
              "| follower | best family | its value | best base family | its value |",
              "|---" * 13 + "|"]
    for g, v in result["groups"].items():
        for c, row in v["per_condition"].items():
            cr, fo = row["crank"], row["follower"]
            cells = [c, g, _g(row["added_time"])]
            for x in (cr, fo):
                cells += [_g(x["method"], 1e6), x["best"], _g(x["best_value"], 1e6), x.get("base_best") or "n/a",
                          _g(x.get("base_value"), 1e6)]
            lines.append("| " + " | ".join(str(v) for v in cells) + " |")
    return "\n".join(lines) + "\n"


def record(run_dir, study: str, path, base_study: str | None = None) -> dict:
    """Write :func:`explain` as JSON to `path` and its tables (:func:`markdown`) beside it (.md), each
    headed by the command that wrote it."""
    cmd = f"python -m drc_fmu.study.alternatives {run_dir} {study} {path}" + (f" {base_study}" if base_study else "")
    out = {"command": cmd, **explain(run_dir, study, base_study)}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    path.with_suffix(".md").write_text(f"<!-- command: {cmd} -->\n# Which alternative sets the factors\n\n"
                                       + markdown(out), encoding="utf-8")
    return out


if __name__ == "__main__":
    import sys

    if len(sys.argv) not in (4, 5):
        raise SystemExit("usage: python -m drc_fmu.study.alternatives RUN_DIR STUDY OUT.json [BASE_STUDY]")
    record(*sys.argv[1:])
