"""``drc-cosim compare``: DRC against the time-matched open-loop alternatives, under model error.

Runs the study's sweep (`drc_fmu.study.design`: every point a Dask task, resumable from
``<out>/runs.jsonl``), then writes into ``<out>``:

- ``pareto_<condition>.png``: peak and residual dynamic strain vs added time, one front per
  method family, per condition;
- ``robustness.png``: the metrics vs payload at C and vs EI error, one line per method;
- ``goal.csv`` / ``goal.md``: per DRC configuration the mean over the +-20 % model-error
  conditions and the improvement over the best time-matched open-loop family (the goal);
- ``matched.csv`` / ``matched.md``: the best DRC configurations and every family's
  time-matched value, condition by condition;
- ``table.csv`` / ``table.md``: the reference methods under every condition.

It prints the number of runs, the runs per second and the verdict on the goal (>= 25 %).
docs/comparison.md explains every choice and gives the default study's numbers.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from pathlib import Path

from . import analysis, design, figures
from .analysis import METRICS, SHORT
from .conditions import MODEL_ERROR
from .methods import label
from .sweep import run_sweep

GOAL = 0.25
REFERENCE_METHODS = ("trapezoid T=0.60", "trapezoid T=0.72", "cycloidal T=0.64", "zv T=0.60", "zvd T=0.60",
                     "ei T=0.60", "drc a", "drc b", "drc c", "drc tuned")
ROBUSTNESS_METHODS = ("trapezoid T=0.60", "trapezoid T=0.72", "zv T=0.60", "zvd T=0.60", "ei T=0.60",
                      "cycloidal T=0.64", "drc b", "drc tuned", "drc-poly345 g=0.72 psi=0.0045 I=1",
                      "drc-cycloidal g=0.36 psi=0.0045 I=0.15")


def _fmt(v, scale=1.0, digits=3):
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v * scale:.{digits}g}"


def write_table(rows: list[dict], columns: list[tuple], path: Path, title: str) -> str:
    """``path``.csv (SI, full precision) and ``path``.md (scaled); columns (key, header, scale)."""
    with open(path.with_suffix(".csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([k for k, _, _ in columns])
        for r in rows:
            w.writerow([r.get(k, "") if isinstance(r.get(k), str) else repr(r.get(k, float("nan")))
                        for k, _, _ in columns])
    lines = [f"| {' | '.join(h for _, h, _ in columns)} |", "|---" * len(columns) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k, float("nan")), s) for k, _, s in columns) + " |")
    md = "\n".join(lines) + "\n"
    path.with_suffix(".md").write_text(f"# {title}\n\n{md}", encoding="utf-8")
    return md


def goal_columns():
    cols = [("method", "DRC configuration", 1), ("added_time", "added time, mean [s]", 1),
            ("peak_tau", "peak tau, max [s]", 1)]
    for k in METRICS:
        cols += [(k, f"{SHORT[k]} [µε]", 1e6), (f"best_{k}", "best alternative", 1),
                 (f"alt_{k}", "its value [µε]", 1e6), (f"improvement_{k}", "improvement [%]", 100)]
    return cols


def analyse(records, out: Path, conditions) -> dict:
    """Write every table and figure; return the headline numbers."""
    out.mkdir(parents=True, exist_ok=True)
    model = [c for c in MODEL_ERROR if c in conditions]
    goal_rows = analysis.goal_table(records, model) if model else []
    goal_rows.sort(key=lambda r: -max(analysis.both_gauges(r, kind) for kind in analysis.PAIRS))
    write_table(goal_rows, goal_columns(), out / "goal",
                f"DRC vs the best time-matched open-loop family, mean over {', '.join(model)}")
    best = analysis.best_configurations(goal_rows)
    labels = []
    for k, r in best.items():
        if r["method"] not in labels:
            labels.append(r["method"])
    if "drc tuned" not in labels:
        labels.append("drc tuned")
    matched_rows = []
    for lab in labels:
        matched_rows += analysis.matched_at_conditions(records, lab, conditions)
    mcols = [("condition", "condition", 1), ("method", "DRC", 1), ("added_time", "added [s]", 1)]
    for k in ("peak_crank", "residual_common_crank"):
        mcols += [(k, f"DRC {SHORT[k]} [µε]", 1e6)]
        mcols += [(f"{f}:{k}", f"{f} [µε]", 1e6) for f in ("trapezoid", "poly345", "cycloidal", "zv", "zvd", "ei")]
    write_table(matched_rows, mcols, out / "matched", "Best DRC configurations and the time-matched open-loop "
                "families, condition by condition (crank gauge)")
    table_rows = analysis.condition_table(records, [m for m in REFERENCE_METHODS])
    tcols = [("condition", "condition", 1), ("method", "method", 1), ("added_time", "added time [s]", 1),
             ("peak_tau", "peak tau [s]", 1)] + [(k, f"{SHORT[k]} [µε]", 1e6) for k in METRICS]
    write_table(table_rows, tcols, out / "table", "Reference methods under every condition")
    pngs = [figures.pareto_figure(records, c, out) for c in conditions]
    if all(c in conditions for c in ("nominal", "payload_20", "EI_-20", "EI_+20")):
        pngs.append(figures.robustness_figure(records, list(ROBUSTNESS_METHODS), out))
    return {"best": best, "goal_rows": goal_rows, "figures": pngs, "model": model}


def verdict(best: dict, model=MODEL_ERROR) -> str:
    """The goal in a few lines: reached or not, with the best configuration per metric.

    A study without all of `MODEL_ERROR` (the tiny one, a ``--conditions`` subset) says so first:
    its numbers are not the goal's.
    """
    if not best:
        return "goal: no DRC configuration ran under every model-error condition within the budget"
    lines, reached = [], False
    for kind, r in best.items():
        worse = analysis.both_gauges(r, kind)
        reached |= worse >= GOAL
        parts = ", ".join(f"{g} {100 * r[f'improvement_{k}']:+.1f} % vs {r[f'best_{k}']}"
                          for g, k in zip(("crank", "follower"), analysis.PAIRS[kind]))
        lines.append(f"  {kind}: best {r['method']} at {r['added_time']:.3f} s added: {parts}")
    head = ("goal REACHED" if reached else "goal NOT reached") + \
        f" (>= {100 * GOAL:.0f} % better on both gauges than the best time-matched open-loop family, " \
        "mean over the model-error conditions):"
    if tuple(model) != tuple(MODEL_ERROR):
        head = (f"PARTIAL study (averaged over {', '.join(model) or 'nothing'} only, not the goal's "
                f"{', '.join(MODEL_ERROR)}): " + head)
    return "\n".join([head, *lines])


def main(args) -> int:
    out = Path(args.out)
    conditions = tuple(args.conditions.split(",")) if args.conditions else design.STUDIES[args.study][1]
    pts = design.points(args.study, conditions)
    from .sweep import read_records

    before = len(read_records(out / "runs.jsonl"))
    t0 = time.perf_counter()
    records = run_sweep(pts, out / "runs.jsonl", scheduler=args.scheduler, workers=args.workers,
                        stop_time=args.stop_time, quiet=args.quiet)
    wall = time.perf_counter() - t0
    ran = len(read_records(out / "runs.jsonl")) - before
    for r in records:   # labels from the method itself, so an old results file reads the same
        r["label"] = label(r["method"])
    records = design.resolve(records, conditions)
    failed = [r for r in records if r.get("error")]
    result = analyse(records, out, conditions)
    print(f"compare: {len(pts)} runs ({len(failed)} failed); this call ran {ran} in {wall:.1f} s"
          + (f" = {ran / wall:.2f} runs/s" if ran else f" (all were in {out / 'runs.jsonl'})"))
    print(verdict(result["best"], result["model"]))
    print(f"tables: {out / 'goal.md'}, {out / 'matched.md'}, {out / 'table.md'}; {len(result['figures'])} figures")
    for r in failed[:5]:
        print(f"  failed: {r['label']} under {r['condition']}: {r['error']}", file=sys.stderr)
    return 0
