"""Study conditions as data (plant start values, signal specs) and the user's study file.

Every condition must reach every master as plain data, and a user's file must be refused with a
message that names the file, the key, the value and what is allowed.
"""

from __future__ import annotations

import numpy as np
import pytest

from drc_fmu.study import conditions as cond
from drc_fmu.study.conditions import CONDITIONS, Condition
from drc_fmu.study.userfile import StudyFileError, load, parse


def test_plant_start_values_are_the_plant_fmu_variables_the_condition_changes():
    from drc_fmu.mechanics.fourbar import FourBarParams
    from drc_fmu.plant.servo import ServoGains

    assert cond.plant_start(CONDITIONS["nominal"]) == {}
    heavy = cond.plant_start(CONDITIONS["payload_20"])
    assert heavy == {"payload_mass": FourBarParams().payload_mass + cond.PAYLOAD_20}
    assert cond.plant_start(CONDITIONS["EI_-20"]) == {"EI": pytest.approx(0.8 * FourBarParams().EI)}
    servo = cond.plant_start(CONDITIONS["servo_+30"])
    assert servo == {"Kpp": pytest.approx(1.3 * ServoGains().Kpp), "Kpv": pytest.approx(1.3 * ServoGains().Kpv)}
    assert cond.plant_start(CONDITIONS["encoder_20000"]) == {"encoder_lines": 20000}
    # the names are plant FMU variables (declared fields of the plant's parameter classes)
    from dataclasses import fields
    names = {f.name for f in fields(FourBarParams)} | {f.name for f in fields(ServoGains)}
    for c in CONDITIONS.values():
        assert set(cond.plant_start(c)) <= names


def signal(specs, n=4000):
    """The chain's values at t_k = k ms, as every master evaluates it."""
    from drc_cosim.signals import evaluate

    values = evaluate(specs, 0.0, 1e-3, n)
    return lambda t: float(values[int(round(t / 1e-3))])


def test_pulses_and_gauge_errors_are_signal_specs_that_evaluate_to_the_condition():
    d = cond.inputs(CONDITIONS["disturbance"])
    (specs,) = d.values()
    assert list(d) == ["plant.torque_disturbance"] and [s["kind"] for s in specs] == ["pulse", "pulse"]
    f = signal(specs)
    assert f(0.79) == 0.0 and f(0.80) == cond.PULSE and f(0.819) == cond.PULSE and f(0.821) == 0.0
    assert f(1.81) == cond.PULSE
    assert cond.inputs(CONDITIONS["nominal"]) == {} and cond.transforms(CONDITIONS["nominal"]) == {}
    t = cond.transforms(CONDITIONS["gauge_bias_noise"])
    assert set(t) == {"DRC.strain_crank", "DRC.strain_follower"}
    crank = signal(t["DRC.strain_crank"])
    follower = signal(t["DRC.strain_follower"])
    draws = np.array([crank(k * 1e-3) for k in range(4000)])
    # bias plus white noise of the declared standard deviation, one draw per step, reproducible
    assert draws.mean() == pytest.approx(cond.GAUGE_BIAS, abs=4 * cond.GAUGE_NOISE / np.sqrt(4000))
    assert draws.std() == pytest.approx(cond.GAUGE_NOISE, rel=0.05)
    assert crank(0.0) == draws[0] and signal(t["DRC.strain_crank"])(0.002) == draws[2]
    # the two gauges' noise is independent
    other = np.array([follower(k * 1e-3) for k in range(4000)])
    assert abs(np.corrcoef(draws, other)[0, 1]) < 0.06


def test_residual_window_of_a_pulse_condition_starts_a_period_after_the_pulse():
    from drc_fmu.study.methods import first_mode_period
    from drc_fmu.study.runner import window_start

    common = window_start()
    assert window_start("nominal") == common == pytest.approx(1.7)
    last = max(s + d for s, d, _ in CONDITIONS["disturbance"].pulses)
    assert window_start("disturbance") == pytest.approx(last + first_mode_period())
    assert 0.13 < first_mode_period() < 0.14     # 46.3 rad/s, zeta 0.058
    assert window_start("initial_vibration") == common   # the kick is long over


def test_held_out_sets_are_disjoint_and_hold_the_goals_conditions():
    assert not set(cond.SELECTION) & set(cond.REPORT)
    for c in cond.MODEL_ERROR + cond.MODEL_ERROR_NOISY + ("initial_vibration", "disturbance", "gauge_noise",
                                                           "servo_-30", "servo_+30"):
        assert c in cond.REPORT
    assert set(cond.SELECTION) == {"nominal", "EI_-10", "EI_+10", "payload_10"}


@pytest.mark.parametrize("field, value, words", [
    ("ei_scale", -1.0, "ei_scale = -1.0 is outside the allowed range"),
    ("payload_mass", float("nan"), "payload_mass [kg] = nan must be a finite number"),
    ("gauge_noise", -1e-6, "gauge_noise [1] = -1e-06 is outside"),
    ("pulses", ((0.1, 0.0, 1.0),), "pulses[0].length [s] = 0.0 is outside the allowed range (0.0"),
    ("move", (("q_stop", 1.0),), "move key ('q_stop', 1.0) must be one of q_start, q_end, t_start"),
])
def test_a_bad_condition_is_refused_naming_the_field_and_range(field, value, words):
    with pytest.raises(ValueError, match="condition 'x'") as err:
        Condition("x", **{field: value})
    assert words in str(err.value)


STUDY = """
[study]
selection = ["nominal"]
report = ["heavy", "heavy_noisy", "kicked"]
t_grid = [0.6, 0.8]

[conditions.heavy]
payload_mass = 0.25
ei_scale = 0.9
move = {q_end = 0.5}

[conditions.heavy_noisy]
base = "heavy"
gauge_noise = 2e-6
seed = 3

[conditions.kicked]
kick = {start = 0.2, duration = 0.01, torque = 3.0}
pulses = [{start = 1.8, duration = 0.02, torque = 0.5}]

[methods]
open_loop = ["trapezoid", "si-band"]

[[methods.feedback]]
family = "drc-cycloidal"
gain_scale = [0.36, 0.72]
psi = [1e-3, 4.5e-3]
"""


@pytest.mark.slow   # designs the SI shaper
def test_a_study_file_becomes_a_study_of_plain_data(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(STUDY)
    s = load(path)
    assert s.selection == ("nominal",) and s.report == ("heavy", "heavy_noisy", "kicked")
    heavy, noisy, kicked = (s.conditions[n] for n in s.report)
    assert heavy.payload_mass == 0.25 and heavy.move == (("q_end", 0.5),)
    assert noisy.payload_mass == 0.25 and noisy.gauge_noise == 2e-6 and noisy.plant_only
    assert kicked.pulses == ((0.2, 0.01, 3.0), (1.8, 0.02, 0.5))
    assert len(s.feedback) == 4 and {m["family"] for m in s.feedback} == {"drc-cycloidal"}
    assert s.open_loop == ("trapezoid", "si-band") and s.t_grid == (0.6, 0.8)
    # the open-loop runs under the noisy condition are the heavy ones (the gauges only reach feedback)
    from drc_fmu.study import design
    pts = design.stage_one(s)
    assert {c.name for m, c in pts if m["family"] == "trapezoid"} == {"nominal", "heavy", "kicked"}


@pytest.mark.parametrize("edit, words", [
    (("payload_mass = 0.25", "payload_mas = 0.25"), "unknown key 'payload_mas' (did you mean 'payload_mass'?)"),
    (("ei_scale = 0.9", "ei_scale = -0.9"), "[conditions.heavy]: condition 'heavy': ei_scale = -0.9 is outside"),
    (('"si-band"]', '"si-bnad"]'), "'si-bnad' is not an open-loop family (did you mean 'si-band'?)"),
    (('report = ["heavy"', 'report = ["nominal", "heavy"'), "in both the selection and the report set"),
    (("start = 0.2, duration", "start = 0.495, duration"), "kick ends at 0.505 s, after the move starts at 0.5 s"),
    (('family = "drc-cycloidal"', 'family = "drc-cycloid"'), "(did you mean 'drc-cycloidal'?)"),
    (("t_grid = [0.6, 0.8]", "t_grid = [0.6, -0.8]"), "every planned duration must be > 0 s"),
])
def test_a_bad_study_file_is_refused_naming_file_key_and_range(tmp_path, edit, words):
    path = tmp_path / "bad.toml"
    path.write_text(STUDY.replace(*edit))
    with pytest.raises(StudyFileError) as err:
        load(path)
    assert words in str(err.value) and str(path) in str(err.value)


def test_a_study_file_that_is_not_toml_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[study\nselection = 1")
    with pytest.raises(StudyFileError, match="broken.toml: not valid TOML"):
        load(path)
    with pytest.raises(StudyFileError, match="cannot read the study file"):
        load(tmp_path / "missing.toml")


def test_the_goals_groups_must_be_held_out():
    data = {"study": {"selection": ["nominal", "EI_-20"], "report": ["EI_+20"], "groups": {"model": ["EI_-20"]}}}
    with pytest.raises(StudyFileError, match="'EI_-20' is not a report condition"):
        parse(data)


def test_correction_families_build_the_controllers_correction_on_the_named_plan():
    from drc_fmu.study.methods import drc_parameters, label, reference_block

    m = {"family": "corr-zvd", "t_motion": 0.6, "dq_gain_crank": 20.0}
    p = drc_parameters(m)
    assert p.dq_enabled and not p.drc_enabled and p.shaper == "zvd" and p.map_angle == "measured"
    assert list(p.array("dq_gain")[0]) == [20.0, 0.0]
    block, feedback, planner = reference_block(m)
    assert feedback and planner is None and "q_meas" in block.inputs and "dq" in block.outputs
    both = drc_parameters({"family": "drc+corr", "t_motion": 0.6, "gain_scale": 0.24, "psi": 4.5e-3,
                           "dq_gain_crank": 20.0})
    assert both.dq_enabled and both.drc_enabled and both.shaper == "none"
    assert label(m) == "corr-zvd T=0.60 crank=20"
    smooth = drc_parameters({"family": "corr-cycloidal", "t_motion": 0.7, "dq_gain_crank": 10.0, "dq_wp": 40.0})
    assert smooth.profile == "cycloidal" and smooth.t_motion == 0.7 and smooth.dq_wp == 40.0


@pytest.mark.slow   # designs the default study's robust shapers (linear programs)
def test_default_study_selects_every_feedback_family_on_the_selection_set_only():
    from drc_fmu.study import design

    s = design.default_study()
    one = design.stage_one(s)
    feedback_conditions = {c.name for m, c in one if m["family"] not in design.OPEN_LOOP}
    assert feedback_conditions == set(s.selection)
    families = {m["family"] for m in s.feedback}
    assert {"corr-cycloidal", "corr-zv", "corr-zvd", "drc+corr", "drc", "drc-cycloidal"} <= families
    fake = {f: {"method": next(m for m in s.feedback if m["family"] == f)} for f in families}
    two = design.stage_two(s, fake)
    assert {c.name for _, c in two} == set(s.report)


def _rec(family, label, condition, added, residual, peak=1e-4, t=0.6, **extra):
    r = {"family": family, "label": label, "condition": condition, "method": {"family": family, "t_motion": t},
         "error": None, "added_time": added, "peak_tau": 0.0, "arrived": True}
    for g in ("crank", "follower"):
        r[f"peak_{g}"], r[f"residual_rms_common_{g}"] = peak, residual
    return {**r, **extra}


def test_goal_figures_are_time_matched_factors_on_the_report_set():
    from drc_fmu.study import analysis

    records = []
    for c in ("EI_-20", "EI_+20"):
        records += [_rec("zvd", "zvd T=0.50", c, 0.0, 2e-6, t=0.5), _rec("zvd", "zvd T=0.70", c, 0.2, 4e-6, t=0.7),
                    _rec("trapezoid", "trapezoid T=0.50", c, 0.0, 9e-6, t=0.5),
                    _rec("trapezoid", "trapezoid T=0.70", c, 0.2, 9e-6, t=0.7)]
    # the method at 0.1 s added: zvd interpolates to 3 uE, the method leaves 1 uE: a factor of 3
    records += [_rec("corr-cycloidal", "corr", c, 0.1, 1e-6, peak=1.02e-4, peak_dq=3e-4) for c in ("EI_-20", "EI_+20")]
    g = analysis.goal_figures(records, "corr", {"model": ("EI_-20", "EI_+20"), "all": ("EI_-20", "EI_+20")})
    f = g["figures"]
    assert f["model_residual_crank"] == pytest.approx(3.0) and f["model_alternative_crank"] == "zvd"
    assert f["model_peak_ratio"] == pytest.approx(1.02)
    assert g["checks"]["model: residual RMS crank factor"][2] is True
    assert f["peak_dq"] == 3e-4 and f["failed"] == 0
    # a stalled run under any condition fails the 'every condition' check
    records[-1]["arrived"] = False
    g = analysis.goal_figures(records, "corr", {"model": ("EI_-20",), "all": ("EI_-20", "EI_+20")})
    assert g["checks"]["every condition: runs that failed or stalled"][2] is False
