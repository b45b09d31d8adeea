"""``drc-cosim compare``: feedback methods against the time-matched open-loop alternatives, held out.

:func:`run_study` runs a study (`drc_fmu.study.design`: the default, the tiny one for CI, or a
user's study file, `drc_fmu.study.userfile`) in two stages, every run a Dask task, resumable from
``<out>/runs.jsonl``: (1) open-loop members under every condition and feedback configurations
under the selection conditions; one configuration per feedback family is selected there
(`drc_fmu.study.analysis.select`); (2) the selected configurations and the reference ones (the
paper's presets) under the report conditions. It writes into ``<out>``:

- ``selection.csv/.md``: per family the selected configuration and its selection-set figures;
- ``goal.csv/.md``: the goal's figures of every selected configuration on the report conditions,
  each check with its threshold; ``summary.json``: the same as data (the docs quote it);
- ``conditions.csv/.md``: the selected configurations and the best time-matched open-loop family,
  condition by condition (RMS residual, peak, decay rate);
- ``table.csv/.md``: the reference methods under every condition;
- ``pareto_<condition>.png``: peak and RMS residual vs added time, one front per family, with the
  quasi-static peak floor (`drc_fmu.study.floor`); ``robustness.png``.

The headline configuration is the selected one whose family scores best on the selection set
(never on the report set). docs/comparison.md explains every choice and gives the default study's
numbers.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

from . import analysis, design, figures
from .analysis import METRICS, RESIDUAL, SHORT
from .methods import label
from .sweep import dask_client, read_records, run_sweep


class _no_client:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False

REFERENCE_METHODS = ("trapezoid T=0.60", "trapezoid T=0.72", "cycloidal T=0.64", "zv T=0.60", "zvd T=0.60",
                     "ei T=0.60", "si-band T=0.60", "cycloidal+si-band T=0.60", "drc a", "drc b", "drc c", "drc tuned")


def _fmt(v, scale=1.0, digits=3):
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "yes" if v else "no"
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v * scale:.{digits}g}"


def write_table(rows: list[dict], columns: list[tuple], path: Path, title: str, command: str | None = None) -> str:
    """``path``.csv (SI, full precision) and ``path``.md (scaled); columns (key, header, scale).

    `command` (what wrote the table) heads both files (``# command: ...`` / ``<!-- command: ... -->``), so a
    copy under docs/data is a record the docs can quote (tests/docs_markers.py).
    """
    with open(path.with_suffix(".csv"), "w", newline="") as f:
        if command:
            f.write(f"# command: {command}\n")
        w = csv.writer(f)
        w.writerow([k for k, _, _ in columns])
        for r in rows:
            w.writerow([r.get(k, "") if isinstance(r.get(k), str) else repr(r.get(k, float("nan")))
                        for k, _, _ in columns])
    lines = [f"| {' | '.join(h for _, h, _ in columns)} |", "|---" * len(columns) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k, float("nan")), s) for k, _, s in columns) + " |")
    md = "\n".join(lines) + "\n"
    head = f"<!-- command: {command} -->\n" if command else ""
    path.with_suffix(".md").write_text(f"{head}# {title}\n\n{md}", encoding="utf-8")
    return md


def _compare_columns():
    cols = [("added_time", "added time, mean [s]", 1), ("peak_tau", "peak tau [s]", 1),
            ("peak_dq", "peak dq [mrad]", 1e3)]
    for k in METRICS:
        cols += [(k, f"{SHORT[k]} [µε]", 1e6), (f"best_{k}", "best alternative", 1),
                 (f"alt_{k}", "its value [µε]", 1e6), (f"factor_{k}", "factor [x]", 1)]
    return cols + [("peak_ratio", "peak / alternative's", 1)]


def candidates(records, s: design.Study) -> list[dict]:
    """Records a selection may pick from: the selection set's, without the reference configurations
    (the paper's presets are reported, never selected)."""
    refs = [design.with_shaper(m) for m in s.references]
    return [r for r in records if r["condition"] in s.selection and r["method"] not in refs]


def fixed(s: design.Study) -> dict:
    """A study without candidates reports its reference configurations as fixed in advance."""
    if s.feedback:
        return {}
    return {m["family"]: {"label": label(m), "method": m, "row": {}, "feasible": True, "candidates": 0}
            for m in s.references}


def headline(selected: dict) -> str | None:
    """The family whose selected configuration scores best ON THE SELECTION SET (feasible first)."""
    if not selected:
        return None
    return max(selected, key=lambda f: (selected[f]["feasible"],
                                        analysis._finite_or(analysis.worse_residual_factor(selected[f]["row"])), f))


def command_of(s: design.Study, out: Path) -> str:
    """The command line that writes study `s` into `out` (the records' provenance)."""
    return f"drc-cosim compare -o {out} --study {s.name}"


def analyse(records, s: design.Study, out: Path, selected: dict | None = None, command: str | None = None,
            client=None) -> dict:
    """Write every table and figure of study `s` from `records`; return the headline numbers.

    With a Dask `client` the figures are drawn on its workers, one task per figure
    (`drc_fmu.study.figures.draw`: the same PNG files as drawn here).
    """
    out.mkdir(parents=True, exist_ok=True)
    command = command or command_of(s, out)
    records = design.resolve(records, s)
    curves = analysis.Curves(records)
    if selected is None:
        selected = analysis.select(candidates(records, s), s.selection, curves)
        selected.update(fixed(s))
    sel_rows = [{"family": f, "method": v["label"], "feasible": v["feasible"], "candidates": v["candidates"],
                 **v["row"]} for f, v in sorted(selected.items())]
    write_table(sel_rows, [("family", "family", 1), ("method", "selected configuration", 1),
                           ("candidates", "candidates", 1), ("feasible", "within limits", 1)] + _compare_columns(),
                out / "selection", f"Selection (on {', '.join(s.selection)} only): one configuration per family", command)
    goals, goal_rows = {}, []
    chosen = {v["label"] for v in selected.values()}
    reported = [(f, v["label"]) for f, v in sorted(selected.items())]
    reported += [("reference", label(m)) for m in s.references if label(m) not in chosen]
    for f, lab in reported:
        g = analysis.goal_figures(records, lab, s.groups, curves)
        goals[f if f != "reference" else lab] = g
        for name, (value, threshold, passed) in g["checks"].items():
            goal_rows.append({"family": f, "method": lab, "check": name, "value": value,
                              "threshold": threshold, "passed": passed})
    write_table(goal_rows, [("family", "family", 1), ("method", "configuration", 1), ("check", "check", 1),
                            ("value", "value", 1), ("threshold", "threshold", 1), ("passed", "passed", 1)],
                out / "goal", f"The goal on the report conditions ({', '.join(s.report)}); "
                              "factors = best time-matched open-loop family / method", command)
    labels = list(dict.fromkeys([v["label"] for v in selected.values()] + [label(m) for m in s.references]))
    cond_rows = analysis.condition_rows(records, labels, s.all_conditions, curves)
    ccols = [("condition", "condition", 1), ("method", "method", 1), ("added_time", "added [s]", 1)]
    for k in RESIDUAL + analysis.PEAK:
        ccols += [(k, f"{SHORT[k]} [µε]", 1e6), (f"best_{k}", "best alternative", 1),
                  (f"alt_{k}", "its value [µε]", 1e6), (f"factor_{k}", "factor", 1)]
    ccols += [(f"decay_{g}", f"decay {g} [1/s]", 1) for g in analysis.GAUGES]
    write_table(cond_rows, ccols, out / "conditions", "Selected and reference configurations against the best "
                "time-matched open-loop family, condition by condition", command)
    table_rows = analysis.reference_rows(records, list(REFERENCE_METHODS))
    tcols = [("condition", "condition", 1), ("method", "method", 1), ("added_time", "added time [s]", 1),
             ("peak_tau", "peak tau [s]", 1)] + [(k, f"{SHORT[k]} [µε]", 1e6) for k in METRICS]
    write_table(table_rows, tcols, out / "table", "Reference methods under every condition", command)
    jobs = [("pareto", [r for r in records if r["condition"] == c], c, labels) for c in s.all_conditions]
    curves_needed = ("nominal", "payload_20", "EI_-20", "EI_+20")
    if all(c in s.conditions for c in curves_needed):
        methods = list(REFERENCE_METHODS[:8]) + labels
        jobs.append(("robustness", [r for r in records if r["label"] in methods], methods, None))
    pngs = figures.draw(jobs, out, client)
    head = headline(selected)
    summary = {"command": command, "study": s.name, "selection": list(s.selection), "report": list(s.report),
               "headline": head, "selected": {f: {"label": v["label"], "method": v["method"],
                                                  "feasible": v["feasible"], "selection": v["row"]}
                                              for f, v in selected.items()},
               "figures": {f: g["figures"] for f, g in goals.items()},
               "goal": {f: {"checks": {k: list(c) for k, c in g["checks"].items()},
                            **{key: g.get(key) for key in ("model", "model_noisy", "initial_vibration",
                                                           "disturbance", "noise_floor")}}
                        for f, g in goals.items()}}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_plain) + "\n", encoding="utf-8")
    return {"selected": selected, "goals": goals, "headline": head, "figures": pngs, "summary": summary}


def _plain(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)


def verdict(result: dict, s: design.Study) -> str:
    """The goal in a few lines for the headline configuration (every check, passed or not)."""
    head = result["headline"]
    if head is None:
        return "goal: no feedback configuration ran under every selection condition within the budget"
    sel = result["selected"][head]
    g = result["goals"][head]
    how = (f"best on the selection set {', '.join(s.selection)}" if s.selection and sel["candidates"]
           else "fixed in advance, nothing selected")
    lines = [f"headline ({how}): {sel['label']}"]
    passed = all(p for _, _, p in g["checks"].values()) and bool(g["checks"])
    for name, (value, threshold, ok) in g["checks"].items():
        lines.append(f"  [{'pass' if ok else 'FAIL'}] {name}: {_fmt(value, 1, 3)} (goal {_fmt(threshold, 1, 3)})")
    missing = [k for k in ("model", "model_noisy", "initial_vibration", "disturbance", "noise_floor")
               if k not in s.groups]
    tail = "goal REACHED on the report conditions" if passed and not missing else "goal NOT reached"
    if missing:
        tail = f"PARTIAL study (no {', '.join(missing)} conditions): not the goal's figures"
    return "\n".join([tail + ":"] + lines)


def run_study(study: str | design.Study = "default", out: Path | str = Path("out/study"), *,
              study_file: Path | str | None = None, conditions=None, scheduler: str | None = None,
              workers: int | None = None, stop_time: float | None = None, quiet: bool = False,
              plain: bool = False) -> dict:
    """Run a study in its two stages and write its tables and figures (module docstring).

    Parameters
    ----------
    study : str or Study
        "default", "tiny", or a `Study`.
    out : path
        Output folder; ``runs.jsonl`` there is resumed.
    study_file : path, optional
        A user's study file (TOML, `drc_fmu.study.userfile`); replaces `study`.
    conditions : sequence of str, optional
        Keep only these of the study's conditions (each stays in its set; the verdict says PARTIAL
        when a goal group loses a condition).
    scheduler, workers, plain
        Dask: an existing scheduler's address, LocalCluster workers (default: cores), or no Dask.
    stop_time : float, optional
        Run length [s] (default the study's).

    Returns
    -------
    dict
        ``runs`` (how many points), ``ran`` (run by this call), ``failed``, ``wall`` [s] (the sweeps and
        the selection), ``analysed`` [s] (tables and figures), ``verdict``
        ``lines`` (what the command prints: counts, run rate, the verdict, where the tables are) and
        the `analyse` result.
    """
    if study_file is not None:
        from .userfile import load

        s = load(study_file)
    else:
        s = study if isinstance(study, design.Study) else design.study(study)
    if conditions:
        s = subset(s, conditions)
    out = Path(out)
    results = out / "runs.jsonl"
    stop = s.stop_time if stop_time is None else float(stop_time)
    before = len(read_records(results))
    t0 = time.perf_counter()
    # one cluster for both stages and the figures: its workers keep their imports and per-condition tables
    with (_no_client() if plain else dask_client(scheduler, workers, lazy=True)) as client:
        kw = dict(stop_time=stop, quiet=quiet, plain=plain, client=client)
        one = design.stage_one(s)
        records = run_sweep(one, results, **kw)
        curves = analysis.Curves(design.resolve(records, s))
        selected = analysis.select(candidates(design.resolve(records, s), s), s.selection, curves)
        selected.update(fixed(s))
        two = design.stage_two(s, selected)
        records = records + run_sweep(two, results, **kw)
        wall = time.perf_counter() - t0
        ran = len(read_records(results)) - before
        for r in records:   # labels from the method itself, so an old results file reads the same
            r["label"] = label(r["method"])
        unique = {r["id"]: r for r in records}
        records = list(unique.values())
        t1 = time.perf_counter()
        result = analyse(records, s, out, selected, client=client)
        analysed = time.perf_counter() - t1
    failed = [r for r in records if r.get("error")]
    text = verdict(result, s)
    lines = [f"compare: {len(unique)} runs ({len(failed)} failed); this call ran {ran} in {wall:.1f} s"
             + (f" = {ran / wall:.2f} runs/s" if ran else f" (all were in {results})"), *text.splitlines(),
             f"tables: {out / 'goal.md'}, {out / 'selection.md'}, {out / 'conditions.md'}, {out / 'table.md'}; "
             f"{len(result['figures'])} figures (tables and figures in {analysed:.1f} s)"]
    lines += [f"  failed: {r['label']} under {r['condition']}: {r['error']}" for r in failed[:5]]
    return {"runs": len(unique), "ran": ran, "failed": failed, "wall": wall, "analysed": analysed,
            "verdict": text, "lines": lines,
            "study": s, **result}


def subset(s: design.Study, names) -> design.Study:
    """`s` restricted to the conditions `names` (ValueError naming the unknown ones)."""
    from dataclasses import replace

    names = tuple(names)
    bad = [n for n in names if n not in s.conditions]
    if bad:
        raise ValueError(f"condition(s) {', '.join(bad)} not in study {s.name!r}; its conditions: "
                         f"{', '.join(s.all_conditions)}")
    keep = set(names)
    groups = {}
    for k, v in s.groups.items():
        members = (v,) if isinstance(v, str) else tuple(v)
        if k == "all":
            groups[k] = tuple(c for c in members if c in keep)
        elif all(c in keep for c in members):
            groups[k] = v
    return replace(s, conditions={n: c for n, c in s.conditions.items() if n in keep},
                   selection=tuple(c for c in s.selection if c in keep),
                   report=tuple(c for c in s.report if c in keep), groups=groups)

