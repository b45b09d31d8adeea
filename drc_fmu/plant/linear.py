"""The linearized plant: mechanism linearized at q_e with the drive, discretized exactly.

`LinearCore` is the ``model="linear"`` fidelity level of `drc_fmu.plant.model.Plant`: the
four-bar linearized at ``q_e`` (paper eq. (2)) in ``dx = [u - u_s; q - q_e]`` with the speed PI
integral and the current lag in the state ``z = [dx, dx', I, T]``, advanced by one matrix
exponential per step length (`integrators.ExactZOH`) under the held speed reference, the
external torque and the torque limit. Strains are ``strain_static + strain_rows (u - u_s) +
dstrain_dq (q - q_e)``.

`linear_block` is the small-signal model of the whole plant at any posture (continuous time, the
position loop continuous too) as a `drc_cosim.linear.LinearBlock`, for loop analyses.
"""

from __future__ import annotations

import math

import numpy as np

from ..mechanics.fourbar import FourBar
from ..mechanics.kinematics import link_trig
from .integrators import ExactZOH
from .servo import Servo


class LinearCore:
    """State and step of the linear plant (see the module docstring).

    Parameters
    ----------
    model : FourBar
    servo : Servo
    servo_on : bool
    q_e : float
        Linearization point [rad].
    """

    def __init__(self, model: FourBar, servo: Servo, servo_on: bool, q_e: float):
        self.model, self.servo, self.servo_on, self.q_e = model, servo, servo_on, float(q_e)
        lin = self.lin = model.linearize(self.q_e)
        mass, damping, stiffness = lin.matrices()
        n = mass.shape[0]
        g = servo.gains
        m_inv_b = np.linalg.solve(mass, np.eye(n)[:, -1])
        # z = [dx (n), dx' (n), I, T]; w = [omega_ref, external torque, 1, torque limit]
        a = np.zeros((2 * n + 2, 2 * n + 2))
        a[:n, n:2 * n] = np.eye(n)
        a[n:2 * n, :n] = -np.linalg.solve(mass, stiffness)
        a[n:2 * n, n:2 * n] = -np.linalg.solve(mass, damping)
        a[n:2 * n, -1] = m_inv_b
        a[-1, -1] = -1.0 / g.T_current
        b = np.zeros((2 * n + 2, 4))
        b[n:2 * n, 1] = m_inv_b
        b[n:2 * n, 2] = -lin.torque_static * m_inv_b
        closed, integrating, frozen = a.copy(), a.copy(), a
        bc, bi, bf = b.copy(), b.copy(), b.copy()
        ki = g.Kpv / g.Tiv
        for aa, bb in ((closed, bc), (integrating, bi)):  # I' = Kpv/Tiv (omega_ref - q')
            aa[-2, 2 * n - 1] = -ki
            bb[-2, 0] = ki
        closed[-1, 2 * n - 1] = -g.Kpv / g.T_current  # T_current T' = Kpv e + I - T
        closed[-1, -2] = 1.0 / g.T_current
        bc[-1, 0] = g.Kpv / g.T_current
        for bb in (bi, bf):  # saturated: T_current T' = limit - T
            bb[-1, 3] = 1.0 / g.T_current
        self._zoh = {"closed": ExactZOH(closed, bc), "integrating": ExactZOH(integrating, bi),
                     "frozen": ExactZOH(frozen, bf)}
        self.n = n
        self._stiffness = stiffness
        self._strain_rows = np.asarray(lin.strain_rows, dtype=float)
        self._dstrain_dq = np.asarray(lin.dstrain_dq, dtype=float)
        self._strain_static = np.asarray(lin.strain_static, dtype=float)
        self._w = np.array([0.0, 0.0, 1.0, 0.0])
        self.z = np.zeros(2 * n + 2)

    def equilibrium(self, q: float) -> tuple[np.ndarray, float]:
        """Static deviation dx and holding torque [N.m] of the linear model at crank angle `q` [rad]."""
        k = self._stiffness
        dq = q - self.q_e
        du = -np.linalg.solve(k[:-1, :-1], k[:-1, -1] * dq)
        torque = self.lin.torque_static + float(k[-1, :-1] @ du + k[-1, -1] * dq)
        return np.append(du, dq), torque

    def reset(self, q0: float) -> float:
        """Rest at `q0`; return the holding torque [N.m] (the servo's integral and torque start there)."""
        dx, holding = self.equilibrium(q0)
        n = self.n
        self.z = np.zeros(2 * n + 2)
        self.z[:n] = dx
        self.z[-2:] = holding if self.servo_on else 0.0
        self._w = np.array([0.0, 0.0, 1.0, 0.0])
        return holding

    @property
    def crank(self) -> tuple[float, float]:
        """True crank angle [rad] and speed [rad/s]."""
        n = self.n
        return self.q_e + float(self.z[n - 1]), float(self.z[2 * n - 1])

    def advance(self, reference: float, external: float, h: float) -> None:
        """One internal step of `h` [s]: position-loop sample at `reference` [rad], then the exact step."""
        servo, z, w = self.servo, self.z, self._w
        q, qd = self.crank
        w[1] = external
        if self.servo_on:
            servo.integral, servo.torque = z[-2], z[-1]
            w[0] = servo.sample(reference, servo.measure(q), qd, h)
            w[3] = 0.0
            new = self._zoh["closed"].step(z, w, h)
            limit = servo.gains.torque_limit
            if abs(new[-1]) > limit:
                w[3] = math.copysign(limit, new[-1])
                new = self._zoh["frozen"].step(z, w, h)
                if (w[3] > 0.0) != (w[0] - new[2 * self.n - 1] > 0.0):
                    new = self._zoh["integrating"].step(z, w, h)
            self.z = new
        else:
            w[0] = w[3] = 0.0
            self.z = self._zoh["frozen"].step(z, w, h)

    def sync_servo(self) -> None:
        """Copy the integral and torque of the state into the servo (after a step)."""
        if self.servo_on:
            self.servo.integral, self.servo.torque = float(self.z[-2]), float(self.z[-1])

    def outputs(self) -> tuple[float, float, float, float, float]:
        """(strain crank, follower, coupler [1], motor torque without ripple [N.m], follower angle [rad])."""
        q, _ = self.crank
        n = self.n
        strains = self._strain_static + self._strain_rows @ (self.z[:n - 1]) + self._dstrain_dq * (q - self.q_e)
        p = self.model.params
        trig = link_trig(q, p.frame, p.crank, p.coupler, p.follower)
        return (float(strains[0]), float(strains[1]), float(strains[2]), float(self.z[-1]),
                math.atan2(trig[5], trig[4]))


def linear_block(model: FourBar, servo: Servo | None, q: float, inputs, outputs):
    """Small-signal model of the plant about rest at crank angle `q` [rad] (mechanism + servo).

    Continuous time: the mechanism linearized at `q` (`FourBar.linearize`, deviations from the
    static equilibrium there), the drive's speed PI and current lag, the position loop and the
    velocity feed-forward (the filtered derivative ``s / (T_ff s + 1)`` of q_ref, one state
    ``q_ref_filter``) as if sampled infinitely fast; ripple enters by its slope at `q`. Not
    represented: the 1 kHz sampling (phase lag omega h / 2), encoder quantization and the torque
    limit (both nonlinear). With ``servo=None`` the motor torque is zero.

    Returns
    -------
    drc_cosim.linear.LinearBlock
        States ``u[1..e]``, ``q``, their rates ``u_dot[i]``, ``qd``, then ``drive_integral``,
        ``drive_torque`` [N.m] (and ``q_ref_filter`` [rad] with feed-forward); inputs `inputs`
        (q_ref [rad], torque_disturbance [N.m]); outputs `outputs` (deviations, SI units).
    """
    from drc_cosim.linear import LinearBlock

    lin = model.linearize(q)
    mass, damping, stiffness = lin.matrices()
    n = mass.shape[0]
    e = n - 1
    m_inv = np.linalg.inv(mass)
    on = servo is not None
    g = servo.gains if on else None
    ripple_slope = (g.ripple_amplitude * g.ripple_periods * math.cos(g.ripple_periods * q)) if on else 0.0
    ff = on and bool(g.feedforward)
    size = 2 * n + (2 if on else 0) + (1 if ff else 0)
    A = np.zeros((size, size))
    B = np.zeros((size, 2))
    A[:n, n:2 * n] = np.eye(n)
    stiff = stiffness.copy()
    stiff[e, e] -= ripple_slope                  # the ripple torque d(ripple)/dq dq acts on the crank
    A[n:2 * n, :n] = -m_inv @ stiff
    A[n:2 * n, n:2 * n] = -m_inv @ damping
    B[n:2 * n, 1] = m_inv[:, e]                  # the disturbance torque on the crank
    if on:
        i_int, i_t = 2 * n, 2 * n + 1
        A[n:2 * n, i_t] = m_inv[:, e]
        # speed error e = Kpp (q_ref - q) + omega_ff - q', omega_ff = (q_ref - xi) / T_ff
        err_x = np.zeros(size)
        err_u = np.zeros(2)
        err_x[e] = -g.Kpp
        err_x[2 * n - 1] = -1.0
        err_u[0] = g.Kpp
        if ff:
            i_f = 2 * n + 2
            err_x[i_f] = -1.0 / g.T_ff
            err_u[0] += 1.0 / g.T_ff
            A[i_f, i_f] = -1.0 / g.T_ff          # xi' = (q_ref - xi) / T_ff
            B[i_f, 0] = 1.0 / g.T_ff
        ki = g.Kpv / g.Tiv
        A[i_int] += ki * err_x
        B[i_int] += ki * err_u
        A[i_t] += (g.Kpv / g.T_current) * err_x
        B[i_t] += (g.Kpv / g.T_current) * err_u
        A[i_t, i_int] += 1.0 / g.T_current
        A[i_t, i_t] -= 1.0 / g.T_current
    c, s, c2, s2, c3, s3, w2, w3 = link_trig(q, model.params.frame, model.params.crank, model.params.coupler,
                                             model.params.follower)[:8]
    rows = {
        "q": np.eye(size)[e], "qd": np.eye(size)[2 * n - 1],
        "strain_crank": np.concatenate([lin.strain_output()[0], np.zeros(size - n)]),
        "strain_follower": np.concatenate([lin.strain_output()[1], np.zeros(size - n)]),
        "strain_coupler": np.concatenate([lin.strain_output()[2], np.zeros(size - n)]),
        "motor_torque": (np.eye(size)[2 * n + 1] if on else np.zeros(size)) + ripple_slope * np.eye(size)[e],
        "follower_angle": w3 * np.eye(size)[e],
    }
    C = np.array([rows[name] for name in outputs])
    states = ([f"u[{i + 1}]" for i in range(e)] + ["q"] + [f"u_dot[{i + 1}]" for i in range(e)] + ["qd"]
              + (["drive_integral", "drive_torque"] if on else []) + (["q_ref_filter"] if ff else []))
    return LinearBlock(A, B, C, np.zeros((len(outputs), 2)), states=states, inputs=inputs, outputs=outputs)
