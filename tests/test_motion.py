"""Motion laws q_ref(l): end values, continuity, derivatives, parameter checks."""

import math

import numpy as np
import pytest

from drc_fmu.control.motion import PROFILES, MotionLaw

LAWS = [MotionLaw(profile=p) for p in PROFILES] + [
    MotionLaw(q_start=0.3, q_end=-0.4, t_start=-0.2, t_motion=1.3, profile="trapezoidal",
              accel_fraction=0.2),
    MotionLaw(profile="trapezoidal", accel_fraction=0.5),
]


@pytest.mark.parametrize("law", LAWS, ids=lambda m: f"{m.profile}-{m.accel_fraction:.2f}")
def test_constant_before_and_exactly_q_end_after(law):
    before = np.linspace(law.t_start - 5.0, law.t_start, 50)
    after = np.linspace(law.t_end, law.t_end + 5.0, 50)
    q, qd, qdd = law.evaluate(before)
    assert np.all(q == law.q_start) and np.all(qd == 0.0) and np.all(qdd == 0.0)
    q, qd, qdd = law.evaluate(after)
    assert np.all(q == law.q_end) and np.all(qd == 0.0)
    assert law.at(law.t_end + 1e-12) == (law.q_end, 0.0)


@pytest.mark.parametrize("law", LAWS, ids=lambda m: f"{m.profile}-{m.accel_fraction:.2f}")
def test_velocity_is_derivative_of_position_and_continuous(law):
    l = np.linspace(law.t_start - 0.1, law.t_end + 0.1, 4001)
    q, qd, qdd = law.evaluate(l)
    d = 1e-6
    scale = abs(law.q_end - law.q_start) / law.t_motion
    # central differences are exact to O(d^2) except within d of an acceleration jump
    jumps = np.array([0.0, law.accel_fraction, 1.0 - law.accel_fraction, 1.0]) * law.t_motion + law.t_start
    away = np.min(np.abs(l[:, None] - jumps[None, :]), axis=1) > 1e-5
    fd = (law.position(l + d) - law.position(l - d)) / (2 * d)
    assert np.max(np.abs(fd - qd)[away]) < 1e-8 * scale
    fdd = (law.velocity(l + d) - law.velocity(l - d)) / (2 * d)
    assert np.max(np.abs(fdd - qdd)[away]) < 1e-4 * scale / law.t_motion
    # position and velocity are continuous: no jump larger than the slope allows
    dl = l[1] - l[0]
    assert np.max(np.abs(np.diff(q))) <= law.peak_velocity * dl * (1 + 1e-9)
    assert np.max(np.abs(np.diff(qd))) <= np.max(np.abs(qdd)) * dl * (1 + 1e-9) + 1e-12


@pytest.mark.parametrize("law", LAWS, ids=lambda m: f"{m.profile}-{m.accel_fraction:.2f}")
def test_scalar_path_equals_array_path(law):
    l = np.random.default_rng(1).uniform(law.t_start - 0.2, law.t_end + 0.2, 500)
    q, qd, _ = law.evaluate(l)
    qs = np.array([law.at(x) for x in l])
    np.testing.assert_allclose(qs[:, 0], q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(qs[:, 1], qd, rtol=0, atol=1e-13)


def test_trapezoid_shape():
    law = MotionLaw(q_start=0.0, q_end=0.7, t_start=0.5, t_motion=0.6, accel_fraction=0.25)
    # cruise speed = dq / ((1 - a) T); acceleration = cruise / (a T)
    cruise = 0.7 / (0.75 * 0.6)
    assert law.velocity(0.8) == pytest.approx(cruise, rel=1e-14)
    assert law.acceleration(0.55) == pytest.approx(cruise / 0.15, rel=1e-14)
    assert law.acceleration(1.05) == pytest.approx(-cruise / 0.15, rel=1e-14)
    assert law.position(0.8) == pytest.approx(0.35, rel=1e-14)   # symmetric: half way at mid time


def test_accel_fraction_half_is_triangular():
    law = MotionLaw(q_start=0.0, q_end=1.0, t_start=0.0, t_motion=2.0, accel_fraction=0.5)
    l = np.linspace(0.0, 2.0, 2001)
    qd = law.velocity(l)
    # peak 2 dq / T at mid time, linear ramps, no cruise phase
    assert np.max(qd) == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(qd, 1.0 - np.abs(l - 1.0), atol=1e-12)
    assert np.count_nonzero(law.acceleration(l) == 0.0) <= 3   # only the ends and mid point


def test_smooth_laws_have_zero_end_acceleration_and_known_peak_speed():
    for profile, peak in (("poly345", 1.875), ("cycloidal", 2.0)):
        law = MotionLaw(q_start=0.0, q_end=1.0, t_start=0.0, t_motion=1.0, profile=profile)
        assert law.acceleration(np.array([1e-9, 1.0 - 1e-9])) == pytest.approx([0.0, 0.0], abs=1e-6)
        assert law.velocity(0.5) == pytest.approx(peak, rel=1e-12) == law.peak_velocity


@pytest.mark.parametrize("kwargs, name", [
    (dict(t_motion=0.0), "t_motion"), (dict(t_motion=-1.0), "t_motion"),
    (dict(accel_fraction=0.0), "accel_fraction"), (dict(accel_fraction=0.51), "accel_fraction"),
    (dict(accel_fraction=0.6, profile="cycloidal"), "accel_fraction"),
    (dict(profile="sine"), "profile"), (dict(q_end=math.nan), "q_end"),
    (dict(t_start=math.inf), "t_start"),
])
def test_bad_parameters_raise_value_error_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MotionLaw(**kwargs)


def test_the_paper_move_is_one_value_and_the_declared_default():
    from drc_fmu.control.motion import PAPER_MOVE

    assert PAPER_MOVE == MotionLaw()
    assert (PAPER_MOVE.q_start, PAPER_MOVE.t_end, PAPER_MOVE.profile) == (0.0, pytest.approx(1.1), "trapezoidal")


def test_a_move_sequence_chains_rest_to_rest_moves():
    from drc_fmu.control.motion import MoveSequence

    seq = MoveSequence.back_and_forth(0.0, 0.7, 3, 0.5, 0.6, 1.0)
    assert [m.t_start for m in seq.moves] == pytest.approx([0.5, 2.1, 3.7])
    assert seq.at(0.0) == (0.0, 0.0) and seq.at(1.5) == (0.7, 0.0) and seq.at(9.0) == (0.7, 0.0)
    q, qd = seq.at(2.4)
    assert q == pytest.approx(0.35) and qd < 0.0
    with pytest.raises(ValueError, match="move 2 must start at rest where move 1 ends"):
        MoveSequence((MotionLaw(), MotionLaw(q_start=0.1, t_start=2.0)))


def test_scalar_acceleration_matches_the_array_path():
    for law in LAWS:
        l = np.linspace(law.t_start - 0.1, law.t_end + 0.1, 401)
        np.testing.assert_allclose([law.acceleration_at(x) for x in l], law.acceleration(l), rtol=1e-12, atol=1e-12)
