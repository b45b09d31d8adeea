"""The additive reference correction dq: band-limited strain feedback that keeps acting at rest.

The paper's DRC acts through the plan's speed (its gain is 0 at rest), so it cannot touch the
vibration left at arrival, a disturbance after the move or vibration present before it. The
correction adds a small reference offset instead, q_ref* = q_plan(l) + dq, from the dynamic strain
y (gauge minus the strain maps, `drc_fmu.control.strain_maps`), per actuator i:

    u_i  = sum_j dq_gain_ij y_j                                   [rad]
    dq_i = C(s) u_i,   C(s) = -2 zp wp^2 s^2 / ((s + wh)^2 (s^2 + 2 zp wp s + wp^2))

a sign-flipped positive-position filter behind a double high-pass. Why this structure: the first
mode's residue from dq to the crank strain sits near +90 deg (the servo turns a position offset
into an acceleration of the crank root), so the loop needs about +90 deg of phase lead there;
C(j wp) = j (s/(s + wh))^2 gives it with a gain of dq_gain at the filter's peak, rolls off as
1/s^2 above (the second mode, 210 rad/s, and gauge noise see little of it), and the double
high-pass makes it zero-mean: a constant strain error (a gauge bias, a map error, a payload the
maps do not know) leaves no static dq. A plain differentiator would give the phase too but keeps
its gain at high frequency (gain margin 1.3 on the four-bar).

Digital form (the same in the C law, operation by operation): Tustin (bilinear) discretization
at the sample period, without prewarping (wp h = 0.035 at the paper's 1 ms: the corner moves by
0.01 %), as two first-order high-pass sections and one second-order section in direct form I.
Limits, in order, every sample:

- **cap**: |dq| <= lambda dq_max, lambda in [0, 1] the authority;
- **rate**: |dq_n - dq_n-1| <= dq_rate_max h;
- **anti-windup**: nothing can wind up. The filter has no integrator (its gain is zero at DC and
  every pole is stable), and the limits act on its output only: the filter's state never depends
  on what the cap or the rate limit did, so dq leaves the cap on the first sample the filter's
  demand is back inside it, and the rate limiter tracks the capped demand without overshooting
  it. (Feeding the applied dq back into the filter's memory, the usual IIR anti-windup, was
  tried: with no integrator to protect it only bends the filter's own decay.)
- **fade in / out**: lambda moves toward the gate input (1 on, 0 off) by at most h / dq_fade per
  sample, from lambda = 0 at the start of the run: the correction fades in over dq_fade, and
  switching the gate fades it out or in without a jump (dq_fade = 0: at once);
- **start**: the first sample's u is taken as the value before the run (the high-pass starts
  settled), so the first reading does not kick the filter.

The controller outputs dq and its rate (dq_n - dq_n-1) / h, which it adds to qd_ref so that qd_ref
stays the derivative of the (sample-wise linear) q_ref.
"""

from __future__ import annotations

import math


class ReferenceCorrection:
    """The correction's filter, limits and state for r actuators (module docstring).

    Parameters
    ----------
    gains : sequence of sequence of float (r x n)
        dq_gain [rad per unit strain].
    wp, zp, wh : float
        Filter corner [rad/s], its damping ratio, high-pass corner [rad/s].
    dq_max, dq_rate_max, dq_fade : float
        Cap [rad], rate cap [rad/s], fade time [s].
    h : float
        Sample period [s].
    """

    def __init__(self, gains, wp, zp, wh, dq_max, dq_rate_max, dq_fade, h):
        self.gains = tuple(tuple(float(x) for x in row) for row in gains)
        self.r = len(self.gains)
        k = 2.0 / h
        self.hp_c = k / (k + wh)
        self.hp_d = (k - wh) / (k + wh)
        a0 = k * k + 2.0 * zp * wp * k + wp * wp
        self.b0 = -2.0 * zp * wp * wp / a0
        self.a1 = (2.0 * wp * wp - 2.0 * k * k) / a0
        self.a2 = (k * k - 2.0 * zp * wp * k + wp * wp) / a0
        self.dq_max = float(dq_max)
        self.step_max = float(dq_rate_max) * h
        self.fade_step = h / dq_fade if dq_fade > 0.0 else math.inf
        self.h = float(h)
        self.reset()

    def reset(self) -> None:
        """Authority 0, filters empty; the next sample's input starts them settled."""
        r = self.r
        self.fresh = True
        self.authority = 0.0
        # per actuator: [u_1, v1_1, v1_2?] -> kept as flat lists for a plain copy in get_state
        self.hp1 = [[0.0, 0.0] for _ in range(r)]      # (u_n-1, v1_n-1)
        self.hp2 = [[0.0, 0.0] for _ in range(r)]      # (v1_n-1, v2_n-1)
        self.lp = [[0.0, 0.0, 0.0, 0.0] for _ in range(r)]   # (v2_n-1, v2_n-2, z_n-1, z_n-2)
        self.dq = [0.0] * r
        self.dq_prev = [0.0] * r

    def get_state(self):
        return (self.fresh, self.authority, tuple(map(tuple, self.hp1)), tuple(map(tuple, self.hp2)),
                tuple(map(tuple, self.lp)), tuple(self.dq), tuple(self.dq_prev))

    def set_state(self, state) -> None:
        fresh, self.authority, hp1, hp2, lp, dq, dq_prev = state
        self.fresh = fresh
        self.hp1, self.hp2, self.lp = [list(x) for x in hp1], [list(x) for x in hp2], [list(x) for x in lp]
        self.dq, self.dq_prev = list(dq), list(dq_prev)

    def rate(self) -> list[float]:
        """d dq/dt over the last sample [rad/s] (what qd_ref adds)."""
        return [(a - b) / self.h for a, b in zip(self.dq, self.dq_prev)]

    def sample(self, y, gate: float) -> None:
        """Advance one sample with the dynamic strains y (n values) and the gate [0, 1] held over it."""
        lam = self.authority
        if gate > lam:
            lam = min(gate, lam + self.fade_step)
        elif gate < lam:
            lam = max(gate, lam - self.fade_step)
        self.authority = lam
        cap = lam * self.dq_max
        step = self.step_max
        c, d, b0, a1, a2 = self.hp_c, self.hp_d, self.b0, self.a1, self.a2
        for i in range(self.r):
            row = self.gains[i]
            u = row[0] * y[0]
            for j in range(1, len(row)):
                u += row[j] * y[j]
            hp1, hp2, lp = self.hp1[i], self.hp2[i], self.lp[i]
            if self.fresh:
                hp1[0] = u                       # settled on the first reading: no kick
            v1 = c * (u - hp1[0]) + d * hp1[1]
            v2 = c * (v1 - hp2[0]) + d * hp2[1]
            z = b0 * (v2 + 2.0 * lp[0] + lp[1]) - a1 * lp[2] - a2 * lp[3]
            want = cap if z > cap else (-cap if z < -cap else z)
            prev = self.dq[i]
            delta = want - prev
            if delta > step:
                delta = step
            elif delta < -step:
                delta = -step
            applied = prev + delta
            hp1[0], hp1[1] = u, v1
            hp2[0], hp2[1] = v1, v2
            lp[1], lp[0] = lp[0], v2
            lp[3], lp[2] = lp[2], z              # the filter's own output: the limits never feed back
            self.dq_prev[i] = prev
            self.dq[i] = applied
        self.fresh = False


def frequency_response(omega, wp: float, zp: float, wh: float):
    """C(j omega) per unit gain (continuous time), vectorized over omega [rad/s]: the design's view."""
    import numpy as np

    s = 1j * np.asarray(omega, dtype=float)
    return -2.0 * zp * wp * wp * s * s / ((s + wh) ** 2 * (s * s + 2.0 * zp * wp * s + wp * wp))


def state_space(wp: float, zp: float, wh: float):
    """(A, B, C, D) of C(s) per unit gain, states (high-pass 1, high-pass 2, filter, its rate)."""
    import numpy as np

    # x1' = -wh x1 + u, v1 = u - wh x1 ; x2' = -wh x2 + v1, v2 = v1 - wh x2 ;
    # p'' + 2 zp wp p' + wp^2 p = -2 zp wp^2 v2, dq = p
    A = np.zeros((4, 4))
    B = np.zeros((4, 1))
    A[0, 0] = -wh
    B[0, 0] = 1.0
    A[1, 0], A[1, 1] = -wh, -wh
    B[1, 0] = 1.0
    A[2, 3] = 1.0
    k = -2.0 * zp * wp * wp
    A[3, 0], A[3, 1], A[3, 2], A[3, 3] = -k * wh, -k * wh, -wp * wp, -2.0 * zp * wp
    B[3, 0] = k
    C = np.array([[0.0, 0.0, 1.0, 0.0]])
    D = np.zeros((1, 1))
    return A, B, C, D
