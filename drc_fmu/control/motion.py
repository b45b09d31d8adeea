"""Rest-to-rest motion laws q_ref(l) for the DRC position planner.

A motion law moves one joint from ``q_start`` to ``q_end`` in ``t_motion``
seconds, starting at ``t_start``; before the motion it holds ``q_start``, after
it holds ``q_end`` (exactly, not ``q_start + dq * 1.0``). Its argument is the
action reference parameter l [s] of the DRC (eq. (7): l = t - tau), not the
time, so "velocity" means dq_ref/dl = beta [rad/s] and "acceleration" means
d2q_ref/dl2 [rad/s^2].

Every law is a dimensionless shape s(u), u = (l - t_start) / t_motion in [0, 1],
with s(0) = 0, s(1) = 1, s'(0) = s'(1) = 0:

- ``trapezoidal``: piecewise constant acceleration (trapezoidal speed), the
  acceleration and deceleration phases each last ``accel_fraction`` of the
  motion time; ``accel_fraction = 0.5`` is the triangular speed profile.
- ``poly345``: s = 10 u^3 - 15 u^4 + 6 u^5 (zero end accelerations).
- ``cycloidal``: s = u - sin(2 pi u) / (2 pi) (zero end accelerations).

Two evaluation paths share the parameters: :meth:`MotionLaw.evaluate` works on
arrays (numpy, for analysis and tests) and :meth:`MotionLaw.at` on one float
(plain ``math``, the controller's hot path); the tests check they agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import check, spec

PROFILES = ("trapezoidal", "poly345", "cycloidal")
"""Motion law names; the FMU's Integer ``profile`` is the index into this tuple."""

DEFAULT_ACCEL_FRACTION = 1.0 / 3.0
"""Equal thirds (accelerate, cruise, decelerate): the paper does not give the split."""

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class MotionLaw:
    """Rest-to-rest motion law q_ref(l).

    Parameters
    ----------
    q_start, q_end : float
        Initial and final position [rad].
    t_start : float
        Value of l at which the motion starts [s].
    t_motion : float
        Duration of the motion in l [s], > 0.
    profile : str
        One of :data:`PROFILES`.
    accel_fraction : float
        Trapezoidal: fraction of ``t_motion`` spent accelerating (and the
        same decelerating), in (0, 0.5]; checked but unused by the others.

    The declared defaults are the paper's move (section 4.2), named
    :data:`PAPER_MOVE`; ranges come from the declaration (`drc_fmu.params`).

    Raises
    ------
    ValueError
        If a parameter is outside its range (message names it and the range).
    """

    q_start: float = spec(0.0, unit="rad", description="initial position")
    q_end: float = spec(0.7, unit="rad", description="final position")
    t_start: float = spec(0.5, unit="s", description="value of l at which the motion starts")
    t_motion: float = spec(0.6, unit="s", low=0.0, low_open=True, description="duration of the motion in l")
    profile: str = spec("trapezoidal", choices=PROFILES, description="normalized motion law")
    # Checked for every profile so that one declared FMU range holds.
    accel_fraction: float = spec(DEFAULT_ACCEL_FRACTION, low=0.0, low_open=True, high=0.5,
                                 description="trapezoidal: fraction of t_motion accelerating "
                                             "(0.5 = triangular speed)")

    def __post_init__(self):
        check(self)
        # Plain-float constants for the scalar hot path.
        a = float(self.accel_fraction)
        object.__setattr__(self, "_dq", float(self.q_end) - float(self.q_start))
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_vmax", 1.0 / (1.0 - a))      # peak of s'(u)
        object.__setattr__(self, "_amax", 1.0 / (a * (1.0 - a)))  # |s''(u)|
        object.__setattr__(self, "_kind", PROFILES.index(self.profile))

    @property
    def t_end(self):
        """Value of l at which the motion ends [s]."""
        return self.t_start + self.t_motion

    @property
    def peak_velocity(self):
        """Largest |dq_ref/dl| of the law [rad/s]."""
        peak_shape = (self._vmax, 1.875, 2.0)[self._kind]
        return abs(self._dq) * peak_shape / self.t_motion

    # ----------------------------------------------------------- scalar path
    def at(self, l):
        """Position [rad] and velocity beta [rad/s] at one value of l [s].

        Plain floats (``math``), about a microsecond: the DRC calls it four
        times per RK4 sample.
        """
        u = (l - self.t_start) / self.t_motion
        if u <= 0.0:
            return self.q_start, 0.0
        if u >= 1.0:
            return self.q_end, 0.0
        s, ds = _shape_scalar(self._kind, u, self._a, self._vmax, self._amax)
        return self.q_start + self._dq * s, self._dq * ds / self.t_motion

    def velocity_function(self):
        """A plain-float function l -> beta [rad/s], specialised for this law.

        The DRC evaluates beta four times per RK4 sample; binding the constants
        once makes that a handful of float operations.
        """
        t0, duration, kind = float(self.t_start), float(self.t_motion), self._kind
        scale = self._dq / duration
        if kind == 0:
            k_acc, k_cruise, lo, hi = scale * self._amax, scale * self._vmax, self._a, 1.0 - self._a

            def beta(l):
                u = (l - t0) / duration
                if u <= 0.0 or u >= 1.0:
                    return 0.0
                if u < lo:
                    return k_acc * u
                if u > hi:
                    return k_acc * (1.0 - u)
                return k_cruise
            return beta

        def beta(l):
            u = (l - t0) / duration
            if u <= 0.0 or u >= 1.0:
                return 0.0
            return scale * _shape_scalar(kind, u, 0.0, 0.0, 0.0)[1]
        return beta

    def velocity_at(self, l):
        """Velocity beta = dq_ref/dl [rad/s] at one value of l [s]."""
        return self.at(l)[1]

    def acceleration_at(self, l):
        """d2q_ref/dl2 [rad/s^2] at one value of l [s] (plain floats; 0 outside the motion)."""
        u = (l - self.t_start) / self.t_motion
        if u <= 0.0 or u >= 1.0:
            return 0.0
        if self._kind == 0:
            dds = self._amax if u < self._a else (-self._amax if u > 1.0 - self._a else 0.0)
        elif self._kind == 1:
            dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
        else:
            dds = _TWO_PI * math.sin(_TWO_PI * u)
        return self._dq * dds / (self.t_motion * self.t_motion)

    # ------------------------------------------------------------ array path
    def evaluate(self, l):
        """Position, velocity and acceleration at l (scalar or array) [s].

        Returns
        -------
        q, dq_dl, d2q_dl2 : numpy.ndarray
            [rad], [rad/s], [rad/s^2], the shape of ``l``.
        """
        l = np.asarray(l, dtype=float)
        u = (l - self.t_start) / self.t_motion
        inside = (u > 0.0) & (u < 1.0)
        uc = np.clip(u, 0.0, 1.0)
        s, ds, dds = _shape_array(self._kind, uc, self._a, self._vmax, self._amax)
        q = np.where(u <= 0.0, self.q_start,
                     np.where(u >= 1.0, self.q_end, self.q_start + self._dq * s))
        qd = np.where(inside, self._dq * ds / self.t_motion, 0.0)
        qdd = np.where(inside, self._dq * dds / self.t_motion ** 2, 0.0)
        return q, qd, qdd

    def position(self, l):
        """q_ref(l) [rad] for scalar or array l [s]."""
        return self.evaluate(l)[0]

    def velocity(self, l):
        """dq_ref/dl [rad/s] for scalar or array l [s]."""
        return self.evaluate(l)[1]

    def acceleration(self, l):
        """d2q_ref/dl2 [rad/s^2] for scalar or array l [s]."""
        return self.evaluate(l)[2]


PAPER_MOVE = MotionLaw()
"""The paper's maneuver (section 4.2): 0 -> 0.7 rad in 0.6 s from l = 0.5 s, trapezoidal speed in
equal thirds. The one home of these numbers: everything else reads them from here."""


@dataclass(frozen=True)
class MoveSequence:
    """Consecutive rest-to-rest moves, as a machine's own planner runs them (planner-input mode).

    Each `MotionLaw` starts at rest where the previous one ended, no earlier
    than its end: q(t) = q_start of the first move plus the displacement of
    every move up to t.

    Parameters
    ----------
    moves : tuple of MotionLaw
        In time order; ``moves[i].q_start == moves[i-1].q_end`` and
        ``moves[i].t_start >= moves[i-1].t_end``.
    """

    moves: tuple

    def __post_init__(self):
        if not self.moves:
            raise ValueError("moves must hold at least one MotionLaw")
        for i, (a, b) in enumerate(zip(self.moves, self.moves[1:])):
            if b.q_start != a.q_end or b.t_start < a.t_end:
                raise ValueError(f"move {i + 2} must start at rest where move {i + 1} ends: q_start = "
                                 f"{b.q_start!r} rad (needs {a.q_end!r}), t_start = {b.t_start!r} s "
                                 f"(needs >= {a.t_end!r})")

    @classmethod
    def back_and_forth(cls, q_a: float, q_b: float, count: int, t_first: float, t_motion: float,
                       dwell: float, profile: str = "trapezoidal") -> "MoveSequence":
        """`count` moves q_a -> q_b -> q_a ..., each `t_motion` [s], `dwell` [s] at rest between them."""
        moves, q0, q1 = [], q_a, q_b
        for i in range(count):
            moves.append(MotionLaw(q_start=q0, q_end=q1, t_start=t_first + i * (t_motion + dwell),
                                   t_motion=t_motion, profile=profile))
            q0, q1 = q1, q0
        return cls(tuple(moves))

    def at(self, t: float) -> tuple[float, float]:
        """Position [rad] and velocity [rad/s] of the sequence at time t [s]."""
        q, qd = self.moves[0].q_start, 0.0
        for law in self.moves:
            if t <= law.t_start:
                break
            qi, vi = law.at(t)
            q, qd = qi, vi
        return q, qd


def _shape_scalar(kind, u, a, vmax, amax):
    """Shape s(u) and s'(u) for 0 < u < 1 (plain floats)."""
    if kind == 0:
        if u < a:
            return 0.5 * amax * u * u, amax * u
        if u > 1.0 - a:
            w = 1.0 - u
            return 1.0 - 0.5 * amax * w * w, amax * w
        return 0.5 * amax * a * a + vmax * (u - a), vmax
    if kind == 1:
        u2 = u * u
        w = 1.0 - u
        return u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (w * w)
    return u - math.sin(_TWO_PI * u) / _TWO_PI, 1.0 - math.cos(_TWO_PI * u)


def _shape_array(kind, u, a, vmax, amax):
    """Shape s, s', s'' on an array u clipped to [0, 1]."""
    if kind == 0:
        w = 1.0 - u
        accel, decel = u < a, u > 1.0 - a
        s = np.where(accel, 0.5 * amax * u * u,
                     np.where(decel, 1.0 - 0.5 * amax * w * w,
                              0.5 * amax * a * a + vmax * (u - a)))
        ds = np.where(accel, amax * u, np.where(decel, amax * w, vmax))
        dds = np.where(accel, amax, np.where(decel, -amax, 0.0))
        return s, ds, dds
    if kind == 1:
        return (u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u),
                30.0 * u * u * (1.0 - u) ** 2,
                60.0 * u * (1.0 - u) * (1.0 - 2.0 * u))
    return (u - np.sin(_TWO_PI * u) / _TWO_PI,
            1.0 - np.cos(_TWO_PI * u),
            _TWO_PI * np.sin(_TWO_PI * u))
