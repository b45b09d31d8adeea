"""The reference correction dq and the strain maps it reads (Python reference implementation)."""

import dataclasses
import math

import numpy as np
import pytest

from drc_fmu.control.correction import ReferenceCorrection, frequency_response, state_space
from drc_fmu.control.design import load_maps, parameter_set
from drc_fmu.control.drc import BuiltinPlan, DelayedReferenceControl
from drc_fmu.control.parameters import DRCParameters
from drc_fmu.control.shapers import plan_shaper, residual_vibration
from drc_fmu.control.strain_maps import StrainMaps, four_bar_maps, modal_maps, quasi_static_strain

H = 1e-3


def corrector(**kw):
    args = dict(gains=[[1.0]], wp=35.0, zp=0.7, wh=10.0, dq_max=1.0, dq_rate_max=1e3, dq_fade=0.0, h=H)
    args.update(kw)
    return ReferenceCorrection(**args)


# ------------------------------------------------------------------ maps
def test_stored_maps_are_the_current_plant_models():
    stored, live = load_maps(), four_bar_maps()
    assert (stored.x_low, stored.x_high, stored.points) == (live.x_low, live.x_high, live.points)
    for name in ("static", "accel", "speed2"):
        np.testing.assert_allclose(getattr(stored, name), getattr(live, name), rtol=1e-9, atol=1e-15)


def test_maps_reproduce_the_models_quasi_static_strain_between_grid_points():
    from drc_fmu.mechanics.fourbar import FourBar

    maps, model = load_maps(), FourBar()
    # the paper's postures and beyond; the paper move peaks at 8.7 rad/s^2 and 1.75 rad/s. The static
    # strain is exact up to the interpolation; the rates are the loaded structure's first-order ones,
    # and the links' geometric stiffness makes the strain nonlinear in the loads: 0.23 ue at most here
    # (0.2 % of the inertial strain), hence the wider bound in motion
    for q in np.linspace(-1.5, 2.0, 23) + 0.0123:
        truth = quasi_static_strain(model, q, 10.0, 2.0)
        assert np.max(np.abs(maps.quasi_static(q, (10.0,), (2.0,)) - truth)) < 0.3e-6
        assert np.max(np.abs(maps.quasi_static(q, (0.0,), (0.0,)) - quasi_static_strain(model, q))) < 0.1e-6
    # on a grid point the static table is the model itself, and the rates are its derivatives in the loads
    # (a load of 0.01 leaves 1e-6 of nonlinearity; the loaded structure's rates differ from the unloaded
    # one's by ~0.3 %, so the bound tells them apart)
    q = maps.x_low + 100 * maps.spacing
    rest = quasi_static_strain(model, q)
    np.testing.assert_allclose(maps.quasi_static(q, (0.0,), (0.0,)), rest, rtol=1e-9, atol=1e-15)
    for qdd, qd in ((1.0, 0.0), (0.0, 1.0)):
        rate = (quasi_static_strain(model, q, 1e-2 * qdd, 0.1 * qd) - rest) / 1e-2
        table = np.asarray(maps.quasi_static(q, (qdd,), (qd,))) - np.asarray(maps.quasi_static(q, (0.0,), (0.0,)))
        np.testing.assert_allclose(table, rate, rtol=1e-5)


def test_maps_hold_their_end_values_outside_the_grid_and_refuse_bad_tables():
    maps = StrainMaps(0.0, 1.0, [[1.0], [3.0]], [[[0.5]], [[1.5]]], [[[0.0]], [[0.0]]])
    assert maps.quasi_static(0.25, (0.0,), (0.0,)) == [1.5]
    assert maps.quasi_static(-5.0, (2.0,), (0.0,)) == [2.0] and maps.quasi_static(9.0, (2.0,), (0.0,)) == [6.0]
    with pytest.raises(ValueError, match="increasing"):
        StrainMaps(1.0, 1.0, [[1.0], [3.0]], [[[0.5]], [[1.5]]], [[[0.0]], [[0.0]]])
    with pytest.raises(ValueError, match="non-finite"):
        StrainMaps(0.0, 0.0, [[math.nan]], [[[0.5]]], [[[0.0]]])


def test_modal_maps_are_the_static_response_to_acceleration():
    M = np.array([[0.2, 0.0], [0.1, -0.3], [0.0, 0.05]])
    w = np.array([6.0, 11.0, 19.0]) * 2 * np.pi
    S = np.array([[1.0, 0.2, 0.0], [0.5, 1.0, 0.1], [0.0, 0.3, 1.0]]) * 1e-3
    maps = modal_maps(M, w, S)
    qdd = (2.0, -1.0)
    u = -(M @ qdd) / w ** 2                 # w^2 u = -M_ER qdd at rest
    np.testing.assert_allclose(maps.quasi_static(0.3, qdd, (5.0, 5.0)), S @ u, rtol=1e-14)


# ------------------------------------------------------------------ the filter
def test_the_digital_filter_follows_its_continuous_design():
    A, B, C, D = state_space(35.0, 0.7, 10.0)
    for w in (5.0, 20.0, 35.0, 60.0, 150.0):
        ss = (C @ np.linalg.solve(1j * w * np.eye(4) - A, B) + D)[0, 0]
        assert ss == pytest.approx(frequency_response(w, 35.0, 0.7, 10.0), rel=1e-12)
        c = corrector()
        t = np.arange(int(40 / H)) * H
        out = []
        for tk in t:
            c.sample([0.1 * math.sin(w * tk)], 1.0)         # inside the cap of 1 rad
            out.append(c.dq[0] / 0.1)
        tail = t > 20.0
        # dq_n+1 is the filter's answer to the input over [t_n, t_n+1]: one sample late
        basis = np.column_stack([np.sin(w * (t[tail] + H)), np.cos(w * (t[tail] + H))])
        coef = np.linalg.lstsq(basis, np.array(out)[tail], rcond=None)[0]
        measured = complex(coef[0], coef[1])
        expected = frequency_response(w, 35.0, 0.7, 10.0) * np.exp(-1j * w * H)
        assert abs(measured - expected) < 0.01 * abs(expected) + 1e-9, w


def test_phase_lead_at_the_filter_peak_and_zero_mean():
    r = frequency_response(35.0, 35.0, 0.7, 10.0)
    assert abs(r) == pytest.approx((35.0 ** 2 / (35.0 ** 2 + 100.0)), rel=1e-12)   # |s/(s+wh)|^2 at wp
    assert 90.0 < math.degrees(np.angle(r)) < 125.0
    c = corrector()
    for _ in range(2000):
        c.sample([3e-4], 1.0)                # a constant strain error leaves no dq, from the start on
        assert c.dq == [0.0]


def test_cap_rate_limit_and_no_windup():
    def run(dq_max, dq_rate_max):
        c = corrector(gains=[[100.0]], dq_max=dq_max, dq_rate_max=dq_rate_max)
        out = []
        for k in range(3000):
            c.sample([1e-3 * math.sin(35.0 * k * H) if k < 1500 else 0.0], 1.0)
            out.append(c.dq[0])
        return np.array(out)

    capped, linear = run(5e-4, 0.05), run(10.0, 1e6)
    assert np.max(np.abs(capped)) == pytest.approx(5e-4) and np.max(np.abs(linear)) > 0.05
    assert np.max(np.abs(np.diff(capped))) <= 0.05 * H * (1 + 1e-12)
    # no windup: where the rate limit does not bind, dq is the linear filter's output clipped,
    # so it leaves the cap on the first sample the demand is back inside
    free = np.abs(np.diff(np.clip(linear, -5e-4, 5e-4))) < 0.05 * H
    clipped = np.clip(linear, -5e-4, 5e-4)
    np.testing.assert_allclose(capped[1:][free & (np.abs(capped[:-1] - clipped[:-1]) == 0.0)],
                               clipped[1:][free & (np.abs(capped[:-1] - clipped[:-1]) == 0.0)], rtol=0, atol=1e-18)
    inside = np.nonzero(np.abs(linear) < 5e-4)[0]
    assert np.all(capped[inside[inside > 2000]] == linear[inside[inside > 2000]])


def test_fade_in_from_the_start_and_the_gate_fades_out_and_in():
    c = corrector(dq_max=1e-3, dq_fade=0.1)
    authority = []
    for k in range(600):
        c.sample([0.0], 0.0 if 200 <= k < 400 else 1.0)
        authority.append(c.authority)
    a = np.array(authority)
    assert a[0] == pytest.approx(0.01) and a[99] == pytest.approx(1.0) and a[150] == 1.0
    assert a[299] == pytest.approx(0.0, abs=1e-12) and a[499] == pytest.approx(1.0)
    assert np.max(np.abs(np.diff(a))) <= 0.01 + 1e-12


# ------------------------------------------------------------------ the controller
def corrected(**kw):
    fields = dict(dq_enabled=True, dq_gain=np.array([[20.0, 0.0]]))
    fields.update(kw)
    return parameter_set("b", **fields)


def test_the_correction_adds_to_the_reference_and_qd_ref_stays_its_derivative():
    c = DelayedReferenceControl(corrected(drc_enabled=False))
    qd, dq = [], []
    for k in range(2500):
        t = k * H
        out = c.step(t, H, {"strain_crank": 2.3e-4 + 3e-5 * math.sin(46.0 * t), "strain_follower": -1.5e-5})
        plan = c.plan.at(out["l"])[0][0]
        assert out["q_ref"] == plan + out["dq"]
        qd.append(out["qd_ref"] - out["beta"])         # the DRC is off: dl/dt = 1
        dq.append(out["dq"])
    assert 1e-4 < np.max(np.abs(dq)) <= 5e-4
    # the correction's part of qd_ref is the slope of dq over the sample that just ended
    np.testing.assert_allclose(np.array(qd)[1:], np.diff(dq) / H, rtol=1e-9, atol=1e-12)


def test_zero_strain_error_keeps_dq_at_zero_and_the_paper_law_unchanged():
    params = corrected()
    c, paper = DelayedReferenceControl(params), DelayedReferenceControl(parameter_set("b"))
    maps = params.maps
    for k in range(1800):
        t = k * H
        # the gauges read exactly the maps' static + quasi-static strain of the reference
        l = t - c._tau
        expected = maps.quasi_static(c.plan.at(l)[0][0], c.plan.accel(l), c.plan.at(l)[1])
        inputs = {"strain_crank": expected[0], "strain_follower": expected[1]}
        out, ref = c.step(t, H, inputs), paper.step(t, H, inputs)
        assert out["dq"] == 0.0 and out["tau"] == ref["tau"] and out["q_ref"] == ref["q_ref"]
        assert abs(out["strain_dyn_crank"]) < 1e-18


@pytest.mark.parametrize("field, value, text", [
    ("dq_max", 0.0, "dq_max = 0.0 rad rejected: must be in (0, 0.1]"),
    ("dq_max", -1e-3, "dq_max = -0.001 rad rejected"),
    ("dq_rate_max", 0.0, "dq_rate_max = 0.0 rad/s rejected: must be in (0, inf)"),
    ("dq_wp", 4000.0, "dq_wp = 4000.0 rad/s rejected: must be below the Nyquist frequency pi / sample_period "
                      "= 3141.59 rad/s"),
    ("dq_wh", 0.0, "dq_wh = 0.0 rad/s rejected: must be in (0, inf)"),
    ("dq_zp", -0.1, "dq_zp = -0.1 rejected: must be in (0, inf)"),
    ("psi", 0.0, "psi = 0.0 rejected: must be in (0, inf)"),
    ("q_end", 3.0, "q_end = 3.0 rad rejected: must be in [-2.57, 2.57], the posture range of the mechanism"),
    ("shaper_zeta", 1.0, "shaper_zeta = 1.0 rejected: must be in [0, 1)"),
    ("map_angle", "encoder", "map_angle = 'encoder' rejected: must be one of 'reference', 'measured'"),
])
def test_bad_correction_and_plan_values_are_refused_naming_variable_value_and_range(field, value, text):
    with pytest.raises(ValueError) as info:
        DelayedReferenceControl(corrected(**{field: value}))
    assert text in str(info.value)


def test_the_measured_angle_is_read_only_when_asked_for():
    c = DelayedReferenceControl(corrected(map_angle="measured"))
    with pytest.raises(KeyError, match="q_meas"):
        c.step(0.0, H, {"strain_crank": 2e-4, "strain_follower": 0.0})
    with pytest.raises(ValueError, match="q_meas = nan rad rejected"):
        c.step(0.0, H, {"strain_crank": 2e-4, "strain_follower": 0.0, "q_meas": math.nan})
    with pytest.raises(ValueError, match=r"dq_gate = 2.0 rejected: must be in \[0, 1\]"):
        c.step(0.0, H, {"strain_crank": 2e-4, "strain_follower": 0.0, "q_meas": 0.0, "dq_gate": 2.0})
    out = c.step(0.0, H, {"strain_crank": 2e-4, "strain_follower": 0.0, "q_meas": 0.0})
    assert out["strain_dyn_crank"] == pytest.approx(2e-4 - load_maps().quasi_static(0.0, (0.0,), (0.0,))[0])


def test_state_rollback_replays_the_correction_bit_exactly():
    c = DelayedReferenceControl(corrected())
    rng = np.random.default_rng(5)
    strains = 2.2e-4 + rng.normal(0.0, 2e-5, (900, 2))
    for k in range(400):
        c.step(k * H, H, {"strain_crank": strains[k, 0], "strain_follower": strains[k, 1]})
    saved = c.get_state()
    first = [c.step(k * H, H, {"strain_crank": strains[k, 0], "strain_follower": strains[k, 1]})
             for k in range(400, 900)]
    c.set_state(saved)
    again = [c.step(k * H, H, {"strain_crank": strains[k, 0], "strain_follower": strains[k, 1]})
             for k in range(400, 900)]
    assert first == again and any(o["dq"] != 0.0 for o in first)


def test_outputs_do_not_depend_on_the_communication_step_with_the_correction_on():
    def run(h):
        c = DelayedReferenceControl(corrected(shaper="zv"))
        out = {}
        for k in range(int(round(1.5 / h))):
            t = k * h
            o = c.step(t, h, {"strain_crank": 2.5e-4, "strain_follower": 0.0})   # the same at every sample
            out[round(t + h, 9)] = o
        return out

    fine, coarse = run(1e-3), run(5e-3)
    for t, o in coarse.items():
        assert o == fine[t]


# ------------------------------------------------------------------ shaped plans
@pytest.mark.parametrize("name", ["zv", "zvd", "ei"])
def test_shaped_built_in_plan_is_the_law_convolved_with_the_shaper(name):
    params = DRCParameters(shaper=name, shaper_omega=46.3, shaper_zeta=0.058)
    plan, shaper = BuiltinPlan(params), plan_shaper(name, 46.3, 0.058)
    law = params.motion_law()
    assert plan.t_end == law.t_end + shaper.duration
    for l in np.linspace(0.4, plan.t_end + 0.1, 97):
        q, beta = plan.at(l)
        expect = sum(a * law.position(l - t) for a, t in zip(shaper.amplitudes, shaper.times))
        assert q[0] == pytest.approx(float(expect), abs=1e-15)
        d = 1e-6
        assert beta[0] == pytest.approx((plan.at(l + d)[0][0] - plan.at(l - d)[0][0]) / (2 * d), abs=1e-6)
    assert plan.at(plan.t_end)[0] == [0.7]
    assert residual_vibration(shaper, 46.3, 0.058) < (1e-12 if name != "ei" else 0.05)


# ------------------------------------------------------------------ closed loop
@pytest.mark.slow
def test_the_correction_damps_the_nominal_plant_after_the_move_and_respects_its_cap():
    from drc_fmu.closed_loop import simulate
    from drc_fmu.plant.model import Plant

    base = parameter_set("b", profile="cycloidal", t_motion=0.7, drc_enabled=False)
    envelope = {}
    for name, params in {"plain": base, "corrected": dataclasses.replace(
            base, dq_enabled=True, dq_gain=np.array([[20.0, 0.0]]))}.items():
        res = simulate(params, Plant(), stop_time=2.2)
        t, crank = res["time"], res["plant.strain_crank"]
        rest = crank - np.mean(crank[t >= 2.1])
        envelope[name] = np.max(np.abs(rest[(t >= 1.6) & (t < 2.0)]))
        assert np.max(np.abs(res["DRC.dq"])) <= params.dq_max
    assert envelope["corrected"] < envelope["plain"] / 10.0
