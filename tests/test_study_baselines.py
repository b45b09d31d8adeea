"""The study's yardsticks: robust shapers over the mode band, the residual's decay rate, the
quasi-static peak floor. Each is checked against what its physics says it must do."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from drc_fmu.control.shapers import residual_vibration, zvd, ei
from drc_fmu.study import shaping
from drc_fmu.study.residual import decay_rate, residual_metrics


@pytest.fixture(scope="module")
def band():
    return shaping.mode_band(0.0, 0.7, True)


def _half_band(shaper, omega, zeta, v=0.05):
    """Relative half-width of the contiguous band around omega where V <= v."""
    w = omega * np.linspace(0.5, 1.5, 20001)
    ok = residual_vibration(shaper, w, zeta) <= v
    i = int(np.argmin(abs(w - omega)))
    lo, hi = i, i
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < w.size - 1 and ok[hi + 1]:
        hi += 1
    return (w[hi] - w[lo]) / (w[hi] + w[lo])


def test_the_band_spans_the_path_and_the_model_error(band):
    nominal = shaping.mode_band(0.0, 0.7, False)
    # nominal: 43.7 rad/s at 0 rad to 48.8 rad/s at 0.7 rad; with payload and EI errors 34.3 .. 52.9
    assert 43 < nominal.omega_lo < 44.5 and 48 < nominal.omega_hi < 49.5
    assert band.omega_lo < 0.8 * nominal.omega_lo and band.omega_hi > 1.07 * nominal.omega_hi
    assert 0.2 < band.half_width < 0.23
    w2, z2 = band.second
    assert 200 < w2 < 220 and z2 < 0.01


def test_zvd_holds_5_percent_over_16_percent_and_ei_wider():
    # the review's correction of the old docs: ZVD's 5 % band is +-16 %, not +-20 %
    w, z = 46.35, 0.058
    assert 0.15 < _half_band(zvd(w, z), w, z) < 0.17
    assert _half_band(ei(w, z), w, z) > 0.2


@pytest.mark.slow   # ~7 s of linear programs under load
def test_si_shaper_meets_the_tolerance_over_the_band_and_is_the_shortest(band):
    si = shaping.specified_insensitivity(band)
    assert sum(si.amplitudes) == pytest.approx(1.0) and min(si.amplitudes) > 0
    assert shaping.band_vibration(si, band) <= shaping.V_TOL * 1.03      # 16 half-planes: within 2 %
    # a millisecond shorter cannot meet it (the bisection's claim), and it beats the two-hump EI in time
    _, v_shorter = shaping._minimax(round(si.duration / 1e-3) - 1, 1e-3, *shaping._grid(band, False))
    assert v_shorter > shaping.V_TOL
    assert si.duration < shaping.two_hump_ei(band.centre, band.zeta).duration
    # ZVD at the centre leaves more than 5 % at the band's ends: the band is wider than ZVD's
    assert shaping.band_vibration(zvd(band.centre, band.zeta), band) > 0.08


@pytest.mark.slow
def test_multi_mode_si_also_cancels_the_second_mode(band):
    si2 = shaping.specified_insensitivity(band, with_second=True)
    w2, z2 = band.second
    w = np.linspace(0.97 * w2, 1.03 * w2, 61)
    assert np.max(residual_vibration(si2, w, z2)) <= shaping.V_TOL * 1.03
    si = shaping.specified_insensitivity(band)
    assert np.max(residual_vibration(si, w, z2)) > 2 * shaping.V_TOL


def test_decay_rate_recovers_the_damping_of_a_decaying_mode():
    t = np.arange(0.0, 1.3, 1e-3)
    omega, zeta = 48.8, 0.06
    x = 1e-6 * np.exp(-zeta * omega * t) * np.sin(omega * math.sqrt(1 - zeta ** 2) * t)
    period = 2 * math.pi / omega
    assert decay_rate(t, x, period) == pytest.approx(zeta * omega, rel=0.02)
    # a lightly damped second mode riding on it does not change the fit much
    x2 = x + 1e-8 * np.exp(-1.5 * t) * np.sin(209 * t)
    m = residual_metrics(t, x2, 0.0, period)
    assert m["decay"] == pytest.approx(zeta * omega, rel=0.05)
    assert m["logdec"] / (2 * math.pi) == pytest.approx(zeta, rel=0.05)
    assert m["rms"] < m["peak"] and m["peak"] == pytest.approx(np.max(abs(x2)))
    # silence: no fit
    assert math.isnan(decay_rate(t, 0 * x, period))


def test_quasi_static_floor_scales_with_the_inverse_square_of_the_duration():
    from drc_fmu.study.floor import LAWS, floor_curve, quasi_static_peak

    for law in LAWS:
        a = quasi_static_peak(law, 1.0)
        b = quasi_static_peak(law, 2.0)
        # inertial loads go as (q_end - q_start) / T^2 (both q'' and q'^2): 4x less at twice the duration
        assert a[0] / b[0] == pytest.approx(4.0, rel=0.02) and a[1] / b[1] == pytest.approx(4.0, rel=0.02)
    # the trapezoid's lower peak acceleration (4.5 vs 5.8 and 6.3 (q_end - q_start) / T^2) gives the lowest floor
    peaks = {law: quasi_static_peak(law, 0.6)[0] for law in LAWS}
    assert min(peaks, key=peaks.get) == "trapezoidal"
    assert floor_curve([0.0])[0, 0] == peaks["trapezoidal"]


@pytest.mark.slow
def test_quasi_static_floor_sampling_is_converged():
    """121 points per move are within 0.5 % of 481."""
    from dataclasses import replace

    from drc_fmu.control.motion import PAPER_MOVE
    from drc_fmu.study.floor import LAWS, quasi_static_strain
    for law in LAWS:
        m = replace(PAPER_MOVE, profile=law)
        fine = np.max(abs(quasi_static_strain(m, samples=481)[1]), axis=0)
        coarse = np.max(abs(quasi_static_strain(m)[1]), axis=0)
        assert coarse[:2] == pytest.approx(fine[:2], rel=5e-3)


@pytest.mark.slow
def test_quasi_static_floor_is_what_the_plant_does_on_a_slow_move():
    """A 2 s cycloidal move excites almost no vibration: its peak is the floor (servo lag aside)."""
    from drc_fmu.study.floor import quasi_static_peak
    from drc_fmu.study.runner import run_point

    r = run_point({"family": "cycloidal", "t_motion": 2.0}, "nominal", stop_time=3.0)
    crank, follower = quasi_static_peak("cycloidal", 2.0)
    assert r["peak_crank"] == pytest.approx(crank, rel=0.04)
    assert r["peak_follower"] == pytest.approx(follower, rel=0.04)
    assert r["peak_crank"] >= crank * 0.99


def test_the_conditions_first_modes_are_as_docs_comparison_states():
    """docs/comparison.md's conditions table, read from the doc: each condition's first mode at 0.35 rad and at
    the end posture in % of the nominal design mode, which its header states in rad/s."""
    from docs_markers import markdown_tables

    from drc_fmu.control.shapers import closed_loop_first_mode
    from drc_fmu.study.conditions import CONDITIONS

    text = (Path(__file__).resolve().parents[1] / "docs" / "comparison.md").read_text(encoding="utf-8")
    (table,) = [t for t in markdown_tables(text) if t[0][:1] == ["condition"] and "first mode" in t[0][-1]]
    design = closed_loop_first_mode()[0]
    assert f"{design:.2f} rad/s" in table[0][2], (design, table[0][2])
    checked = 0
    for row in (r for r in table[1:] if r != [""]):
        names = row[0].split(", ")
        stated = [(int(a), int(b)) for a, b in re.findall(r"([-+]?\d+) % / ([-+]?\d+) %", row[2])]
        if not stated:   # "nominal", "as their plant": no mode of their own
            assert row[2] in ("nominal", "as their plant"), row
            continue
        assert len(stated) == len(names), row
        for name, (mid, end) in zip(names, stated):
            c = CONDITIONS[name]
            got = [100 * (closed_loop_first_mode(c.four_bar_params(), c.servo_gains(), q)[0] / design - 1)
                   for q in (0.35, 0.7)]
            assert (round(got[0]), round(got[1])) == (mid, end), (name, got)
            checked += 1
    assert checked >= 9   # nominal, two payloads, four EI errors, two servo errors
