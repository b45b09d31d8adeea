"""The servo (paper Fig. 3): default design, closed-loop stability, exact drive propagation, limits."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drc_fmu.mechanics.fourbar import FourBar, FourBarParams
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS, PAPER_Q_E
from drc_fmu.plant.model import Plant
from drc_fmu.plant.servo import (RIGID_INERTIA_DEFAULT, DriveCoefficients, Servo, ServoGains, closed_loop_eigenvalues,
                           design_gains, sampled_closed_loop)


@pytest.fixture(scope="module")
def lin():
    return FourBar(elements=PAPER_ELEMENTS).linearize(PAPER_Q_E)   # the paper's e = 15 design model


def test_default_gains_are_the_documented_design(lin):
    assert lin.M_RR == pytest.approx(RIGID_INERTIA_DEFAULT, rel=1e-4)
    designed = design_gains(lin.M_RR)
    defaults = ServoGains()
    for name in ("Kpp", "Kpv", "Tiv"):
        assert getattr(defaults, name) == pytest.approx(getattr(designed, name), rel=1e-3), name
    assert designed.Kpv / lin.M_RR == pytest.approx(160.0)  # speed crossover omega_v
    assert designed.Tiv * 160.0 == pytest.approx(4.0) and designed.Kpp * 8.0 == pytest.approx(160.0)


@pytest.mark.parametrize("h", [None, 1e-3])
def test_closed_loop_is_stable_with_well_damped_servo_poles(lin, h):
    eig = closed_loop_eigenvalues(lin, ServoGains(), h=h)
    assert eig.size == 2 * 16 + 2
    assert eig.real.max() < -1.0
    slow = eig[np.abs(eig) < 150.0]
    real = slow[np.abs(slow.imag) < 1e-9]
    # the two servo poles are real (position loop, PI); the first elastic mode remains a lightly damped
    # structural mode in 40-70 rad/s (the clamped-crank mode, as in the paper's Table 2) for DRC to act on
    assert real.size == 2 and np.all(real.real < -10.0)
    mode = slow[slow.imag > 1.0]
    assert mode.size == 1 and 40.0 < abs(mode[0]) < 70.0 and -mode[0].real / abs(mode[0]) < 0.1


def test_speed_loop_close_to_the_mode_would_absorb_it(lin):
    """The design argument: with omega_v = 40 rad/s the first mode is no longer an oscillation."""
    eig = closed_loop_eigenvalues(lin, design_gains(lin.M_RR, 40.0))
    low = eig[(np.abs(eig) < 150.0) & (eig.imag > 1.0)]
    assert low.size > 0 and np.all(-low.real / np.abs(low) > 0.3)


def test_drive_coefficients_are_exact_for_a_linear_speed_error():
    gains = ServoGains()
    h = 1e-3
    c = DriveCoefficients(gains, h)
    y0, e0, e1 = np.array([1.3, 0.7]), 0.2, -0.5
    a = np.array([[0.0, 0.0], [1.0 / gains.T_current, -1.0 / gains.T_current]])
    b = np.array([gains.Kpv / gains.Tiv, gains.Kpv / gains.T_current])
    sol = solve_ivp(lambda t, y: a @ y + b * (e0 + (e1 - e0) * t / h), (0, h), y0, method="Radau", rtol=1e-12,
                    atol=1e-14)
    servo = Servo(gains)
    servo.reset(0.0, 0.0)
    servo.integral, servo.torque, servo.omega_ref = 1.3, 0.7, 0.0
    servo.prepare(-e0, h)
    torque, slope = servo.end_torque(-e1)
    servo.advance(-e1)
    assert [servo.integral, servo.torque] == pytest.approx(sol.y[:, -1], rel=1e-9)
    assert torque == pytest.approx(sol.y[1, -1], rel=1e-9) and slope == pytest.approx(c.t_e1)
    assert servo.integral == pytest.approx(1.3 + gains.Kpv / gains.Tiv * h * 0.5 * (e0 + e1), rel=1e-12)


def test_linear_plant_follows_the_sampled_closed_loop_matrix(lin):
    """Two code paths: servo object + exact-ZOH plant vs the transition matrix used for eigenvalues."""
    gains = ServoGains(feedforward=False)
    plant = Plant("linear", params=FourBarParams(elements=PAPER_ELEMENTS), servo=gains, q0=PAPER_Q_E)
    z_eq = plant.z.copy()
    transition = sampled_closed_loop(lin, gains, 1e-3)
    crank = lin.M_EE.shape[0]  # z = [u - u_s (e), q - q_e, ...]
    plant.z[crank] += 0.01  # crank 0.01 rad off the (unchanged) reference
    deviation = plant.z - z_eq
    for _ in range(200):
        plant.step(0.0, 1e-3, {"q_ref": PAPER_Q_E})
        deviation = transition @ deviation
    # rounding of two propagations over 200 steps: 1e-8 of the deviation (1.5e-8 seen with geometric stiffness,
    # whose q-row and q-column make the crank's coupling entries larger and their cancellation less exact)
    assert np.abs(plant.z - z_eq - deviation).max() < 5e-8 * np.abs(deviation).max()
    assert abs(deviation[crank]) < 1e-3  # and the position loop did pull the crank back


def test_torque_limit_with_anti_windup():
    gains = ServoGains(torque_limit=2.5)
    plant = Plant("linear", servo=gains)
    torques, integrals = [], []
    for k in range(1500):
        out = plant.step(k * 1e-3, 1e-3, {"q_ref": 0.3})  # a 0.3 rad reference step
        torques.append(out["motor_torque"])
        integrals.append(plant.servo.integral)
    assert max(np.abs(torques)) <= 2.5 + 1e-9 and max(np.abs(torques)) > 2.5 - 1e-6  # it did saturate
    assert max(np.abs(integrals)) < 2.5 + 0.5  # conditional integration: no wind-up beyond the limit
    assert plant.output()["q"] == pytest.approx(0.3, abs=2e-3)


def test_encoder_quantization_and_ripple():
    servo = Servo(ServoGains(encoder_lines=20000, ripple_amplitude=0.02, ripple_periods=6.0))
    count = 2 * math.pi / 80000
    q = np.linspace(-0.1, 0.8, 1001)
    measured = np.array([servo.measure(x) for x in q])
    assert np.all(np.abs(measured - q) <= 0.5 * count + 1e-15)
    assert np.allclose(np.round(measured / count), measured / count, atol=1e-9)
    assert servo.ripple(math.pi / 12) == pytest.approx(0.02)
    assert Servo().measure(0.123456789) == 0.123456789


@pytest.mark.parametrize("name, value", [("Kpv", -1.0), ("Tiv", 0.0), ("T_current", float("nan")),
                                         ("ripple_amplitude", -0.1), ("encoder_lines", -3)])
def test_bad_gains_name_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        ServoGains(**{name: value}).validate()
