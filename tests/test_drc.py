"""DRC core: the law of eq. (16), its RK4 discretization, and the sample-grid semantics."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drc_fmu.control.drc import DelayedReferenceControl, DRCParameters, gain, gain_peak, simulate

E = 15
RNG = np.random.default_rng(7)
M_ER = RNG.normal(0.0, 0.05, E)          # a generic coupling vector [kg m]


def params(M=M_ER, Omega=None, k_crank=-2.0, k_follower=-1.5, **kw):
    """The paper's structure (r = 1, gauges crank and follower) on a generic coupling vector."""
    return DRCParameters.from_model(M, (k_crank, k_follower), Omega=Omega, **kw)


def step(c, t, h, eps):
    return c.step(t, h, {"strain_crank": eps[0], "strain_follower": eps[1]})


def run(p, h, n_steps, strain_fn, t0=0.0):
    c = DelayedReferenceControl(p, t0)
    times = t0 + np.arange(n_steps + 1) * h
    strains = np.array([strain_fn(t) for t in times[:-1]]).reshape(n_steps, 2)
    return times, simulate(c, times, strains), c


def test_zero_strain_keeps_tau_exactly_zero_and_q_ref_is_the_plan():
    for profile in ("trapezoidal", "poly345", "cycloidal"):
        p = params(profile=profile)
        times, out, c = run(p, 1e-3, 2000, lambda t: (0.0, 0.0))
        assert np.all(out[:, 2] == 0.0)
        np.testing.assert_array_equal(out[:, 0], [c.motion.at(t)[0] for t in times])
        np.testing.assert_array_equal(out[:, 3], times)


def test_no_delay_before_the_motion_starts_whatever_the_strain():
    p = params(t_start=0.5)
    times, out, _ = run(p, 1e-3, 800, lambda t: (RNG.normal(0, 1e-3), RNG.normal(0, 1e-3)))
    before = times <= 0.5 + 1e-12
    assert np.all(out[before, 2] == 0.0) and np.all(out[before, 4] == 0.0)
    assert np.any(out[~before, 2] != 0.0)       # and the strain does act once beta > 0


@pytest.mark.parametrize("I_cut", [0.15, 5.0])
def test_closed_form_for_constant_strain_in_the_cruise_phase(I_cut):
    # Cruise of the default trapezoid: l in [0.7, 0.9] s, beta = 0.7 / (0.4 s).
    p = params(I_cut=I_cut)
    eps = (3e-4, -1e-4)
    c = DelayedReferenceControl(p)
    beta = c.motion.velocity_at(0.8)
    K = gain(beta, c.A[0], c.C[0][0], c.psi)
    rate = -float(K @ eps)                    # constant while beta is
    k_scale = 0.4 / rate                      # make -K eps = 0.4 s/s: tau reaches ~0.06 s
    p = params(I_cut=I_cut, k_crank=-2.0 * k_scale, k_follower=-1.5 * k_scale)
    t0 = 0.7
    times, out, c = run(p, 1e-3, 150, lambda t: eps, t0=t0)
    assert np.all((out[:, 3] >= 0.7) & (out[:, 3] <= 0.9))      # l stayed in the cruise
    exact = 0.4 * (1.0 - np.exp(-I_cut * (times - t0))) / I_cut
    # RK4 on this linear ODE errs by ~(I_cut h)^5 / 120 per step: far below 1e-10
    np.testing.assert_allclose(out[:, 2], exact, rtol=1e-10, atol=1e-15)
    assert out[-1, 2] > 0.04


def test_rk4_converges_at_fourth_order_to_the_ode_solution():
    p_kw = dict(profile="cycloidal", t_start=0.1, t_motion=0.3, I_cut=2.0)
    eps = (4e-4, 2e-4)
    c = DelayedReferenceControl(params(**p_kw))

    def rhs(t, y):
        return [c.tau_rate(t, y[0], (c.A[0][0] * eps[0] + c.A[0][1] * eps[1],))]

    # make the delay large (peak ~0.1 s) so that discretization errors are well above round-off
    scale = 0.1 / np.max(np.abs(solve_ivp(rhs, (0, 0.6), [0.0], max_step=1e-3).y))
    p_kw.update(k_crank=-2.0 * scale, k_follower=-1.5 * scale)
    c = DelayedReferenceControl(params(**p_kw))
    ref = solve_ivp(rhs, (0, 0.6), [0.0], method="DOP853", rtol=1e-13, atol=1e-16,
                    dense_output=True, max_step=2e-3).sol
    errors = []
    for h in (2e-3, 1e-3, 0.5e-3):
        p = params(sample_period=h, **p_kw)
        n = int(round(0.6 / h))
        times, out, _ = run(p, h, n, lambda t: eps)
        errors.append(np.max(np.abs(out[:, 2] - ref(times)[0])))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert errors[1] < 1e-6
    print("RK4 errors", errors, "ratios", ratios)
    assert all(14.0 < r < 20.0 for r in ratios), (errors, ratios)    # 2^4 = 16


def _blocks(t):
    # piecewise constant over 0.37 s blocks: every step size below has a boundary there
    k = int(math.floor(t / 0.37 + 1e-9))
    return (2e-4 * math.sin(1.0 + 2.3 * k), -1e-4 * math.cos(0.5 + 1.7 * k))


def test_outputs_do_not_depend_on_the_communication_step():
    p = params(k_crank=-40.0, k_follower=-30.0)
    _, ref, _ = run(p, 1e-3, 2960, _blocks)
    for h in (0.25e-3, 10e-3, 3.7e-3):
        n = int(round(2.96 / h))
        times, out, _ = run(p, h, n, _blocks)
        instant = np.floor(times / 1e-3 + 1e-6).astype(int)    # last sample instant <= t
        np.testing.assert_array_equal(out, ref[instant], err_msg=f"h = {h}")
    assert np.max(np.abs(ref[:, 2])) > 1e-3


def test_quarter_millisecond_steps_sample_a_smooth_signal_like_one_millisecond_steps():
    p = params()
    sig = lambda t: (3e-4 * math.sin(60 * t), 2e-4 * math.cos(45 * t))
    _, ref, _ = run(p, 1e-3, 1500, sig)
    _, out, _ = run(p, 0.25e-3, 6000, sig)
    np.testing.assert_array_equal(out[::4], ref)


def test_q_ref_reaches_exactly_q_end_and_stays():
    p = params(k_crank=-80.0, k_follower=-60.0)
    sig = lambda t: (3e-4 * math.sin(70 * t) * math.exp(-t), 1e-4 * math.cos(70 * t))
    times, out, c = run(p, 1e-3, 4000, sig)
    assert np.max(np.abs(out[:, 2])) > 0.01
    done = out[:, 3] >= c.motion.t_end
    assert done[-1] and np.all(done[np.argmax(done):])    # l keeps beyond the end once there
    assert np.all(out[done, 0] == 0.7) and np.all(out[done, 1] == 0.0)


def test_drc_disabled_passes_the_plan_through():
    p = params(drc_enabled=False, k_crank=-1e3)
    times, out, c = run(p, 1e-3, 1500, lambda t: (1e-3, -1e-3))
    assert np.all(out[:, 2] == 0.0)
    np.testing.assert_array_equal(out[:, :2], [c.motion.at(t) for t in times])


def test_qd_ref_is_the_time_derivative_of_q_ref():
    # Constant strain: a varying one is held per sample, so dl/dt jumps at the instants
    # and qd_ref (the left limit at t_n, no feed-through) is not a smooth derivative.
    p = params(k_crank=-40.0, k_follower=-30.0, profile="poly345")
    sig = lambda t: (3e-4, 1e-4)
    times, out, _ = run(p, 1e-3, 1500, sig)
    # the backward difference is the derivative at the interval's midpoint to O(h^2)
    fd = np.diff(out[:, 0]) / 1e-3
    mid = 0.5 * (out[1:, 1] + out[:-1, 1])
    assert np.max(np.abs(out[:, 2])) > 0.005
    np.testing.assert_allclose(fd, mid, atol=2e-5 * np.max(np.abs(out[:, 1])))


def test_tau_respects_the_gain_bound_and_the_bound_is_attained():
    # Worst case: a long cruise at the beta that maximizes |K|, strains of the sign
    # that add up, held at their bound: tau -> |K|max |eps|max / I_cut.
    p = params(k_crank=0.5, k_follower=-0.4, I_cut=0.5)
    c = DelayedReferenceControl(p)
    beta_star = math.sqrt(c.psi / c.C[0][0])
    p = params(k_crank=0.5, k_follower=-0.4, I_cut=0.5, t_start=0.0, t_motion=12.0,
               accel_fraction=0.05, q_end=beta_star * 0.95 * 12.0)
    eps = (-1e-3 * np.sign(c.A[0][0]), -1e-3 * np.sign(c.A[0][1]))
    times, out, c = run(p, 1e-3, 12000, lambda t: eps)
    assert c.motion.velocity_at(6.0) == pytest.approx(beta_star, rel=1e-12)
    bound = c.tau_bound([1e-3, 1e-3])
    assert 0.95 * bound < np.max(np.abs(out[:, 2])) <= bound


def test_gain_peak_is_the_maximum_over_beta():
    c = DelayedReferenceControl(params(k_crank=2.0, k_follower=-1.0))
    a, m2, psi = c.A[0], c.C[0][0], 1e-4
    betas = np.linspace(-5, 5, 200001)
    K = np.abs(gain(betas, a, m2, psi))
    np.testing.assert_allclose(K.max(axis=0), gain_peak(a, m2, psi), rtol=1e-6)
    np.testing.assert_allclose(np.abs(gain(0.01, a, m2, psi)), gain_peak(a, m2, psi, 0.01), rtol=1e-12)
    assert np.all(gain(0.0, a, m2, 0.0) == 0.0)


def test_state_rollback_replays_bit_exactly():
    p = params(k_crank=-40.0)
    c = DelayedReferenceControl(p)
    sig = lambda t: (3e-4 * math.sin(70 * t), -2e-4)
    for k in range(700):
        step(c, k * 3.7e-4, 3.7e-4, sig(k * 3.7e-4))
    saved = c.get_state()
    first = [step(c, k * 3.7e-4, 3.7e-4, sig(k * 3.7e-4)) for k in range(700, 2500)]
    c.set_state(saved)
    again = [step(c, k * 3.7e-4, 3.7e-4, sig(k * 3.7e-4)) for k in range(700, 2500)]
    assert first == again and first[-1]["tau"] != 0.0


@pytest.mark.parametrize("kw, name", [
    (dict(psi=-1e-6), "psi"), (dict(I_cut=-0.1), "I_cut"), (dict(t_motion=0.0), "t_motion"),
    (dict(accel_fraction=0.0), "accel_fraction"), (dict(accel_fraction=0.7), "accel_fraction"),
    (dict(q_end=0.0), "q_end"), (dict(sample_period=0.0), "sample_period"),
    (dict(sample_period=-1e-3), "sample_period"), (dict(profile="sine"), "profile"),
    (dict(k_crank=math.nan), "k_crank"), (dict(k_follower=math.inf), "k_follower"),
    (dict(Omega=-np.ones(E)), "C"),
])
def test_bad_parameters_raise_value_error_naming_them(kw, name):
    with pytest.raises(ValueError, match=name):
        DelayedReferenceControl(params(**kw))


def test_hold_position_is_fine_without_drc():
    c = DelayedReferenceControl(params(q_end=0.0, drc_enabled=False))
    assert step(c, 0.0, 1e-3, (1e-3, 1e-3))["q_ref"] == 0.0


@pytest.mark.parametrize("bad, name", [((math.nan, 0.0), "strain_crank"),
                                       ((0.0, math.inf), "strain_follower"),
                                       ((0.0, 0.02), r"strain_follower = 0.02 rejected: must be in \[-0.01, 0.01\]")])
def test_non_finite_strain_raises_and_leaves_the_state_alone(bad, name):
    c = DelayedReferenceControl(params())
    step(c, 0.0, 0.6, (1e-4, 1e-4))
    before = c.get_state()
    with pytest.raises(ValueError, match=name):
        step(c, 0.6, 1e-3, bad)
    assert c.get_state() == before


# ------------------------------------------------------------- any r, n
def two_joint(q_end=(0.7, -0.4), **kw):
    rng = np.random.default_rng(11)
    M = rng.normal(0.0, 0.05, (E, 2))
    return DRCParameters.from_model(M, (-20.0, 15.0, 5.0), G_dir=rng.normal(0.0, 1.0, (E, 3)),
                                    gauges=("a", "b", "c"), actuators=("x", "y"), q_start=(0.0, 0.1),
                                    q_end=q_end, **kw)


def test_a_joint_that_does_not_move_leaves_the_law_of_the_others():
    """r = 2 with joint y at rest is the r = 1 law of joint x: beta_y = 0 drops its row and column."""
    p2 = two_joint(q_end=(0.7, 0.1))
    A, C = p2.array("A_dir"), p2.array("C")
    p1 = DRCParameters(gains=p2.array("gains"), A_dir=A[:1], C=C[:1, :1], gauges=p2.gauges, actuators=("x",),
                       q_start=0.0, q_end=0.7)
    c2, c1 = DelayedReferenceControl(p2), DelayedReferenceControl(p1)
    assert c2.inputs[:3] == c1.inputs[:3] == ("strain_a", "strain_b", "strain_c")
    assert c2.inputs[3:] == ("q_meas_x", "q_meas_y", "dq_gate") and c1.inputs[3:] == ("q_meas", "dq_gate")
    assert c2.outputs == ("q_ref_x", "q_ref_y", "qd_ref_x", "qd_ref_y", "tau", "l", "beta_x", "beta_y",
                          "dq_x", "dq_y", "strain_dyn_a", "strain_dyn_b", "strain_dyn_c")
    for k in range(1800):
        eps = {n: 2e-4 * math.sin(40 * k * 1e-3 + i) for i, n in enumerate(c1.inputs[:3])}
        o2, o1 = c2.step(k * 1e-3, 1e-3, eps), c1.step(k * 1e-3, 1e-3, eps)
        assert o2["tau"] == o1["tau"] and o2["q_ref_x"] == o1["q_ref"] and o2["q_ref_y"] == 0.1
    assert abs(o1["tau"]) > 1e-4


def test_two_joints_in_the_cruise_follow_the_closed_form():
    p = two_joint(t_start=0.0, t_motion=2.0, accel_fraction=0.05)
    c = DelayedReferenceControl(p)
    eps = {"strain_a": 3e-4, "strain_b": -1e-4, "strain_c": 2e-4}
    beta = np.array([law.velocity_at(1.0) for law in c.laws])
    w = np.array(c.A) @ [eps[n] for n in eps]
    rate = -(beta @ w) / (beta @ np.array(c.C) @ beta + c.psi)     # constant while beta is
    t0 = 0.4
    times = t0 + np.arange(301) * 1e-3
    c.reset(t0)
    out = [c.output()["tau"]] + [c.step(t, 1e-3, eps)["tau"] for t in times[:-1]]
    exact = rate * (1.0 - np.exp(-c.I_cut * (times - t0))) / c.I_cut
    np.testing.assert_allclose(out, exact, rtol=1e-10, atol=1e-16)
    assert abs(exact[-1]) > 1e-3
    bound = c.tau_bound([3e-4, 1e-4, 2e-4])
    assert abs(rate) / c.I_cut <= bound


@pytest.mark.parametrize("kw, text", [
    (dict(C=np.array([[1.0, 0.2], [0.3, 1.0]])), "C = .* must be symmetric positive semi-definite"),
    (dict(C=np.array([[1.0, 2.0], [2.0, 1.0]])), "must be symmetric positive semi-definite"),
    (dict(A_dir=np.ones((3, 2))), r"A_dir must have shape \(2, 3\) for r = 2, n = 3"),
    (dict(gains=np.ones(2)), r"gains must have shape \(3,\)"),
    (dict(gauges=("a", "b", "b")), "must be distinct names"),
    (dict(actuators=("x", "9y")), "must be distinct names"),
    (dict(plan="later"), "plan = 'later' must be one of 'builtin', 'input'"),
    (dict(q_end=(0.0, 0.1)), "q_end = q_start"),
    (dict(gains=np.array([1.0, math.nan, 1.0])), "k_b = nan rejected"),
])
def test_bad_structure_or_values_of_a_general_controller(kw, text):
    import dataclasses

    with pytest.raises(ValueError, match=text):
        DelayedReferenceControl(dataclasses.replace(two_joint(), **kw))


def test_a_step_spanning_too_many_samples_is_refused():
    c = DelayedReferenceControl(params())
    with pytest.raises(ValueError, match=r"step size h = 1e\+300 s spans more than 1e\+08 samples"):
        step(c, 0.0, 1e300, (0.0, 0.0))


def test_the_parameter_table_of_the_docs_is_the_declaration():
    """docs/drc.md section 3 shows `markdown_table()`; regenerate it when the declaration changes."""
    from pathlib import Path

    from drc_fmu.control.parameters import markdown_table

    text = (Path(__file__).resolve().parents[1] / "docs" / "drc.md").read_text()
    start = text.index("<!-- parameter table: drc_fmu.control.parameters.markdown_table() -->\n")
    end = text.index("\n<!-- end parameter table -->")
    assert text[start:end].split("\n", 1)[1] == markdown_table()
