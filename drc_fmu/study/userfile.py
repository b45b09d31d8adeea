"""A study file: conditions, methods and the selection/report sets a user writes (TOML).

``drc-cosim compare --study-file my_study.toml`` (library: ``run_study(study_file=...)``) evaluates
the methods on conditions of the user's own. The file is parsed as plain data (`tomllib`: no code
runs) and every key is checked; an unknown key is reported with the closest known one. Example::

    [study]
    name = "heavier tool"
    selection = ["nominal", "EI_-10"]          # built-in conditions or ones defined below
    report = ["heavy", "heavy_noisy", "kicked"]
    t_grid = [0.5, 0.6, 0.7, 0.8, 0.9]          # planned durations of the open-loop families [s]
    stop_time = 3.0                             # run length [s]

    [study.groups]                              # optional: the goal's condition groups
    model = ["heavy"]
    model_noisy = ["heavy_noisy"]
    initial_vibration = "kicked"

    [conditions.heavy]
    payload_mass = 0.25                         # kg at C
    ei_scale = 0.9                              # factor on EI
    servo_scale = 1.0                           # factor on Kpp and Kpv
    encoder_lines = 0                           # 0 = ideal encoder
    move = {q_end = 0.5}                        # another move (q_start, q_end [rad], t_start [s])

    [conditions.heavy_noisy]
    base = "heavy"                              # start from another condition
    gauge_bias = 5e-6                           # on the controller's strain inputs [1]
    gauge_noise = 2e-6                          # standard deviation, one draw per 1 ms step
    seed = 3

    [conditions.kicked]
    kick = {start = 0.2, duration = 0.01, torque = 3.0}          # before the move: initial vibration
    pulses = [{start = 1.8, duration = 0.02, torque = 0.5}]     # torque disturbances [s, s, N.m]

    [methods]
    open_loop = ["trapezoid", "zvd", "si-band", "cycloidal+si-band"]   # swept over t_grid

    [[methods.feedback]]                        # a grid: every list is swept
    family = "drc-cycloidal"
    gain_scale = [0.36, 0.72]
    psi = [1e-3, 4.5e-3]

    [[methods.reference]]                       # run under every condition, never selected
    family = "drc"
    preset = "b"

Everything omitted takes the default study's value (`drc_fmu.study.design.default_study`).
"""

from __future__ import annotations

import difflib
import itertools
import math
import tomllib
from dataclasses import replace
from pathlib import Path

from .conditions import CONDITIONS, Condition
from .design import Study, default_study
from .methods import FAMILIES, OPEN_LOOP, paper_move

STUDY_KEYS = ("name", "selection", "report", "t_grid", "stop_time", "groups")
GROUP_KEYS = ("model", "model_noisy", "initial_vibration", "disturbance", "noise_floor", "all")
CONDITION_KEYS = ("base", "payload_mass", "ei_scale", "servo_scale", "encoder_lines", "pulses", "kick",
                  "gauge_bias", "gauge_noise", "seed", "move", "group")
PULSE_KEYS = ("start", "duration", "torque")
METHOD_SECTIONS = ("open_loop", "feedback", "reference")
FEEDBACK_KEYS = ("family", "t_motion", "gain_scale", "psi", "I_cut", "gauge_ratio", "preset")


class StudyFileError(ValueError):
    """A study file that cannot be used; the message names the file, the key and what is allowed."""


def _unknown(where: str, keys, known) -> list[str]:
    out = []
    for k in keys:
        if k not in known:
            close = difflib.get_close_matches(k, known, n=1)
            out.append(f"{where}: unknown key {k!r}" + (f" (did you mean {close[0]!r}?)" if close else
                                                        f"; known: {', '.join(known)}"))
    return out


def _number(where, value, errors, integer=False):
    ok = isinstance(value, int if integer else (int, float)) and not isinstance(value, bool)
    if not ok or (not integer and not math.isfinite(value)):
        errors.append(f"{where} = {value!r} must be {'an integer' if integer else 'a finite number'}")
        return None
    return value if integer else float(value)


def _pulse(where, p, errors):
    if not isinstance(p, dict):
        errors.append(f"{where} = {p!r} must be a table {{start, duration, torque}}")
        return None
    errors += _unknown(where, p, PULSE_KEYS)
    missing = [k for k in PULSE_KEYS if k not in p]
    if missing:
        errors.append(f"{where}: missing {', '.join(missing)} (start [s], duration [s], torque [N.m])")
        return None
    vals = [_number(f"{where}.{k}", p[k], errors) for k in PULSE_KEYS]
    return None if None in vals else tuple(vals)


def parse_condition(name: str, table: dict, known: dict, where: str) -> tuple[Condition | None, list[str]]:
    """A `Condition` from a ``[conditions.<name>]`` table (errors as messages, never raised)."""
    errors = []
    if not isinstance(table, dict):
        return None, [f"{where} must be a table"]
    errors += _unknown(where, table, CONDITION_KEYS)
    base = Condition(name)
    if "base" in table:
        b = table["base"]
        if b not in known:
            close = difflib.get_close_matches(str(b), list(known), n=1)
            errors.append(f"{where}.base = {b!r} is not a condition defined before it"
                          + (f" (did you mean {close[0]!r}?)" if close else ""))
        else:
            base = replace(known[b], name=name)
    values = {}
    for k in ("payload_mass", "ei_scale", "servo_scale", "gauge_bias", "gauge_noise"):
        if k in table:
            values[k] = _number(f"{where}.{k}", table[k], errors)
    for k in ("encoder_lines", "seed"):
        if k in table:
            values[k] = _number(f"{where}.{k}", table[k], errors, integer=True)
    if "group" in table:
        if not isinstance(table["group"], str):
            errors.append(f"{where}.group = {table['group']!r} must be a string")
        else:
            values["group"] = table["group"]
    pulses = list(base.pulses)
    if "pulses" in table:
        if not isinstance(table["pulses"], list):
            errors.append(f"{where}.pulses must be a list of {{start, duration, torque}} tables")
        else:
            pulses = [_pulse(f"{where}.pulses[{i}]", p, errors) for i, p in enumerate(table["pulses"])]
    if "kick" in table:
        kick = _pulse(f"{where}.kick", table["kick"], errors)
        move = base.move_law(paper_move())
        if kick is not None and kick[0] + kick[1] > move.t_start:
            errors.append(f"{where}.kick ends at {kick[0] + kick[1]:g} s, after the move starts at "
                          f"{move.t_start:g} s: a kick is before the move (use pulses for a disturbance)")
        pulses = [kick] + pulses
    values["pulses"] = tuple(p for p in pulses if p is not None)
    if "move" in table:
        mv = table["move"]
        if not isinstance(mv, dict):
            errors.append(f"{where}.move must be a table {{q_start, q_end, t_start}}")
        else:
            errors += _unknown(f"{where}.move", mv, ("q_start", "q_end", "t_start"))
            current = dict(base.move)
            for k, v in mv.items():
                if k in ("q_start", "q_end", "t_start"):
                    x = _number(f"{where}.move.{k}", v, errors)
                    if x is not None:
                        current[k] = x
            values["move"] = tuple(sorted(current.items()))
    if errors:
        return None, errors
    try:
        return replace(base, **values), []
    except ValueError as e:   # Condition checks every field against its range
        return None, [f"{where}: {e}"]


def _names(where, value, errors) -> tuple:
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        errors.append(f"{where} = {value!r} must be a list of condition names")
        return ()
    return tuple(value)


def _feedback(where, table, errors) -> list[dict]:
    if not isinstance(table, dict):
        errors.append(f"{where} must be a table")
        return []
    errors += _unknown(where, table, FEEDBACK_KEYS)
    fam = table.get("family")
    feedback_families = [n for n, f in FAMILIES.items() if not f.open_loop]
    if fam not in feedback_families:
        close = difflib.get_close_matches(str(fam), feedback_families, n=1)
        errors.append(f"{where}.family = {fam!r} must be one of {', '.join(feedback_families)}"
                      + (f" (did you mean {close[0]!r}?)" if close else ""))
        return []
    grid = {}
    for k in FEEDBACK_KEYS[1:]:
        if k not in table:
            continue
        vals = table[k] if isinstance(table[k], list) else [table[k]]
        if k == "preset":
            if not all(isinstance(v, str) for v in vals):
                errors.append(f"{where}.preset must be a preset name (string)")
            grid[k] = vals
            continue
        checked = [_number(f"{where}.{k}", v, errors) for v in vals]
        if any(v is not None and v <= 0 for v in checked) and k != "psi":
            errors.append(f"{where}.{k} = {vals!r}: values must be > 0")
        if any(v is not None and v < 0 for v in checked):
            errors.append(f"{where}.{k} = {vals!r}: values must be >= 0")
        grid[k] = checked
    if "preset" not in grid and not {"gain_scale", "psi"} <= set(grid):
        errors.append(f"{where}: give a preset, or gain_scale and psi")
    grid.setdefault("t_motion", [paper_move().t_motion])
    keys = list(grid)
    return [{"family": fam, **dict(zip(keys, combo))} for combo in itertools.product(*grid.values())]


def parse(data: dict, source: str = "<study file>") -> Study:
    """A `Study` from a parsed study file (raises `StudyFileError` listing every problem)."""
    errors = []
    base = default_study()
    errors += _unknown(source, data, ("study", "conditions", "methods"))
    head = data.get("study", {})
    if not isinstance(head, dict):
        errors.append(f"{source}: [study] must be a table")
        head = {}
    errors += _unknown(f"{source} [study]", head, STUDY_KEYS)
    known = dict(CONDITIONS)
    for name, table in (data.get("conditions") or {}).items():
        cond, errs = parse_condition(name, table, known, f"{source} [conditions.{name}]")
        errors += errs
        if cond is not None:
            known[name] = cond
    selection = _names(f"{source} [study] selection", head.get("selection", list(base.selection)), errors)
    report = _names(f"{source} [study] report", head.get("report", list(base.report)), errors)
    t_grid = head.get("t_grid", list(base.t_grid))
    if not isinstance(t_grid, list) or not t_grid:
        errors.append(f"{source} [study] t_grid = {t_grid!r} must be a non-empty list of durations [s]")
        t_grid = list(base.t_grid)
    t_grid = tuple(x for x in (_number(f"{source} [study] t_grid[{i}]", v, errors) for i, v in enumerate(t_grid))
                   if x is not None)
    stop = _number(f"{source} [study] stop_time", head.get("stop_time", base.stop_time), errors)
    groups = {}
    if "groups" in head:
        g = head["groups"]
        if not isinstance(g, dict):
            errors.append(f"{source} [study.groups] must be a table")
        else:
            errors += _unknown(f"{source} [study.groups]", g, GROUP_KEYS)
            for k, v in g.items():
                if k in ("initial_vibration", "disturbance", "noise_floor"):
                    if not isinstance(v, str):
                        errors.append(f"{source} [study.groups] {k} = {v!r} must be one condition name")
                    groups[k] = v
                elif k in GROUP_KEYS:
                    groups[k] = _names(f"{source} [study.groups] {k}", v, errors)
    else:
        groups = {k: v for k, v in base.groups.items()
                  if all(c in report for c in ((v,) if isinstance(v, str) else v))}
    groups["all"] = tuple(selection + report)
    methods = data.get("methods", {})
    if not isinstance(methods, dict):
        errors.append(f"{source}: [methods] must be a table")
        methods = {}
    errors += _unknown(f"{source} [methods]", methods, METHOD_SECTIONS)
    open_loop = methods.get("open_loop", list(base.open_loop))
    if not isinstance(open_loop, list):
        errors.append(f"{source} [methods] open_loop must be a list of family names")
        open_loop = []
    for f in open_loop:
        if f not in OPEN_LOOP:
            close = difflib.get_close_matches(str(f), OPEN_LOOP, n=1)
            errors.append(f"{source} [methods] open_loop: {f!r} is not an open-loop family"
                          + (f" (did you mean {close[0]!r}?)" if close else f"; known: {', '.join(OPEN_LOOP)}"))
    feedback, references = list(base.feedback), list(base.references)
    if "feedback" in methods:
        feedback = [m for i, t in enumerate(methods["feedback"])
                    for m in _feedback(f"{source} [[methods.feedback]] #{i + 1}", t, errors)]
    if "reference" in methods:
        references = [m for i, t in enumerate(methods["reference"])
                      for m in _feedback(f"{source} [[methods.reference]] #{i + 1}", t, errors)]
    for name in selection + report:
        if name not in known:
            close = difflib.get_close_matches(name, list(known), n=1)
            errors.append(f"{source} [study]: condition {name!r} is neither built in nor defined"
                          + (f" (did you mean {close[0]!r}?)" if close else ""))
    for k, v in groups.items():
        for c in ((v,) if isinstance(v, str) else v):
            if c not in report and k != "all":
                errors.append(f"{source} [study.groups] {k}: {c!r} is not a report condition "
                              "(the goal's figures come from held-out conditions)")
    if errors:
        raise StudyFileError("\n".join(errors))
    try:
        return Study(str(head.get("name", Path(source).stem)), tuple(f for f in open_loop if f in OPEN_LOOP),
                     t_grid, tuple(feedback), tuple(references),
                     {n: known[n] for n in dict.fromkeys(selection + report)}, selection, report, groups,
                     stop if stop else base.stop_time)
    except ValueError as e:
        raise StudyFileError(f"{source}: {e}") from None


def load(path: Path | str) -> Study:
    """Read and check a study file (TOML) into a `Study`; `StudyFileError` names file, key and range."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise StudyFileError(f"{path}: cannot read the study file ({e.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise StudyFileError(f"{path}: not valid TOML ({e})") from None
    return parse(data, str(path))
