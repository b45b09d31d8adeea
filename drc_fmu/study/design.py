"""What the study runs: methods x conditions, in two stages (selection, then report).

A :class:`Study` is plain data: the open-loop families and their planned durations (`T_GRID`),
the feedback configurations (grids per family, presets), the selection and report conditions.
Stage 1 runs every open-loop member under every plant condition and every feedback configuration
under the selection conditions; `drc_fmu.study.analysis.select` picks one configuration per
feedback family there; stage 2 runs the picked ones (and the named reference configurations, the
paper's presets) under the report conditions. The goal's figures come from stage 2 only.

Conditions that change only what the controller measures (gauge bias, noise) leave an open-loop
run identical to its plant condition's run, so those are not re-run: :func:`resolve` copies them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .conditions import CONDITIONS, MODEL_ERROR, MODEL_ERROR_NOISY, REPORT, SELECTION, Condition
from .methods import FAMILIES, OPEN_LOOP, paper_move, with_shaper

T_GRID = tuple(float(x) for x in np.round(np.arange(0.48, 1.0001, 0.04), 2))
"""Planned durations of the open-loop sweeps [s] (the paper's 0.6 s included)."""
DEFAULT_OPEN_LOOP = ("trapezoid", "poly345", "cycloidal", "zv", "zvd", "ei", "zvd-band", "ei-band", "ei2-band",
                     "si-band", "si2-band", "poly345+zvd", "poly345+si-band", "cycloidal+zvd", "cycloidal+ei",
                     "cycloidal+si-band", "cycloidal+si2-band")
"""The open-loop families of the default study: the plain laws, the nominal shapers, the robust ones
(`drc_fmu.study.shaping`) and shapers on the smooth laws."""
DRC_GRID = {"gain_scale": (0.24, 0.48, 0.96, 1.5), "psi": (1e-4, 1e-3, 4.5e-3)}
SMOOTH_DRC_GRID = {"gain_scale": (0.36, 0.72, 1.2), "psi": (1e-3, 4.5e-3)}
SHAPED_DRC_GRID = {"gain_scale": (0.24, 0.48), "psi": (1e-4, 1e-3)}
CORRECTION_GRID = {"dq_gain_crank": (10.0, 20.0, 30.0)}
"""Correction gain on the crank gauge [rad per unit strain] (20 = 20 µrad/µε); the filter keeps its
declared corners (35 rad/s, zeta 0.7, high-pass 10 rad/s)."""
CORRECTION_PLANS = {"corr-cycloidal": (0.6, 0.7), "corr-poly345": (0.7,), "corr-trapezoid": (0.6,),
                    "corr-zv": (0.6,), "corr-zvd": (0.6,)}
"""Planned durations [s] the correction families are tried with (the plan sets most of the added time)."""
DRC_CORR_GRID = {"gain_scale": (0.24, 0.48), "psi": (4.5e-3,), "dq_gain_crank": (20.0,)}
PRESETS = ("a", "b", "c", "tuned")
"""The paper's controllers and the shipped tuned preset: run under every condition, never selected."""


@dataclass(frozen=True)
class Study:
    """A study as data.

    Attributes
    ----------
    name : str
    open_loop : tuple of str
        Open-loop families, each swept over `t_grid`.
    t_grid : tuple of float
        Planned durations [s].
    feedback : tuple of dict
        Feedback configurations (method dicts) to select from, per family.
    references : tuple of dict
        Feedback configurations run under every condition without selection (the paper's presets).
    conditions : dict name -> Condition
    selection, report : tuple of str
        Condition names of the two sets (disjoint).
    groups : dict
        The goal's condition groups (`drc_fmu.study.analysis.goal_figures`).
    stop_time : float
        Run length [s].
    compare_on : tuple of str, optional
        Conditions under which the open-loop families run (default: all). Elsewhere a feedback
        configuration is only checked for failures and limits, not compared.
    """

    name: str
    open_loop: tuple
    t_grid: tuple
    feedback: tuple
    references: tuple
    conditions: dict
    selection: tuple
    report: tuple
    groups: dict = field(default_factory=dict)
    stop_time: float = 3.0
    compare_on: tuple | None = None

    def __post_init__(self):
        errors = []
        unknown = [f for f in self.open_loop if f not in OPEN_LOOP]
        if unknown:
            errors.append(f"open-loop families {unknown} unknown; known: {', '.join(OPEN_LOOP)}")
        for m in self.feedback + self.references:
            if m.get("family") not in FAMILIES or FAMILIES[m["family"]].open_loop:
                errors.append(f"feedback method {m!r}: family must be one of "
                              f"{', '.join(n for n, f in FAMILIES.items() if not f.open_loop)}")
        for name in self.selection + self.report:
            if name not in self.conditions:
                errors.append(f"condition {name!r} is not defined; defined: {', '.join(self.conditions)}")
        both = set(self.selection) & set(self.report)
        if both:
            errors.append(f"conditions {sorted(both)} are in both the selection and the report set: "
                          "the report must be held out")
        if not all(t > 0 for t in self.t_grid):
            errors.append(f"t_grid = {self.t_grid!r}: every planned duration must be > 0 s")
        if errors:
            raise ValueError(f"study {self.name!r}: " + "; ".join(errors))

    @property
    def all_conditions(self) -> tuple:
        return self.selection + self.report

    def condition(self, name: str) -> Condition:
        return self.conditions[name]


def _grid(family, grid, **fixed):
    t0 = paper_move().t_motion
    return [{"family": family, "t_motion": t0, **dict(zip(grid, values)), **fixed}
            for values in itertools.product(*grid.values())]


def default_feedback() -> list[dict]:
    out = _grid("drc", DRC_GRID)
    for f in ("drc-poly345", "drc-cycloidal"):
        out += _grid(f, SMOOTH_DRC_GRID)
    for f in ("drc-zv", "drc-zvd"):
        out += _grid(f, SHAPED_DRC_GRID)
    out += correction_feedback()
    out += _grid("drc+corr", DRC_CORR_GRID)
    return out


def correction_feedback(families=CORRECTION_PLANS, grid=CORRECTION_GRID) -> list[dict]:
    """The correction families' configurations: each planned duration x the gain grid."""
    return [{**m, "t_motion": t} for f, ts in families.items() for t in ts for m in _grid(f, grid)]


def default_study() -> Study:
    groups = {"model": MODEL_ERROR, "model_noisy": MODEL_ERROR_NOISY, "initial_vibration": "initial_vibration",
              "disturbance": "disturbance", "noise_floor": "gauge_noise", "all": tuple(CONDITIONS)}
    t0 = paper_move().t_motion
    return Study("default", DEFAULT_OPEN_LOOP, T_GRID, tuple(default_feedback()),
                 tuple({"family": "drc", "t_motion": t0, "preset": p} for p in PRESETS),
                 dict(CONDITIONS), SELECTION, REPORT, groups)


def tiny_study() -> Study:
    """A handful of runs (CI): two trapezoids, a ZV and a robust SI shaper, DRC b and two DRC configurations."""
    t0 = paper_move().t_motion
    conds = {c: CONDITIONS[c] for c in ("nominal", "EI_-20")}
    return Study("tiny", ("trapezoid", "zv", "si-band"), (t0, 0.8), tuple(_grid("drc", {"gain_scale": (0.48, 0.96),
                                                                                        "psi": (1e-3,)})),
                 ({"family": "drc", "t_motion": t0, "preset": "b"},), conds, ("nominal",), ("EI_-20",),
                 {"model": ("EI_-20",), "all": ("nominal", "EI_-20")})


COMPACT_OPEN_LOOP = ("trapezoid", "zvd", "ei", "si-band", "cycloidal+si-band")
COMPACT_T_GRID = (0.48, 0.54, 0.6, 0.66, 0.72)


def compact_study() -> Study:
    """The default study's conditions, sets and goal with fewer runs (about 250): five of the default
    study's baselines (the nominal ZVD and EI, the robust SI, SI on the cycloidal law) and the trapezoid
    on a duration grid that brackets the correction's added time, compared only where the goal
    compares (the servo conditions check the correction's limits), and the correction on the cycloidal
    law with the gains 10 and 20 µrad/µε. For a machine where the default study does not fit the time
    at hand, as a check, not the measurement: it lacks the nominal shapers on the smooth laws, and
    ZVD on the cycloidal law alone lowers the correction's model-error factors from 3.4x / 0.75x to
    2.0x / 0.47x (`drc_fmu.study.alternatives`, docs/comparison.md)."""
    s = default_study()
    from dataclasses import replace

    conds = {n: c for n, c in s.conditions.items() if n != "encoder_20000"}
    groups = {**s.groups, "all": tuple(conds)}
    feedback = tuple(correction_feedback({"corr-cycloidal": (0.7,)}, {"dq_gain_crank": (10.0, 20.0)}))
    t0 = paper_move().t_motion
    compared = set(s.selection) | {c for k, v in groups.items() if k != "all"
                                   for c in ((v,) if isinstance(v, str) else v)}
    return replace(s, name="compact", open_loop=COMPACT_OPEN_LOOP, t_grid=COMPACT_T_GRID, feedback=feedback,
                   references=({"family": "drc", "t_motion": t0, "preset": "b"},), conditions=conds,
                   report=tuple(c for c in s.report if c in conds), groups=groups,
                   compare_on=tuple(c for c in conds if c in compared))


def fixed_study() -> Study:
    """One correction configuration fixed in advance, on a short duration grid (about 110 runs).

    A quick check, not the goal's measurement: its grid stops at 0.66 s, so under the payload (where
    the correction arrives about 0.15 s late) families that cannot stretch that far drop out of the
    comparison and the factors are flattered (docs/comparison.md); the `compact` study is the measurement.

    The configuration is the controller's declared correction (`drc_fmu.control.parameters`: gain 20
    µrad/µε on the crank gauge, filter 35 rad/s / 0.7 / high-pass 10 rad/s, cap 0.5 mrad) on a
    cycloidal plan of 0.7 s, the values chosen on the selection conditions (nominal, EI +-10 %,
    payload_10) when the correction was designed; nothing here is selected, so every condition is a
    report condition. The open-loop alternatives are the compact study's, on the durations that
    bracket the configuration's added time, under the conditions the goal compares."""
    s = compact_study()
    from dataclasses import replace

    fixed = ({"family": "corr-cycloidal", "t_motion": 0.7, "dq_gain_crank": 20.0},)
    report = tuple(c for c in s.report if c in s.groups["all"])
    compared = {c for k, v in s.groups.items() if k not in ("all", "noise_floor")
                for c in ((v,) if isinstance(v, str) else v)}
    return replace(s, name="fixed", t_grid=(0.48, 0.54, 0.6, 0.66), feedback=(), references=fixed,
                   selection=(), report=report, groups={**s.groups, "all": report},
                   compare_on=tuple(c for c in report if c in compared))


STUDIES = {"default": default_study, "compact": compact_study, "fixed": fixed_study, "tiny": tiny_study}


def study(name: str = "default") -> Study:
    if name not in STUDIES:
        raise ValueError(f"study = {name!r} must be one of {', '.join(STUDIES)} (or a study file)")
    return STUDIES[name]()


def open_loop_methods(s: Study) -> list[dict]:
    return [with_shaper({"family": f, "t_motion": t}) for f in s.open_loop for t in s.t_grid]


def _plant_conditions(s: Study, names) -> list[str]:
    """The conditions open-loop members run under: every plant condition, and a sensor-only one
    only when the study has no plant condition equal to it without its gauge errors."""
    return [c for c in names if not s.conditions[c].plant_only or _base_name(s, s.conditions[c]) is None]


def stage_one(s: Study) -> list[tuple[dict, Condition]]:
    """Open-loop members under every plant condition; candidate and reference configurations under
    the selection conditions (sensor-only conditions: feedback methods only)."""
    ol = open_loop_methods(s)
    where = s.all_conditions if s.compare_on is None else tuple(c for c in s.all_conditions if c in s.compare_on)
    pts = [(m, s.conditions[c]) for c in _plant_conditions(s, where) for m in ol]
    pts += [(with_shaper(m), s.conditions[c]) for c in s.selection for m in s.feedback + s.references]
    return pts


def stage_two(s: Study, selected: dict) -> list[tuple[dict, Condition]]:
    """The selected configuration of each family and the reference ones under the report conditions."""
    chosen = [v["method"] for v in selected.values()]
    refs = [m for m in s.references if m not in chosen]
    return [(with_shaper(m), s.conditions[c]) for c in s.report for m in chosen + refs]


def resolve(records: list[dict], s: Study) -> list[dict]:
    """Records plus, for each sensor-only condition, copies of its plant condition's open-loop records."""
    out = list(records)
    by_condition = {}
    for r in records:
        if r["family"] in OPEN_LOOP:
            by_condition.setdefault(r["condition"], []).append(r)
    for name in s.all_conditions:
        c = s.conditions[name]
        base = _base_name(s, c) if c.plant_only else None
        if base is not None:
            out += [{**r, "condition": name} for r in by_condition.get(base, [])]
    return out


def _base_name(s: Study, c: Condition) -> str | None:
    """Name of the study's plant condition equal to `c` without its gauge errors (ignoring name/group/seed)."""
    want = {k: v for k, v in c.sensor_base().definition().items() if k not in ("name", "group", "seed")}
    for n in s.all_conditions:
        d = {k: v for k, v in s.conditions[n].definition().items() if k not in ("name", "group", "seed")}
        if d == want and not s.conditions[n].plant_only:
            return n
    return None
