"""Open-loop reference planners as Blocks (`drc_cosim.blocks.Block`): the DRC's alternatives.

Every planner here is a digital reference generator with the DRC's own
outputs and timing, so that it drops into the same `interconnect` loop in the
DRC's place and drives the same plant and servo:

- outputs ``q_ref`` [rad], ``qd_ref`` [rad/s], ``tau`` [s] (always 0), ``l`` [s] (= t),
  ``beta`` [rad/s] (= qd_ref); no inputs (open loop);
- samples on the grid t_n = t0 + n * sample_period; ``step(t, h)`` returns the
  reference at the last sample instant <= t + h (zero-order hold), exactly as
  `DelayedReferenceControl` with ``drc_enabled = False`` does.

Planners:

- :class:`PlannedReference`: a `MotionLaw` as planned (trapezoid, 3-4-5, cycloidal),
  optionally stretched in time (:func:`stretched`).
- :class:`ShapedReference`: a `MotionLaw` convolved with an input shaper
  (`drc_fmu.control.shapers`): q(t) = sum_i A_i q_plan(t - t_i). The shaped
  move ends the shaper's duration after the planned one.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Mapping

from .motion import MotionLaw, _shape_scalar
from .shapers import Shaper

OUTPUTS = ("q_ref", "qd_ref", "tau", "l", "beta")


def stretched(law: MotionLaw, t_motion: float) -> MotionLaw:
    """The same law (profile, start, end points) over `t_motion` [s] instead of ``law.t_motion``."""
    return replace(law, t_motion=float(t_motion))


class _SampledReference:
    """Zero-order-hold sampling of ``self._at(t) -> (q, qd)`` on the sample grid."""

    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = OUTPUTS

    def __init__(self, sample_period: float = 1e-3, t0: float = 0.0):
        if not (sample_period > 0.0 and math.isfinite(sample_period)):
            raise ValueError(f"sample_period = {sample_period!r} s is outside the allowed range (0, inf)")
        self.sample_period = float(sample_period)
        self.reset(t0)

    def _at(self, t: float) -> tuple[float, float]:
        raise NotImplementedError

    def reset(self, t0: float = 0.0) -> None:
        self.t0 = float(t0)
        self._n = 0

    def output(self) -> dict[str, float]:
        t = self.t0 + self._n * self.sample_period
        q, qd = self._at(t)
        return {"q_ref": q, "qd_ref": qd, "tau": 0.0, "l": t, "beta": qd}

    def step(self, t: float, h: float, inputs: Mapping[str, float] | None = None) -> dict[str, float]:
        # the same grid snapping as the DRC: sample instants within 1e-6 samples of t + h count
        self._n = max(self._n, math.floor((t + h - self.t0) / self.sample_period + 1e-6))
        return self.output()

    def get_state(self):
        return (self.t0, self._n)

    def set_state(self, state) -> None:
        self.t0, self._n = state

    @property
    def t_end(self) -> float:
        """Planned end of the reference's motion [s]."""
        raise NotImplementedError


class PlannedReference(_SampledReference):
    """The planned motion law, sampled (the reference the DRC would delay).

    Parameters
    ----------
    law : MotionLaw
        Planned move (any profile of `drc_fmu.control.motion.PROFILES`).
    sample_period : float
        Sample period of the reference generator [s] (the DRC's 1 ms).
    """

    def __init__(self, law: MotionLaw, sample_period: float = 1e-3, t0: float = 0.0):
        self.law = law
        super().__init__(sample_period, t0)

    def _at(self, t):
        return self.law.at(t)

    @property
    def t_end(self) -> float:
        return self.law.t_end


class ShapedReference(_SampledReference):
    """A motion law convolved with an input shaper: q(t) = sum_i A_i q_plan(t - t_i).

    Parameters
    ----------
    law : MotionLaw
        The planned move.
    shaper : Shaper
        Impulse sequence (amplitudes sum to 1, so the end point is unchanged).
    sample_period : float
        Sample period [s].
    """

    def __init__(self, law: MotionLaw, shaper: Shaper, sample_period: float = 1e-3, t0: float = 0.0):
        if abs(sum(shaper.amplitudes) - 1.0) > 1e-9:
            raise ValueError(f"shaper {shaper.name}: amplitudes sum to {sum(shaper.amplitudes)!r}, must be 1")
        self.law = law
        self.shaper = shaper
        self._pulses = tuple(zip(map(float, shaper.amplitudes), map(float, shaper.times)))
        if type(law) is MotionLaw:   # `MotionLaw.at` written out per impulse: the same operations, no call
            self._law = (law.t_start, law.t_motion, law.q_start, law.q_end, law._dq, law._kind, law._a,
                         law._vmax, law._amax)
            self._at = self._at_inline
        super().__init__(sample_period, t0)

    def _at(self, t):
        q = qd = 0.0
        for a, delay in self._pulses:
            qi, qdi = self.law.at(t - delay)
            q += a * qi
            qd += a * qdi
        return q, qd

    def _at_inline(self, t):
        t_start, t_motion, q_start, q_end, dq, kind, acc, vmax, amax = self._law
        q = qd = 0.0
        for a, delay in self._pulses:
            u = (t - delay - t_start) / t_motion
            if u <= 0.0:
                q += a * q_start   # the speed term a * 0.0 would leave qd as it is (qd is never -0.0)
            elif u >= 1.0:
                q += a * q_end
            else:
                sh, dsh = _shape_scalar(kind, u, acc, vmax, amax)
                q += a * (q_start + dq * sh)
                qd += a * (dq * dsh / t_motion)
        return q, qd

    @property
    def t_end(self) -> float:
        return self.law.t_end + self.shaper.duration
