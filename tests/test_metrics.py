"""drc_cosim.metrics on synthetic signals whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drc_cosim import metrics as m
from drc_fmu.paper import metrics as pm


def trapezoid_law(t, q0, q1, t0, T, f):
    """Trapezoidal-speed rest-to-rest law written out independently (accel fraction f)."""
    u = np.clip((t - t0) / T, 0.0, 1.0)
    v = 1.0 / (1.0 - f)  # peak normalized speed
    s = np.where(u < f, 0.5 * v * u ** 2 / f,
                 np.where(u <= 1 - f, v * (u - 0.5 * f), 1.0 - 0.5 * v * (1.0 - u) ** 2 / f))
    return q0 + (q1 - q0) * s


def test_rise_time_of_a_ramp_is_exact():
    t = np.linspace(0, 2, 2001)
    q = np.clip(0.7 * (t - 0.5) / 0.6, 0, 0.7)
    assert m.rise_time(t, q, 0.0, 0.7) == pytest.approx(0.8 * 0.6, abs=1e-12)
    # a move downwards is measured the same way
    assert m.rise_time(t, 1.0 - q, 1.0, 0.3) == pytest.approx(0.48, abs=1e-12)


@pytest.mark.parametrize("f", [1 / 3, 0.25, 0.5])
def test_rise_time_of_the_trapezoidal_law(f):
    t = np.arange(0, 2, 1e-4)
    q = trapezoid_law(t, 0.0, 0.7, 0.5, 0.6, f)
    # s = 0.1 in the acceleration phase at u = sqrt(0.2 f (1 - f)); symmetric for 0.9
    expected = 0.6 * (1 - 2 * math.sqrt(0.2 * f * (1 - f)))
    assert m.rise_time(t, q, 0.0, 0.7) == pytest.approx(expected, abs=1e-7)
    # no trapezoid in 0.6 s rises faster than 0.332 s (f = 1/2), the paper's 0.298 s included
    assert m.rise_time(t, q, 0.0, 0.7) >= 0.6 * (1 - 2 * math.sqrt(0.05)) - 1e-7


def test_rise_time_is_nan_when_the_move_is_not_completed():
    t = np.linspace(0, 1, 101)
    assert math.isnan(m.rise_time(t, 0.5 * t, 0.0, 0.7))


def test_settling_time_of_an_exponential_approach():
    T, band, t0 = 0.2, 1e-3, 0.5
    t = np.arange(0, 4, 1e-4)
    q = 0.7 - 0.7 * np.exp(-np.clip(t - t0, 0, None) / T)
    expected = T * math.log(0.7 / band)  # from t0 until |q - 0.7| = band
    assert m.settling_time(t, q, 0.7, t0, band) == pytest.approx(expected, abs=2e-7)
    # an oscillation that leaves the band again later moves the settling instant
    q2 = q + 2e-3 * np.exp(-((t - 3.0) / 0.01) ** 2)
    assert m.settling_time(t, q2, 0.7, t0, band) > 3.0 - t0
    # the record ending outside the band: not settled
    assert math.isnan(m.settling_time(t, q - 0.01, 0.7, t0, band))


def test_dynamic_strain_removes_the_static_curve():
    q_grid = np.linspace(-0.1, 0.8, 91)
    eps_static = 1e-4 * np.cos(q_grid) + 2e-5 * q_grid  # any smooth static curve
    t = np.linspace(0, 2, 20001)
    q = trapezoid_law(t, 0.0, 0.7, 0.5, 0.6, 1 / 3)
    vib = 3e-5 * np.sin(2 * np.pi * 10 * t)
    strain = np.interp(q, q_grid, eps_static) + vib
    dyn = m.dynamic_strain(strain, q, q_grid, eps_static)
    np.testing.assert_allclose(dyn, vib, atol=1e-18)
    assert m.peak_abs(dyn) == pytest.approx(3e-5, rel=1e-6)
    # RMS of a sine over whole periods is A / sqrt(2)
    assert m.rms(t, dyn, 0.5) == pytest.approx(3e-5 / math.sqrt(2), rel=1e-6)
    # interpolation is linear between grid points and holds the end values outside
    assert m.static_strain(0.05, [0.0, 0.1], [1.0, 3.0]) == pytest.approx(2.0)
    assert m.static_strain(5.0, [0.0, 0.1], [1.0, 3.0]) == pytest.approx(3.0)


def test_residual_peak_counts_only_after_arrival():
    t = np.linspace(0, 3, 3001)
    x = np.where(t < 1.0, 5.0, 0.1) * np.sin(2 * np.pi * 5 * t)
    assert m.residual_peak(t, x, 1.0) == pytest.approx(0.1, rel=1e-6)
    assert math.isnan(m.residual_peak(t, x, float("nan")))


def test_run_metrics_on_a_synthetic_run():
    t = np.arange(0, 4.0 + 1e-9, 1e-3)
    q_ref = trapezoid_law(t, 0.0, 0.7, 0.6, 0.6, 1 / 3)  # reference delayed by 0.1 s
    q = trapezoid_law(t, 0.0, 0.7, 0.65, 0.6, 1 / 3)
    tau = 0.1 * np.exp(-((t - 1.0) / 0.2) ** 2)
    q_grid = np.linspace(-0.1, 0.8, 10)
    eps_grid = 1e-4 * q_grid
    crank = 1e-4 * q + 4e-5 * np.exp(-t) * np.sin(40 * t) * (t > 0.5)
    res = pm.run_metrics(t, q, q_ref, tau, {"crank": (crank, q_grid, eps_grid)}, q_start=0.0, q_end=0.7,
                        t_start=0.5, torque=-2 * tau)
    assert res["reference_arrival"] == pytest.approx(1.2, abs=2e-3)
    # 1 ms samples: linear interpolation on the parabolic phase errs by ~h^2 q'' / (8 q') ~ 1e-6 s
    assert res["rise_time"] == pytest.approx(0.6 * (1 - 2 * math.sqrt(0.2 * 2 / 9)), abs=5e-6)
    assert res["settling_time"] < 0.75 and res["final_error"] == pytest.approx(0.0, abs=1e-15)
    assert res["peak_tau"] == pytest.approx(0.1, rel=1e-9) and res["peak_torque"] == pytest.approx(0.2)
    envelope_after = 4e-5 * math.exp(-1.2)
    assert res["residual_crank"] <= envelope_after + 1e-12
    assert res["residual_crank"] == pytest.approx(envelope_after, rel=0.05)
    assert res["peak_crank"] > res["residual_crank"] and 0 < res["rms_crank"] < res["peak_crank"]


def test_bad_inputs_name_the_problem():
    t = np.linspace(0, 1, 11)
    with pytest.raises(ValueError, match="strictly increasing"):
        m.rise_time(t[::-1], t, 0.0, 1.0)
    with pytest.raises(ValueError, match="shape of t"):
        m.rms(t, t[:-1])
    with pytest.raises(ValueError, match="q_end must differ"):
        m.rise_time(t, t, 0.5, 0.5)
    with pytest.raises(ValueError, match="band must be > 0"):
        m.settling_time(t, t, 1.0, 0.0, band=0.0)
    with pytest.raises(ValueError, match="q_grid"):
        m.static_strain(0.1, [0.2, 0.1], [0.0, 0.0])


# -- comparison metrics: one residual window for every run ----------------------------------

def _run(t, arrival, decay_from, amplitude, T=0.1):
    """A crank that reaches 0.7 rad exactly at `arrival` (linear approach) and a gauge whose
    dynamic strain decays as amplitude * exp(-(t - decay_from) / T) after `decay_from`."""
    q = np.clip(0.7 * (t - 0.5) / (arrival - 0.5), 0.0, 0.7)
    dyn = amplitude * np.exp(-np.clip(t - decay_from, 0.0, None) / T)
    no_gravity = (np.array([-1.0, 2.0]), np.zeros(2))
    return {"t": t, "q": q, "q_ref": q, "tau": np.zeros_like(t), "gauges": {"crank": (dyn, *no_gravity)}}


def test_comparison_uses_the_latest_arrival_for_every_run():
    t = np.round(np.arange(0.0, 3.0 + 1e-9, 1e-3), 12)
    fast, slow = _run(t, 1.1, 1.1, 1e-4), _run(t, 1.5, 1.5, 1e-4)
    rows = pm.comparison_metrics([fast, slow], q_start=0.0, q_end=0.7, t_start=0.5, t_motion=0.6)
    # the crank is within 1 mrad of 0.7 from 0.7 - 1e-3 on the linear approach
    assert rows[0]["arrival"] == pytest.approx(1.1 - 1e-3 / 0.7 * 0.6, abs=1e-9)
    assert rows[1]["added_time"] == pytest.approx(1.5 - 1e-3 / 0.7 * 1.0 - 1.1, abs=1e-9)
    start = rows[1]["arrival"]
    assert rows[0]["window_start"] == rows[1]["window_start"] == pytest.approx(start)
    # the fast run has decayed for (start - 1.1) s more when the common window opens
    assert rows[0]["residual_common_crank"] == pytest.approx(1e-4 * math.exp(-(start - 1.1) / 0.1), rel=2e-2)
    assert rows[1]["residual_common_crank"] == pytest.approx(1e-4, rel=1e-12)
    # the per-run definition measures each from its own arrival: both 1e-4, the slow run not penalised
    assert rows[0]["residual_crank"] == pytest.approx(rows[1]["residual_crank"], rel=1e-12)


def test_comparison_with_a_fixed_window_and_its_rms():
    t = np.round(np.arange(0.0, 3.0 + 1e-9, 1e-4), 12)
    (row,) = pm.comparison_metrics([_run(t, 1.1, 1.1, 1e-4)], q_start=0.0, q_end=0.7, t_start=0.5,
                                  t_motion=0.6, window_start=1.5)
    assert row["window_start"] == 1.5 and row["window_end"] == pytest.approx(3.0)
    assert row["residual_common_crank"] == pytest.approx(1e-4 * math.exp(-4.0), rel=1e-3)
    # RMS of a * exp(-s/T) over s in [0.4, 1.9]: a sqrt(T/2 (e^-8 - e^-38) / 1.5)
    expected = 1e-4 * math.sqrt(0.05 * (math.exp(-8.0) - math.exp(-38.0)) / 1.5)
    assert row["residual_rms_common_crank"] == pytest.approx(expected, rel=1e-4)


def test_a_run_that_never_arrives_has_no_common_window():
    t = np.round(np.arange(0.0, 2.0 + 1e-9, 1e-3), 12)
    stuck = _run(t, 1.1, 1.1, 1e-4)
    stuck["q"] = 0.5 * stuck["q"]
    with pytest.raises(ValueError, match="never settle"):
        pm.comparison_metrics([_run(t, 1.1, 1.1, 1e-4), stuck], q_start=0.0, q_end=0.7, t_start=0.5,
                             t_motion=0.6)
