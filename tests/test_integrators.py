"""Generalized-alpha and exact ZOH: closed-form properties, energy, convergence order, RK agreement.

The nonlinear tests use a small stand-in with the traits of the four-bar: a rigid crank with a point
mass on a stiff radial spring (omega ~ 4e4 rad/s) and a soft transverse one (~60 rad/s), configuration-
dependent mass matrix, Coriolis and centrifugal terms.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drc_fmu.plant.integrators import ExactZOH, GeneralizedAlpha, alpha_parameters


class SpringPendulum:
    """Point mass m on springs at the tip of a rigid link (inertia J, length L); x = [u1, u2, q]."""

    def __init__(self, m=0.2, J=2e-3, L=0.4, w_axial=4e4, w_bend=60.0, g=9.81, c=(0.0, 0.0)):
        self.m, self.J, self.L, self.g = m, J, L, g
        self.k1, self.k2 = m * w_axial ** 2, m * w_bend ** 2
        self.c1, self.c2 = c

    def evaluate(self, x, v):
        u1, u2, q = x
        du1, du2, dq = v
        m, s1 = self.m, self.L + u1
        mass = np.array([[m, 0.0, -m * u2], [0.0, m, m * s1], [-m * u2, m * s1, m * (s1 * s1 + u2 * u2) + self.J]])
        mg = m * self.g
        force = np.array([
            2 * m * dq * du2 + m * dq * dq * s1 - self.k1 * u1 - mg * np.sin(q) - self.c1 * du1,
            -2 * m * dq * du1 + m * dq * dq * u2 - self.k2 * u2 - mg * np.cos(q) - self.c2 * du2,
            -2 * m * dq * (s1 * du1 + u2 * du2) - mg * (np.cos(q) * s1 - np.sin(q) * u2)])
        return mass, force

    def tangent(self, x, v, eps=1e-7):
        damping, stiffness = np.empty((3, 3)), np.empty((3, 3))
        _, f0 = self.evaluate(x, v)
        for j in range(3):
            dx = np.zeros(3)
            dx[j] = eps
            stiffness[:, j] = -(self.evaluate(x + dx, v)[1] - f0) / eps
            damping[:, j] = -(self.evaluate(x, v + dx)[1] - f0) / eps
        return damping, stiffness

    def energy(self, x, v):
        mass, _ = self.evaluate(x, v)
        u1, u2, q = x
        height = np.sin(q) * (self.L + u1) + np.cos(q) * u2
        return 0.5 * v @ mass @ v + 0.5 * self.k1 * u1 ** 2 + 0.5 * self.k2 * u2 ** 2 + self.m * self.g * height

    def rhs(self, t, y, torque=lambda t: 0.0):
        mass, force = self.evaluate(y[:3], y[3:])
        force[-1] += torque(t)
        return np.concatenate([y[3:], np.linalg.solve(mass, force)])


def test_alpha_parameters_limits():
    am, af, gamma, beta = alpha_parameters(1.0)  # no dissipation: the trapezoidal rule
    assert (am, af, gamma, beta) == pytest.approx((0.5, 0.5, 0.5, 0.25))
    am, af, gamma, beta = alpha_parameters(0.8)
    assert gamma == pytest.approx(0.5 + af - am) and beta == pytest.approx(0.25 * (gamma + 0.5) ** 2)
    with pytest.raises(ValueError, match="rho_inf"):
        alpha_parameters(1.2)


@pytest.mark.parametrize("rho", [0.5, 0.85, 1.0])
def test_spectral_radius_at_infinity_is_rho(rho):
    """An undamped oscillator with omega h = 100: the amplification factor per step tends to rho_inf."""
    k = 1e10  # omega = 1e5 rad/s, h = 1 ms
    evaluate = lambda x, v: (np.eye(1), -k * x)
    tangent = lambda x, v: (np.zeros((1, 1)), k * np.eye(1))
    integ = GeneralizedAlpha(evaluate, tangent, [1.0], [0.0], np.zeros(1), rho_inf=rho, tol=1e-12)
    amplitudes = []
    for _ in range(60):
        integ.step(1e-3, np.zeros(1))
        amplitudes.append(np.hypot(integ.x[0], integ.acc[0] / k))
    ratio = (amplitudes[-1] / amplitudes[-41]) ** (1 / 40)
    # the eigenvalue -rho_inf is repeated (defective), so amplitudes decay like n rho^n: the 40-step
    # ratio exceeds rho by a polynomial factor of a few per cent
    assert rho * 0.99 < ratio < rho * 1.08


def test_energy_is_conserved_by_free_rotation_without_gravity():
    system = SpringPendulum(g=0.0)
    x0, v0 = np.zeros(3), np.array([0.0, 0.0, 2.0])
    integ = GeneralizedAlpha(system.evaluate, system.tangent, x0, v0, np.zeros(3))
    e0 = system.energy(x0, v0)
    drift = 0.0
    for _ in range(2000):
        integ.step(1e-3, np.zeros(3))
        drift = max(drift, abs(system.energy(integ.x, integ.v) - e0) / e0)
    assert drift < 1e-3
    assert integ.x[-1] == pytest.approx(4.0, rel=0.05)  # it did rotate ~2 rad/s for 2 s


def test_second_order_convergence_on_a_transient():
    """Gravity swing with a smooth torque; soft modes only (resolved), errors vs DOP853 at rtol 1e-12.

    The modes are soft (150 and 40 rad/s), so an explicit reference is accurate (it agrees with Radau at
    rtol 1e-11 to 1e-12) and 20x cheaper."""
    system = SpringPendulum(w_axial=150.0, w_bend=40.0)
    torque = lambda t: 0.3 * np.sin(20.0 * t)
    x0, v0 = np.zeros(3), np.zeros(3)
    t_end = 0.4
    ref = solve_ivp(system.rhs, (0, t_end), np.zeros(6), args=(torque,), method="DOP853", rtol=1e-12,
                    atol=1e-14).y[:, -1]
    errors = []
    for h in (2e-3, 1e-3, 5e-4):
        load = np.zeros(3)
        load[-1] = torque(0.0)
        integ = GeneralizedAlpha(system.evaluate, system.tangent, x0, v0, load, tol=1e-14)
        for k in range(int(round(t_end / h))):
            load[-1] = torque((k + 1) * h)
            integ.step(h, load)
        errors.append(np.abs(integ.x - ref[:3]).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 3.3) & (ratios < 4.8)), (errors, ratios)


def test_stiff_modes_do_not_ring_and_newton_converges_fast():
    """The stiff radial spring (omega h = 40) released from a deflection dies out numerically."""
    system = SpringPendulum(g=0.0)
    integ = GeneralizedAlpha(system.evaluate, system.tangent, [1e-4, 0.0, 0.0], np.zeros(3), np.zeros(3))
    for _ in range(200):
        integ.step(1e-3, np.zeros(3))
    assert abs(integ.x[0]) < 1e-12  # from 1e-4: no ringing left
    assert integ.stats["iterations"] / integ.stats["steps"] < 3.0


def test_state_round_trip_repeats_bit_for_bit():
    system = SpringPendulum()
    integ = GeneralizedAlpha(system.evaluate, system.tangent, [0.0, 1e-3, 0.2], [0.0, 0.0, 1.0], np.zeros(3))
    for _ in range(10):
        integ.step(1e-3, np.zeros(3))
    saved = integ.state()
    run = lambda: [integ.step(1e-3, np.zeros(3)) or integ.x.copy() for _ in range(20)]
    first = run()
    integ.set_state(saved)
    assert np.array_equal(np.array(first), np.array(run()))


def test_exact_zoh_matches_runge_kutta_of_the_plant_lti():
    """The linearized four-bar + drive (stiff, 34 states) over one 1 ms step, vs DOP853 at rtol 1e-12."""
    from drc_fmu.plant.model import Plant

    plant = Plant("linear")
    zoh = plant._linear._zoh["closed"]
    rng = np.random.default_rng(1)
    z0 = rng.normal(size=zoh.A.shape[0]) * 1e-3
    w = np.array([0.3, 0.1, 1.0, 0.0])
    phi, gamma = zoh.matrices(1e-3)
    sol = solve_ivp(lambda t, z: zoh.A @ z + zoh.B @ w, (0, 1e-3), z0, method="DOP853", rtol=1e-12,
                    atol=1e-15)
    exact = phi @ z0 + gamma @ w
    assert np.abs(exact - sol.y[:, -1]).max() <= 1e-9 * np.abs(sol.y[:, -1]).max()
    assert zoh.matrices(1e-3)[0] is phi  # cached by step length


def test_exact_zoh_of_a_scalar_lag_is_closed_form():
    zoh = ExactZOH([[-2.0]], [[2.0]])
    z = zoh.step(np.array([1.0]), np.array([3.0]), 0.1)
    assert z[0] == pytest.approx(3.0 + (1.0 - 3.0) * np.exp(-0.2), rel=1e-14)
