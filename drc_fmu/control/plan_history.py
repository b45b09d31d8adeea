"""Bounded history of a planner's output, evaluated at l = t - tau (planner-input mode).

In planner-input mode the DRC does not know the plan in advance: at every
communication point t_k the user's planner writes q_plan(t_k) and
qd_plan(t_k) (r values each), and the DRC needs q_plan(l) and
beta = dq_plan/dl at l = t - tau, in the past for tau > 0. This module keeps
the last `capacity` samples and evaluates them (the C FMU does the same, in
the same order of operations):

- between two samples: cubic Hermite interpolation of (q, qd), so position and
  velocity are consistent (beta is the derivative of q) and a cubic plan is
  reproduced exactly;
- l after the latest sample (tau < 0, the future the paper allows, and the
  inner RK4 stages of the current sample): first-order extrapolation from the
  latest sample, q + qd (l - t_k), beta = qd (the planner's own prediction of
  where it is heading; nothing else about the future is known);
- l before the first sample of the run: rest at the first sample (q, beta = 0),
  as the built-in plan holds q_start before t_start;
- l before the oldest sample *kept*, once older ones were dropped: an error
  (`PlanHistoryError`): the delay outgrew the buffer and any value would be
  invented. Build the controller with a larger history.
"""

from __future__ import annotations

from bisect import bisect_right


class PlanHistoryError(ValueError):
    """The law asked for the plan before the oldest sample still kept."""


class PlanHistory:
    """The last `capacity` plan samples (t, q[1..r], qd[1..r]).

    Parameters
    ----------
    r : int
        Number of planned joints.
    capacity : int
        Samples kept (>= 2).
    """

    def __init__(self, r: int, capacity: int):
        self.r = r
        self.capacity = capacity
        self.reset(0.0, [0.0] * r)

    def reset(self, t0: float, q0) -> None:
        """Only the rest sample (t0, q0, qd = 0)."""
        self._t = [float(t0)]
        self._q = [tuple(float(x) for x in q0)]
        self._qd = [(0.0,) * self.r]
        self._first = 0           # index of the oldest kept sample in the lists
        self.dropped = False      # True once a sample fell out of the window

    def get_state(self):
        lo = self._first
        return (self._t[lo:], self._q[lo:], self._qd[lo:], self.dropped)

    def set_state(self, state) -> None:
        t, q, qd, self.dropped = state
        self._t, self._q, self._qd, self._first = list(t), list(q), list(qd), 0

    @property
    def latest_time(self) -> float:
        return self._t[-1]

    @property
    def oldest_time(self) -> float:
        return self._t[self._first]

    def append(self, t: float, q, qd):
        """Add the plan sample of communication point t [s]; a sample at the latest time replaces it.

        Returns a token for :meth:`undo` (used when the step that added the sample fails).
        """
        q = tuple(float(x) for x in q)
        qd = tuple(float(x) for x in qd)
        token = (self._first, self.dropped, len(self._t), self._q[-1], self._qd[-1])
        if t == self._t[-1]:
            self._q[-1], self._qd[-1] = q, qd
            return token
        if t < self._t[-1]:
            raise PlanHistoryError(f"plan sample at t = {t!r} s is before the latest one "
                                   f"({self._t[-1]!r} s): time must not go backwards")
        if self._first > self.capacity:     # compact now and then (amortized O(1)), keeping the last dropped
            lo = self._first - 1
            self._t, self._q, self._qd, self._first = self._t[lo:], self._q[lo:], self._qd[lo:], 1
            token = (self._first, self.dropped, len(self._t), self._q[-1], self._qd[-1])
        self._t.append(float(t))
        self._q.append(q)
        self._qd.append(qd)
        if len(self._t) - self._first > self.capacity:
            self._first += 1
            self.dropped = True
        return token

    def undo(self, token) -> None:
        """Back to the history before the `append` that returned `token`."""
        self._first, self.dropped, size, q, qd = token
        del self._t[size:], self._q[size:], self._qd[size:]
        self._q[-1], self._qd[-1] = q, qd

    def _segment(self, l):
        """Index k of the sample starting the segment that contains l, -1 before, len-1 after."""
        t = self._t
        if l >= t[-1]:
            return len(t) - 1
        if l < t[self._first]:
            if self.dropped:
                raise PlanHistoryError(
                    f"the law needs the plan at l = {l!r} s, {t[self._first] - l:.6g} s before the "
                    f"oldest sample kept (history = {self.capacity} samples): the delay tau outgrew "
                    "the buffer; build the controller with a larger history")
            return -1
        return bisect_right(t, l, self._first) - 1

    def at(self, l: float):
        """(q [r], beta [r]) of the plan at l [s]."""
        k = self._segment(l)
        if k < 0:
            return list(self._q[self._first]), [0.0] * self.r
        if k == len(self._t) - 1:
            d = l - self._t[k]
            q, qd = self._q[k], self._qd[k]
            return [q[i] + qd[i] * d for i in range(self.r)], list(qd)
        return self._hermite(k, l, True)

    def beta(self, l: float):
        """beta = dq_plan/dl [r] at l [s]."""
        k = self._segment(l)
        if k < 0:
            return [0.0] * self.r
        if k == len(self._t) - 1:
            return list(self._qd[k])
        return self._hermite(k, l, False)[1]

    def accel(self, l: float):
        """d2q_plan/dl2 [r] at l [s]: the Hermite segment's second derivative (0 before and after)."""
        k = self._segment(l)
        if k < 0 or k == len(self._t) - 1:
            return [0.0] * self.r
        ta, tb = self._t[k], self._t[k + 1]
        dt = tb - ta
        s = (l - ta) / dt
        qa, qb, va, vb = self._q[k], self._q[k + 1], self._qd[k], self._qd[k + 1]
        e00 = (12.0 * s - 6.0) / (dt * dt)
        e10 = (6.0 * s - 4.0) / dt
        e11 = (6.0 * s - 2.0) / dt
        return [e00 * (qa[i] - qb[i]) + e10 * va[i] + e11 * vb[i] for i in range(self.r)]

    def _hermite(self, k, l, with_position):
        ta, tb = self._t[k], self._t[k + 1]
        dt = tb - ta
        s = (l - ta) / dt
        s2 = s * s
        qa, qb, va, vb = self._q[k], self._q[k + 1], self._qd[k], self._qd[k + 1]
        # derivatives of the Hermite basis, per unit l
        d00 = (6.0 * s2 - 6.0 * s) / dt
        d10 = 3.0 * s2 - 4.0 * s + 1.0
        d11 = 3.0 * s2 - 2.0 * s
        beta = [d00 * (qa[i] - qb[i]) + d10 * va[i] + d11 * vb[i] for i in range(self.r)]
        if not with_position:
            return None, beta
        s3 = s2 * s
        h00 = 2.0 * s3 - 3.0 * s2 + 1.0
        h10 = (s3 - 2.0 * s2 + s) * dt
        h01 = 3.0 * s2 - 2.0 * s3
        h11 = (s3 - s2) * dt
        q = [h00 * qa[i] + h10 * va[i] + h01 * qb[i] + h11 * vb[i] for i in range(self.r)]
        return q, beta
