"""Input shapers on a second-order mode, checked on its closed-form step response.

x'' + 2 zeta w x' + w^2 x = w^2 u with u a shaped unit step, u(t) = sum_i A_i H(t - t_i). After
the last impulse x - 1 is a damped sinusoid; its envelope amplitude times exp(zeta w t), divided
by the same for the unshaped step at t = 0, is the residual vibration ratio the shaper promises
(Singer and Seering 1990; times exp(-zeta w t_N) in their normalization). The planners then
apply the shapers to the plan.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drc_fmu.control import planners, shapers
from drc_fmu.control.motion import MotionLaw


def step_response(t, w, zeta):
    """Unit step response of the mode, written out (t >= 0)."""
    wd = w * math.sqrt(1 - zeta ** 2)
    t = np.clip(t, 0.0, None)
    return np.where(t > 0, 1 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta * w / wd * np.sin(wd * t)), 0.0)


def vibration_ratio(shaper, w_true, zeta):
    """Envelope of the shaped response's residual vibration over the unshaped one's (same time origin)."""
    wd = w_true * math.sqrt(1 - zeta ** 2)
    period = 2 * math.pi / wd
    t = shaper.duration + np.linspace(0.0, 2 * period, 4001)
    shaped = sum(a * step_response(t - ti, w_true, zeta) for a, ti in zip(shaper.amplitudes, shaper.times))
    unshaped = step_response(t, w_true, zeta)
    grow = np.exp(zeta * w_true * t)
    return np.max(np.abs(shaped - 1) * grow) / np.max(np.abs(unshaped - 1) * grow)


W, ZETA = 46.35, 0.058   # about the nominal closed-loop first mode of the four-bar


@pytest.mark.parametrize("name", ["zv", "zvd"])
@pytest.mark.parametrize("zeta", [0.0, ZETA, 0.2])
def test_zero_vibration_shapers_leave_no_vibration_at_the_design_mode(name, zeta):
    shaper = shapers.design(name, W, zeta)
    assert sum(shaper.amplitudes) == pytest.approx(1.0, abs=1e-15)
    assert vibration_ratio(shaper, W, zeta) < 1e-12
    # the unshaped step rings, and a 10 % frequency error lets some vibration through
    assert vibration_ratio(shapers.Shaper("none", (1.0,), (0.0,)), W, zeta) == pytest.approx(1.0)
    assert vibration_ratio(shaper, 0.9 * W, zeta) > 1e-3


def test_zvd_is_flat_at_the_design_frequency_and_more_robust_than_zv():
    zv, zvd = shapers.zv(W, ZETA), shapers.zvd(W, ZETA)
    for err in (0.9, 1.1):
        assert vibration_ratio(zvd, err * W, ZETA) < 0.3 * vibration_ratio(zv, err * W, ZETA)
    # zero derivative: the ratio grows quadratically, V(1 + d) / V(1 + 2d) ~ 1/4
    r1, r2 = vibration_ratio(zvd, 1.01 * W, ZETA), vibration_ratio(zvd, 1.02 * W, ZETA)
    assert r1 / r2 == pytest.approx(0.25, rel=0.05)


@pytest.mark.parametrize("zeta", [0.0, ZETA])
def test_extra_insensitive_shaper_holds_the_tolerance_over_a_wide_band(zeta):
    ei = shapers.ei(W, zeta, v_tol=0.05)
    scale = math.exp(-zeta * W * ei.duration)   # Singer-Seering normalization
    assert vibration_ratio(ei, W, zeta) * scale == pytest.approx(0.05, rel=1e-3)
    band = np.linspace(0.85, 1.15, 31)
    ratios = np.array([vibration_ratio(ei, b * W, zeta) * scale for b in band])
    assert ratios.max() <= 0.05 + 1e-4            # the hump is at the design frequency
    assert ratios.min() < 1e-3                     # with zeros either side
    # the band with V <= 5 % is wider than the ZVD's of (almost) the same duration
    wide = np.linspace(0.6, 1.4, 161)
    zvd = shapers.zvd(W, zeta)
    within = [np.mean([vibration_ratio(s, b * W, zeta) * math.exp(-zeta * W * s.duration) <= 0.05 for b in wide])
              for s in (ei, zvd)]
    assert within[0] > 1.3 * within[1]   # Singhose: 5 % insensitivity about 0.40 wide vs 0.29
    # and the library's own formula agrees with the time response
    assert shapers.residual_vibration(ei, W, zeta) == pytest.approx(0.05, rel=1e-6)


def test_undamped_ei_is_the_closed_form():
    ei = shapers.ei(10.0, 0.0, v_tol=0.05)
    assert ei.amplitudes == pytest.approx((0.2625, 0.475, 0.2625), abs=1e-9)
    assert ei.times == pytest.approx((0.0, math.pi / 10, 2 * math.pi / 10), abs=1e-9)


def test_bad_mode_is_rejected_with_the_name_and_range():
    with pytest.raises(ValueError, match=r"zeta = 1.5 is outside the allowed range \[0, 1\)"):
        shapers.zv(W, 1.5)
    with pytest.raises(ValueError, match="shaper = 'zvdd' must be one of zv, zvd, ei"):
        shapers.design("zvdd", W, ZETA)


def test_shaped_reference_is_the_convolution_and_ends_later():
    law = MotionLaw(q_start=0.0, q_end=0.7, t_start=0.5, t_motion=0.6, profile="trapezoidal")
    shaper = shapers.zvd(W, ZETA)
    block = planners.ShapedReference(law, shaper)
    block.reset(0.0)
    out = [block.step(k * 1e-3, 1e-3, {}) for k in range(2000)]
    t = np.arange(1, 2001) * 1e-3
    expected = sum(a * law.position(t - ti) for a, ti in zip(shaper.amplitudes, shaper.times))
    assert np.max(np.abs([o["q_ref"] for o in out] - expected)) < 1e-12
    assert block.t_end == pytest.approx(law.t_end + shaper.duration)
    assert out[-1]["q_ref"] == 0.7 and out[-1]["tau"] == 0.0


def test_planned_reference_matches_the_drc_with_the_drc_off():
    from dataclasses import replace

    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl

    params = replace(parameter_set("b"), drc_enabled=False)
    drc = DelayedReferenceControl(params)
    plan = planners.PlannedReference(params.motion_law())
    strains = {"strain_crank": 1e-4, "strain_follower": -1e-5}
    for k in range(1500):
        a = plan.step(k * 1e-3, 1e-3, {})
        b = drc.step(k * 1e-3, 1e-3, strains) if hasattr(drc, "inputs") else dict(
            zip(DelayedReferenceControl.OUTPUTS, drc.step(k * 1e-3, 1e-3, tuple(strains.values()))))
        assert a["q_ref"] == b["q_ref"]
