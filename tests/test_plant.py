"""The plant (four-bar + servo + integrator): energy, convergence, Radau accuracy, linear vs nonlinear,
rest, step splitting, state save/restore and bad input."""

import dataclasses
import math

import numpy as np
import pytest

from drc_fmu.mechanics.fourbar import FourBar, FourBarParams
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS, PAPER_Q_E
from drc_fmu.plant.integrators import GeneralizedAlpha
from drc_fmu.control.motion import PAPER_MOVE, MotionLaw
from drc_fmu.plant.model import OUTPUTS, Plant, nonlinear_system, simulate
from drc_fmu.plant.reference import simulate_reference

GAUGES = ("strain_crank", "strain_follower", "strain_coupler")
PAPER_MESH = FourBarParams(elements=PAPER_ELEMENTS)


def test_energy_balance_of_the_free_undamped_four_bar():
    """No gravity, no damping, no servo: a spun crank keeps its energy (rel. drift < 1e-3 in 2 s).

    0.5 rad/s rather than 2: the linkage is non-Grashof and the crank would reach its toggle
    (|q| ~ 1.5 rad) within 2 s at 2 rad/s.
    """
    model = FourBar(params=FourBarParams(gravity=0.0, eta=0.0, lam=0.0))
    evaluate, tangent = nonlinear_system(model)
    n = model.n_elastic + 1
    x0, v0 = np.zeros(n), np.zeros(n)
    v0[-1] = 0.5
    integ = GeneralizedAlpha(evaluate, tangent, x0, v0, np.zeros(n))
    energy = lambda x, v: model.energy(x[-1], v[-1], x[:-1], v[:-1])
    e0 = energy(x0, v0)
    drift = 0.0
    for _ in range(2000):
        integ.step(1e-3, np.zeros(n))
        drift = max(drift, abs(energy(integ.x, integ.v) - e0) / e0)
    assert drift < 1e-3
    assert integ.x[-1] > 0.7  # it moved through the paper's working range


@pytest.mark.slow   # ~0.5 s: three transients at halved steps; out of the 10 s quick maths subset
def test_time_step_convergence_of_a_transient():
    """From static equilibrium, a smooth extra torque swings the linkage (servo off, so the crank root's
    own ~860 rad/s mode is free): the crank-angle error ratio is ~4 per halving of h once that mode is
    resolved (h <= 0.5 ms); the strain error falls at least as fast. Errors against h = 1 ms / 64."""
    model = FourBar()
    evaluate, tangent = nonlinear_system(model)
    u_static, holding = model.static_equilibrium(0.2)
    x0 = np.append(u_static, 0.2)
    n = x0.size
    torque = lambda t: holding + 0.4 * np.sin(15.0 * t) ** 2

    def run(h):
        load = np.zeros(n)
        load[-1] = torque(0.0)
        integ = GeneralizedAlpha(evaluate, tangent, x0, np.zeros(n), load, tol=1e-14)
        for k in range(int(round(0.1 / h))):
            load[-1] = torque((k + 1) * h)
            integ.step(h, load)
        return integ.x[-1], model.strains(integ.x[-1], integ.x[:-1])[0]

    fine = run(1e-3 / 64)
    runs = [run(h) for h in (5e-4, 2.5e-4, 1.25e-4)]
    q_errors = np.array([abs(r[0] - fine[0]) for r in runs])
    strain_errors = np.array([abs(r[1] - fine[1]) for r in runs])
    q_ratios = q_errors[:-1] / q_errors[1:]
    assert np.all((q_ratios > 3.5) & (q_ratios < 4.8)), (q_errors, q_ratios)
    assert np.all(strain_errors[:-1] / strain_errors[1:] > 3.5), strain_errors


def test_violent_release_is_survived_by_step_halving():
    """Servo off: the holding torque vanishes at t = 0 and the light crank root whips (~6e3 rad/s^2)."""
    plant = Plant(servo=False, h=2e-3, q0=0.2)
    for k in range(60):
        plant.step(k * 2e-3, 2e-3, {"q_ref": 0.2})
    assert np.isfinite(plant.crank[0]) and plant.crank[0] < 0.2  # it fell, and the run completed


@pytest.mark.parametrize("model", ["nonlinear", "linear"])
def test_holds_still_at_a_constant_reference(model):
    plant = Plant(model, q0=0.2)
    start = plant.output()
    record = simulate(plant, 0.2, 1.0)
    for gauge in GAUGES:
        assert np.abs(record[gauge] - start[gauge]).max() < 1e-9, gauge
    assert np.abs(record["q"] - 0.2).max() < 1e-9
    assert np.abs(record["motor_torque"] - start["motor_torque"]).max() < 1e-6


@pytest.fixture(scope="module")
def maneuver():
    """The paper's rest-to-rest motion (`PAPER_MOVE`), started at t = 0.05 s instead of its own start
    (the plant rests in equilibrium before, so only the idle time is cut)."""
    law = dataclasses.replace(PAPER_MOVE, t_start=0.05)
    reference = lambda t: law.at(t)[0]
    t_end = 0.78  # past the follower's peak after the stop
    return reference, t_end, simulate(Plant("nonlinear", params=PAPER_MESH), reference, t_end)


@pytest.mark.slow   # ~6 s: the Radau reference (implicit, 16 DOFs + drive) is the expensive part
def test_peak_strains_within_one_percent_of_radau(maneuver):
    """The integrator against Radau on the same model: on the paper's e = 15 mesh, where Radau is
    affordable (20 s on the finer default mesh against 3 s here); the mesh does not enter the comparison.

    Radau at rtol 1e-5 and 1e5 x the default absolute tolerances (4.4x cheaper than rtol 1e-9 and
    100 x): against that tighter solution, measured on this maneuver, every compared peak agrees
    to 3e-5 relative and q to 2.4e-8 rad, over 300x inside the tolerances asserted here (1e-2,
    2e-4 rad), so the reference's own error does not weaken the check. The step count is set by
    the absolute tolerance on the elastic coordinates, hence the scale.
    """
    reference, t_end, plant = maneuver
    radau = simulate_reference(reference, t_end, params=PAPER_MESH, rtol=1e-5, atol_scale=1e5)
    for gauge in GAUGES:
        peak = np.abs(plant[gauge]).max()
        peak_dynamic = np.abs(plant[gauge] - plant[gauge][0]).max()
        ref_peak = np.abs(radau[gauge]).max()
        ref_dynamic = np.abs(radau[gauge] - radau[gauge][0]).max()
        assert peak == pytest.approx(ref_peak, rel=1e-2), gauge
        assert peak_dynamic == pytest.approx(ref_dynamic, rel=1e-2), gauge
    assert np.abs(plant["q"] - radau["q"]).max() < 2e-4


def test_linear_and_nonlinear_agree_for_a_small_motion_near_q_e():
    law = MotionLaw(q_start=PAPER_Q_E, q_end=PAPER_Q_E + 0.02, t_start=0.02, t_motion=0.2)
    reference = lambda t: law.at(t)[0]
    runs = {m: simulate(Plant(m, q0=PAPER_Q_E), reference, 0.4) for m in ("nonlinear", "linear")}
    for gauge in GAUGES:
        a, b = runs["nonlinear"][gauge], runs["linear"][gauge]
        dynamic = np.abs(a - a[0]).max()
        assert abs(a[0] - b[0]) < 1e-3 * abs(a[0]), gauge  # same static strain at q_e
        assert np.abs(a - b).max() < 0.05 * dynamic, gauge
    assert np.abs(runs["nonlinear"]["q"] - runs["linear"]["q"]).max() < 1e-4


def test_starts_in_static_equilibrium_with_the_holding_torque():
    model = FourBar()
    u_static, holding = model.static_equilibrium(0.1)
    plant = Plant(q0=0.1)
    assert plant.output()["motor_torque"] == pytest.approx(holding)
    assert [plant.output()[g] for g in GAUGES] == pytest.approx(list(model.strains(0.1, u_static)))
    assert plant.output()["follower_angle"] == pytest.approx(model.kinematics(0.1).phi[2])


def test_long_step_is_split_and_state_restores_exactly():
    law = MotionLaw(t_start=0.0, t_motion=0.3)
    a, b = Plant(), Plant()
    for k in range(10):  # one 4 ms step == four 1 ms steps with the reference ramped across them
        t = 4e-3 * k
        out_a = a.step(t, 4e-3, {"q_ref": law.at(t + 4e-3)[0]})
        for j in range(4):
            ref_j = law.at(t)[0] + (law.at(t + 4e-3)[0] - law.at(t)[0]) * (j + 1) / 4
            out_b = b.step(t + j * 1e-3, 1e-3, {"q_ref": ref_j})
    assert [out_a[name] for name in OUTPUTS] == pytest.approx([out_b[name] for name in OUTPUTS], abs=1e-12)
    saved = a.get_state()
    run = lambda: [a.step(0.04 + k * 1e-3, 1e-3, {"q_ref": law.at(0.041 + k * 1e-3)[0]})["strain_crank"] for k in range(30)]
    first = run()
    a.set_state(saved)
    assert first == run()


@pytest.mark.parametrize("call, match", [
    (lambda p: p.step(0.0, 1e-3, {"q_ref": math.nan}), "q_ref"),
    (lambda p: p.step(0.0, 1e-3, {"q_ref": 0.0, "torque_disturbance": math.inf}), "torque_disturbance"),
    (lambda p: p.step(0.0, 0.0, {"q_ref": 0.0}), "dt"),
    (lambda p: p.step(0.0, -1e-3, {}), "dt"),
])
def test_bad_step_input_is_named(call, match):
    with pytest.raises(ValueError, match=match):
        call(Plant("linear"))


@pytest.mark.parametrize("kwargs, match", [
    (dict(model="rigid"), "model"), (dict(h=0.0), "integration_step"), (dict(q0=math.nan), "q0"),
    (dict(params=FourBarParams(mass_B=-1.0)), "mass_B"), (dict(params=FourBarParams(EI=-2.0)), "EI"),
    (dict(params=FourBarParams(coupler=0.1)), "assemble"),
])
def test_bad_construction_is_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Plant(**kwargs)
