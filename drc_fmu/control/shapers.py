"""Input shapers (ZV, ZVD, EI) for one lightly damped mode, and the mode they are designed on.

An input shaper is a sequence of impulses (A_i, t_i), sum A_i = 1, convolved
with the planned reference: q_shaped(t) = sum_i A_i q_plan(t - t_i). For a
second-order mode with natural frequency omega [rad/s] and damping ratio zeta
driven by that reference, the residual vibration of the shaped command
relative to the unshaped one is (Singer and Seering 1990)

    V(omega, zeta) = exp(-zeta omega t_N) sqrt(C^2 + S^2),
    C = sum_i A_i exp(zeta omega t_i) cos(omega_d t_i),
    S = sum_i A_i exp(zeta omega t_i) sin(omega_d t_i),   omega_d = omega sqrt(1 - zeta^2).

- **ZV** (Singer and Seering 1990): V = 0 at the design mode; two impulses, T_d / 2 long.
- **ZVD** (Singer and Seering 1990): V = 0 and dV/domega = 0 there; three impulses, T_d long.
- **EI**, extra-insensitive (Singhose, Seering and Singer 1994; Singhose et al. 1997):
  V = V_tol (5 %) at the design mode, a local maximum there, and V = 0 at two
  frequencies either side of it, which widens the band with V <= V_tol to about
  +-20 % for V_tol = 5 %. Three impulses; the times and amplitudes are solved
  exactly for the mode's damping (6 equations in A_1, A_2, t_2, t_3 and the two
  zero frequencies, `scipy.optimize.fsolve`), started from the closed form of
  the undamped EI, A = [(1+V)/4, (1-V)/2, (1+V)/4], t = [0, T/2, T].

The design mode of this project is the first mode of the *closed* loop (plant
+ servo) linearized at the paper's posture: :func:`closed_loop_first_mode`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SHAPERS = ("zv", "zvd", "ei")
DEFAULT_V_TOL = 0.05
"""Vibration tolerance of the EI shaper at its design frequency (5 %, Singhose's usual value)."""


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence: amplitudes [1] (sum 1) and times [s] (first 0, increasing)."""

    name: str
    amplitudes: tuple
    times: tuple

    @property
    def duration(self) -> float:
        """Time of the last impulse [s]: what the shaper adds to the move."""
        return float(self.times[-1])


def _damped(omega: float, zeta: float) -> tuple[float, float]:
    if not (omega > 0.0 and math.isfinite(omega)):
        raise ValueError(f"omega = {omega!r} rad/s must be a finite number in (0, inf)")
    if not 0.0 <= zeta < 1.0:
        raise ValueError(f"zeta = {zeta!r} is outside the allowed range [0, 1) (an underdamped mode)")
    root = math.sqrt(1.0 - zeta * zeta)
    return math.exp(-zeta * math.pi / root), float(2.0 * math.pi / (omega * root))


def zv(omega: float, zeta: float) -> Shaper:
    """Zero-vibration shaper for a mode omega [rad/s], zeta [1]."""
    k, period = _damped(omega, zeta)
    return Shaper("zv", (1.0 / (1.0 + k), k / (1.0 + k)), (0.0, float(0.5 * period)))


def zvd(omega: float, zeta: float) -> Shaper:
    """Zero-vibration-and-derivative shaper for a mode omega [rad/s], zeta [1]."""
    k, period = _damped(omega, zeta)
    d = (1.0 + k) * (1.0 + k)
    return Shaper("zvd", (1.0 / d, 2.0 * k / d, k * k / d), (0.0, float(0.5 * period), float(period)))


def residual_vibration(shaper: Shaper, omega, zeta: float):
    """V(omega, zeta) of the shaper [1] (vectorized over omega [rad/s]); 1 = unshaped."""
    omega = np.asarray(omega, dtype=float)
    a = np.asarray(shaper.amplitudes, dtype=float)
    t = np.asarray(shaper.times, dtype=float)
    wd = omega[..., None] * math.sqrt(1.0 - zeta * zeta)
    growth = np.exp(zeta * omega[..., None] * (t - t[-1]))
    c = np.sum(a * growth * np.cos(wd * t), axis=-1)
    s = np.sum(a * growth * np.sin(wd * t), axis=-1)
    return np.hypot(c, s)


def ei(omega: float, zeta: float, v_tol: float = DEFAULT_V_TOL) -> Shaper:
    """Extra-insensitive shaper: V = v_tol (a hump) at omega [rad/s], zeros either side."""
    from scipy.optimize import fsolve

    if not 0.0 < v_tol < 0.25:
        raise ValueError(f"v_tol = {v_tol!r} is outside the allowed range (0, 0.25)")
    _, period = _damped(omega, zeta)
    root = math.sqrt(1.0 - zeta * zeta)

    def cs(a1, a2, t2, t3, w):
        a = (a1, a2, 1.0 - a1 - a2)
        t = (0.0, t2, t3)
        wd = w * root
        c = sum(ai * math.exp(zeta * w * (ti - t3)) * math.cos(wd * ti) for ai, ti in zip(a, t))
        s = sum(ai * math.exp(zeta * w * (ti - t3)) * math.sin(wd * ti) for ai, ti in zip(a, t))
        return c, s

    def equations(x):
        a1, a2, t2, t3, w_lo, w_hi = x
        c0, s0 = cs(a1, a2, t2, t3, omega)
        dw = 1e-6 * omega
        v_plus = math.hypot(*cs(a1, a2, t2, t3, omega + dw))
        v_minus = math.hypot(*cs(a1, a2, t2, t3, omega - dw))
        lo, hi = cs(a1, a2, t2, t3, w_lo), cs(a1, a2, t2, t3, w_hi)
        return [math.hypot(c0, s0) - v_tol, (v_plus - v_minus) / (2.0 * dw) * omega, *lo, *hi]

    # undamped closed form; its zeros sit where cos(w T / 2) = -(1 - V) / (1 + V)
    z = math.acos(-(1.0 - v_tol) / (1.0 + v_tol)) / math.pi
    start = [(1.0 + v_tol) / 4.0, (1.0 - v_tol) / 2.0, 0.5 * period, period, z * omega, (2.0 - z) * omega]
    x, info, ok, msg = fsolve(equations, start, full_output=True, xtol=1e-13)
    a1, a2, t2, t3 = x[:4]
    if ok != 1 or max(abs(r) for r in info["fvec"]) > 1e-9 or not 0.0 < t2 < t3:
        raise ValueError(f"EI shaper for omega = {omega} rad/s, zeta = {zeta}, v_tol = {v_tol}: "
                         f"no solution ({msg})")
    return Shaper("ei", (float(a1), float(a2), float(1.0 - a1 - a2)), (0.0, float(t2), float(t3)))


def ei_closed_form(omega: float, zeta: float, v_tol: float = DEFAULT_V_TOL) -> Shaper:
    """EI in closed form: the undamped EI's amplitudes weighted by the damping, times 0, T_d/2, T_d.

    A = [(1+V)/4, (1-V)/2 K, (1+V)/4 K^2] / sum, K = exp(-zeta pi / sqrt(1 - zeta^2)): exact for
    zeta = 0 and the usual approximation for light damping (as motion firmware computes it on
    the fly). The built-in plan of the DRC uses it because the C law computes it from the FMU's
    parameters in a few operations, bit for bit as here; `ei` solves the damped conditions
    exactly (for the paper loop's mode, zeta = 0.058, the amplitudes differ by < 0.006 and V at
    the mode is 4.0 % instead of 5 %).
    """
    if not 0.0 < v_tol < 0.25:
        raise ValueError(f"v_tol = {v_tol!r} is outside the allowed range (0, 0.25)")
    k, period = _damped(omega, zeta)
    a = (0.25 * (1.0 + v_tol), 0.5 * (1.0 - v_tol) * k, 0.25 * (1.0 + v_tol) * k * k)
    total = a[0] + a[1] + a[2]
    return Shaper("ei", (a[0] / total, a[1] / total, a[2] / total), (0.0, float(0.5 * period), float(period)))


def plan_shaper(name: str, omega: float, zeta: float, v_tol: float = DEFAULT_V_TOL) -> Shaper | None:
    """The shaper of the DRC's built-in plan (`DRCParameters.shaper`): None for "none".

    ZV and ZVD as `zv`, `zvd`; EI in closed form (`ei_closed_form`). Every one is a few float
    operations that the C law repeats exactly.
    """
    if name == "none":
        return None
    if name == "ei":
        return ei_closed_form(omega, zeta, v_tol)
    return design(name, omega, zeta)


def design(name: str, omega: float, zeta: float) -> Shaper:
    """Shaper `name` ("zv", "zvd", "ei") for a mode omega [rad/s], zeta [1]."""
    makers = {"zv": zv, "zvd": zvd, "ei": ei}
    if name not in makers:
        raise ValueError(f"shaper = {name!r} must be one of {', '.join(SHAPERS)}")
    return makers[name](omega, zeta)


def closed_loop_first_mode(params=None, gains=None, q_e: float | None = None,
                           h: float | None = None) -> tuple[float, float]:
    """Natural frequency [rad/s] and damping ratio [1] of the closed loop's first elastic mode.

    The lowest oscillatory pole (damping ratio < 0.5, which leaves the servo's own
    real/overdamped poles out) of `drc_fmu.plant.servo.closed_loop_eigenvalues` on
    ``FourBar(params).linearize(q_e)``; defaults: paper parameters, default servo,
    the paper's posture `PAPER_Q_E`, continuous time (h = None).
    """
    from ..mechanics.fourbar import FourBar
    from ..plant.servo import ServoGains, closed_loop_eigenvalues

    if q_e is None:
        from ..mechanics.fourbar_params import PAPER_Q_E as q_e
    lin = FourBar(params=params).linearize(q_e)
    eig = closed_loop_eigenvalues(lin, gains if gains is not None else ServoGains(), h)
    modes = [(abs(z), -z.real / abs(z)) for z in eig if z.imag > 1e-9 and -z.real / abs(z) < 0.5]
    if not modes:
        raise ValueError("the closed loop has no lightly damped oscillatory mode to shape")
    return min(modes)
