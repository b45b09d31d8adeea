"""Closed-form ERLS kinematics of the four-bar."""

import numpy as np
import pytest

from drc_fmu.mechanics.fourbar import FourBar
from drc_fmu.mechanics.kinematics import AssemblyError, solve

GEOM = (0.365, 0.390, 0.535, 0.640)      # frame, crank, coupler, follower
Q_GRID = np.linspace(-2.4, 2.4, 25)


def test_c_at_q_zero_matches_design():
    kin = solve(0.0, *GEOM)
    np.testing.assert_allclose(kin.C, [0.0942, -0.4458], atol=1e-4)
    np.testing.assert_allclose(kin.B, [0.39, 0.0], atol=1e-15)


@pytest.mark.parametrize("q", Q_GRID)
def test_loop_closure_and_link_angles(q):
    frame, crank, coupler, follower = GEOM
    kin = solve(q, *GEOM)
    D = np.array([-frame, 0.0])
    assert np.linalg.norm(kin.B) == pytest.approx(crank, rel=1e-12)
    assert np.linalg.norm(kin.C - kin.B) == pytest.approx(coupler, rel=1e-12)
    assert np.linalg.norm(kin.C - D) == pytest.approx(follower, rel=1e-12)
    e = lambda p: np.array([np.cos(p), np.sin(p)])
    np.testing.assert_allclose(kin.B + coupler * e(kin.phi[1]), kin.C, atol=1e-12)
    np.testing.assert_allclose(D + follower * e(kin.phi[2]), kin.C, atol=1e-12)


def test_branch_is_below_the_frame_over_the_motion():
    for q in np.linspace(0.0, 0.7, 15):
        assert solve(q, *GEOM).C[1] < -0.25


@pytest.mark.parametrize("q", [-1.5, 0.0, 0.35, 0.7, 2.0])
def test_derivatives_match_finite_differences(q):
    h = 1e-5
    kin, kp, km = solve(q, *GEOM), solve(q + h, *GEOM), solve(q - h, *GEOM)
    np.testing.assert_allclose((kp.phi - km.phi) / (2 * h), kin.dphi, atol=1e-8)
    np.testing.assert_allclose((kp.dphi - km.dphi) / (2 * h), kin.ddphi, atol=1e-7)
    np.testing.assert_allclose((kp.C - km.C) / (2 * h),
                               GEOM[3] * kin.dphi[2] * np.array([-np.sin(kin.phi[2]),
                                                                 np.cos(kin.phi[2])]), atol=1e-8)


def test_too_short_coupler_does_not_assemble():
    with pytest.raises(AssemblyError, match=r"q=0\.0.*coupler=0\.05"):
        solve(0.0, GEOM[0], GEOM[1], 0.05, GEOM[3])


def test_model_reports_assembly_failure_with_q():
    fb = FourBar()
    with pytest.raises(AssemblyError, match=r"q=3\.0"):
        fb.kinematics(3.0)
    with pytest.raises(AssemblyError):
        fb.evaluate(3.0, 0.0, np.zeros(fb.n_elastic), np.zeros(fb.n_elastic))
    assert issubclass(AssemblyError, ValueError)
