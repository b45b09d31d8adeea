"""Tight-tolerance reference solution of the plant equations (scipy Radau).

Same equations as `plant.Plant` with ``model="nonlinear"``: the ERLS model
``M(x) x'' = f(x, x') + b (T + ripple + disturbance)``, the drive's speed PI
and current lag in continuous time (state I, T) and the same digital position
loop of `servo.Servo` sampled every ``h``, its speed reference (and the ripple)
held between samples; the torque limit clips the command continuously. Between two sample instants
the first-order system in y = [x, x', I, T] is integrated by
``solve_ivp(method="Radau")`` at ``rtol = 1e-9``; the integration restarts at
every sample because the held speed reference jumps there. It exists to measure the
accuracy of the generalized-alpha plant, not for production runs (it is
one to two orders of magnitude slower).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from ..mechanics.fourbar import FourBar, FourBarParams
from .model import OUTPUTS
from .servo import Servo, ServoGains


def _atol(n_elastic: int, scale: float = 1.0) -> np.ndarray:
    """Absolute tolerances of y = [u, q, u', q', I, T] [m, rad, m/s, rad/s, N.m].

    With ``scale = 1``: 1e-11 m on u (strain rows are < 0.3 /m, so < 3e-12 in
    strain, 1e-6 of the peak dynamic strain of the paper's maneuver), 1e-10 rad
    on q, 1e-8 on the rates and the drive torques.
    """
    return scale * np.concatenate([np.full(n_elastic, 1e-11), [1e-10], np.full(n_elastic, 1e-8), [1e-8],
                                   [1e-8, 1e-8]])


def simulate_reference(q_ref, t_end: float, params: FourBarParams | None = None,
                       servo: ServoGains | None = None, q0: float = 0.0, h: float = 1e-3,
                       rtol: float = 1e-9, torque_disturbance: float = 0.0, use_jac: bool = True,
                       atol_scale: float = 1.0) -> dict:
    """Radau solution at the sample instants 0, h, ..., t_end.

    Parameters
    ----------
    q_ref : callable or float
        Reference [rad] as a function of time, sampled at each instant and held.
    t_end : float
        End time [s].
    params : FourBarParams, optional
    servo : ServoGains, optional
    q0 : float
        Initial crank angle [rad] (static equilibrium, at rest).
    h : float
        Servo sample period [s].
    rtol : float
        Radau relative tolerance.

    Returns
    -------
    dict
        Arrays ``t`` and the `plant.OUTPUTS` (q unquantized unless the encoder
        is on, as in the plant), plus ``nfev`` (total right-hand-side calls).
    """
    model = FourBar(params=(params or FourBarParams()).validate())
    drive = Servo(servo)
    g = drive.gains
    reference = q_ref if callable(q_ref) else (lambda t, value=float(q_ref): value)
    u_static, holding = model.static_equilibrium(q0)
    e = u_static.size
    n = e + 1
    y = np.concatenate([u_static, [q0], np.zeros(n), [holding, holding]])
    drive.reset(q0, holding)
    tc, kpv, ki, limit = g.T_current, g.Kpv, g.Kpv / g.Tiv, g.torque_limit
    atol = _atol(e, atol_scale)
    held = {"external": 0.0}

    def rhs(t, y):
        x, v, integral, torque = y[:n], y[n:2 * n], y[-2], y[-1]
        mass, force = model.evaluate(x[-1], v[-1], x[:-1], v[:-1])
        force = force.copy()
        force[-1] += torque + held["external"]
        error = drive.omega_ref - v[-1]
        command = kpv * error + integral
        d_integral = ki * error
        if abs(command) > limit:  # clipped command; integral frozen while it pushes into the limit
            if (command > 0.0) == (error > 0.0):
                d_integral = 0.0
            command = math.copysign(limit, command)
        d_torque = (command - torque) / tc
        return np.concatenate([v, np.linalg.solve(mass, force), [d_integral, d_torque]])

    def jac(t, y):
        x, v = y[:n], y[n:2 * n]
        mass, _ = model.evaluate(x[-1], v[-1], x[:-1], v[:-1])
        damping, stiffness = model.tangent(x[-1], v[-1], x[:-1], v[:-1])
        m_inv = np.linalg.inv(mass)
        j = np.zeros((2 * n + 2, 2 * n + 2))
        j[:n, n:2 * n] = np.eye(n)
        j[n:2 * n, :n] = -m_inv @ stiffness
        j[n:2 * n, n:2 * n] = -m_inv @ damping
        j[n:2 * n, -1] = m_inv[:, -1]
        j[-1, -1] = -1.0 / tc
        j[-2, 2 * n - 1] = -ki  # the unclipped loop; Radau only needs an approximate Jacobian
        j[-1, 2 * n - 1] = -kpv / tc
        j[-1, -2] = 1.0 / tc
        return j

    steps = int(round(t_end / h))
    times = h * np.arange(steps + 1)
    record = {name: np.empty(steps + 1) for name in OUTPUTS}
    nfev = 0
    first_step = None

    def store(k, y):
        q, qd = y[n - 1], y[2 * n - 1]
        strains = model.strains(q, y[:e])
        values = (drive.measure(q), qd, strains[0], strains[1], strains[2], y[-1] + drive.ripple(q),
                  float(model.kinematics(q).phi[2]))
        for name, value in zip(OUTPUTS, values):
            record[name][k] = value

    store(0, y)
    for k in range(steps):
        q, qd = y[n - 1], y[2 * n - 1]
        drive.integral, drive.torque = y[-2], y[-1]
        drive.sample(reference(times[k]), drive.measure(q), qd, h)
        held["external"] = torque_disturbance + drive.ripple(q)
        sol = solve_ivp(rhs, (times[k], times[k + 1]), y, method="Radau", rtol=rtol, atol=atol, jac=jac if use_jac else None,
                        first_step=first_step)
        if not sol.success:
            raise RuntimeError(f"Radau failed at t = {times[k]:g} s: {sol.message}")
        nfev += sol.nfev
        y = sol.y[:, -1]
        if sol.t.size > 2:
            first_step = min(h, float(np.diff(sol.t)[-1]))
        store(k + 1, y)
    record["t"] = times
    record["nfev"] = nfev
    return record
