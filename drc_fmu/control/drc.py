"""The controller: a plan, the paper's delayed reference and the reference correction (docs/drc.md).

Three parts, each switchable, in one digital controller (this module is the readable reference
implementation, the oracle; ``control/native/drc_law.c`` is its C twin, operation by operation):

1. **The plan** q_plan(l): the built-in motion law (one normalized shape for the r joints,
   path-preserving), optionally through an input shaper (ZV, ZVD, EI for one mode), or the
   user's planner through the inputs ``q_plan``/``qd_plan`` (`drc_fmu.control.plan_history`).
2. **The delay** (paper section 3, eq. (16)): with l = t - tau, beta = dq_plan/dl at l and the
   high-pass G(s) = s/(s + I_cut) G0,

       dtau/dt = -I_cut tau - (beta^T A eps) / (beta^T C beta + psi),
       A = M_ER^T Omega G0 = A_dir diag(k)   (r x n),   C = M_ER^T Omega M_ER   (r x r),

   for the n gauge strains eps (raw, as in the paper, or the dynamic strain: ``drc_strain``).
3. **The correction** dq (`drc_fmu.control.correction`): band-limited feedback of the dynamic
   strain y = eps - maps (`drc_fmu.control.strain_maps`), added to the reference:
   q_ref = q_plan(l) + dq. It keeps acting at rest, where the delay cannot (K(beta = 0) = 0).

Discretization: a digital controller
------------------------------------
The controller runs on a fixed sample grid t_n = t0 + n * sample_period (n an integer: no
accumulated float time). At each sample instant t_n it reads the inputs given for the
communication step that contains t_n and holds them over [t_n, t_n+1]; then

- the dynamic strain y_n = eps - s(x_n) - a(x_n) qdd_plan(l_n) - b(x_n) beta(l_n)^2 at the
  posture x_n (the reference q_ref(t_n), or the input ``q_meas``);
- tau advances by one explicit RK4 step (the paper's 1 kHz RK4) with w = A eps (or A y) held;
- the correction advances one sample with y_n.

A call ``step(t, h, inputs)`` of any length -- shorter than, longer than, or not a multiple of
the sample period -- processes every sample instant in [t, t + h) and returns the outputs of the
last sample instant <= t + h (zero-order hold). Hence with the built-in plan the outputs at common
times are identical for 1 ms, 0.25 ms, 10 ms or 3.7 ms steps whenever the inputs at the sample
instants are the same. The outputs at t_n+1 use what was held over [t_n, t_n+1] (``qd_ref`` =
beta dl/dt + d dq/dt, ``strain_dyn``), so no output depends on the current input (no direct
feed-through).

Why one file of ~480 lines: the controller's sample loop and the three parts it sequences (the plan,
the delay law, the correction's inputs) must be read together to check them against the C twin, which
mirrors this file's order of operations.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .correction import ReferenceCorrection
from .parameters import (DQ_GATE, MAX_SAMPLES_PER_STEP, PLAN_INPUTS, Q_MEAS, STRAIN, DRCParameters,
                         input_names, output_names, per_actuator, start_values)
from .plan_history import PlanHistory, PlanHistoryError
from .shapers import plan_shaper

__all__ = ["DRCParameters", "DelayedReferenceControl", "PlanHistoryError", "gain", "gain_peak", "input_names",
           "output_names", "per_actuator", "simulate", "start_values", "tau_bound"]


# ------------------------------------------------------------------ analysis
def gain(beta, a, m2, psi):
    """K(beta) = -d(dtau/dt)/d eps [s per unit strain] of a one-actuator DRC, vectorized over beta.

    The law's gain for analysis (linearization, eigenvalues), not a second implementation of it:
    `DelayedReferenceControl.tau_rate` is the law and a test checks the two agree.

    Parameters
    ----------
    beta : float or array
        Planned velocity dq_plan/dl [rad/s].
    a : sequence of float (n,)
        Row of A = A_dir diag(k).
    m2, psi : float
        C = M_ER^T Omega M_ER and the regularization.

    Returns
    -------
    numpy.ndarray
        Shape ``beta.shape + (n,)``.
    """
    beta = np.asarray(beta, dtype=float)
    den = beta ** 2 * m2 + psi
    scale = np.divide(beta, den, out=np.zeros_like(beta), where=den > 0.0)
    return scale[..., None] * np.asarray(a, dtype=float)


def gain_peak(a, m2, psi, beta_max=math.inf):
    """max |K_j(beta)| over |beta| <= beta_max, per gauge [s per unit strain] (r = 1).

    |beta| / (beta^2 m2 + psi) peaks at beta* = sqrt(psi / m2) with value
    1 / (2 sqrt(m2 psi)); below beta* it is increasing. With it the ODE gives
    the bound |tau| <= sum_j |K_j|max |eps_j|max / I_cut.
    """
    a = np.abs(np.asarray(a, dtype=float))
    if m2 <= 0.0:
        return a * (beta_max / psi)
    beta_star = math.sqrt(psi / m2)
    if beta_max < beta_star:
        return a * beta_max / (beta_max ** 2 * m2 + psi)
    return a / (2.0 * math.sqrt(m2 * psi))


def tau_bound(a, m2, psi, I_cut, strain_max, beta_max=math.inf):
    """Upper bound of |tau| [s] for |eps_j| <= strain_max[j] (continuous-time ODE, r = 1)."""
    return float(np.dot(gain_peak(a, m2, psi, beta_max), np.abs(strain_max))) / I_cut


# ------------------------------------------------------------------ the plan
class BuiltinPlan:
    """The declared motion law of each joint on one normalized shape, optionally input-shaped.

    q(l) = sum_k A_k q_law(l - t_k) (one impulse (1, 0) without a shaper), and the same for
    beta and the acceleration; the shaped move ends the shaper's duration after the law.
    """

    def __init__(self, params: DRCParameters):
        self.laws = params.motion_laws()
        self.r = len(self.laws)
        shaper = plan_shaper(params.shaper, params.shaper_omega, params.shaper_zeta, params.shaper_v_tol)
        self.pulses = None if shaper is None else tuple(zip(shaper.amplitudes, shaper.times))
        self.t_start = self.laws[0].t_start
        self.t_end = self.laws[0].t_end + (0.0 if shaper is None else shaper.duration)
        self._beta = tuple(law.velocity_function() for law in self.laws)

    def beta(self, l):
        """beta [r] at l (the RK4 stages' path)."""
        if self.pulses is None:
            return [f(l) for f in self._beta]
        out = []
        for f in self._beta:
            b = 0.0
            for a, delay in self.pulses:
                b += a * f(l - delay)
            out.append(b)
        return out

    def at(self, l):
        """(q [r], beta [r]) at l (the outputs' path)."""
        q, beta = [], []
        for law in self.laws:
            if self.pulses is None:
                qi, bi = law.at(l)
            else:
                qi = bi = 0.0
                for a, delay in self.pulses:
                    qk, bk = law.at(l - delay)
                    qi += a * qk
                    bi += a * bk
            q.append(qi)
            beta.append(bi)
        return q, beta

    def accel(self, l):
        """d2q_plan/dl2 [r] at l (the quasi-static strain map's input)."""
        out = []
        for law in self.laws:
            if self.pulses is None:
                out.append(law.acceleration_at(l))
            else:
                acc = 0.0
                for a, delay in self.pulses:
                    acc += a * law.acceleration_at(l - delay)
                out.append(acc)
        return out


# ------------------------------------------------------------------ the controller
class DelayedReferenceControl:
    """Plan + delayed reference + reference correction as a digital controller and a `drc_cosim.blocks.Block`.

    Parameters
    ----------
    params : DRCParameters
        Validated on construction.
    t0 : float
        Time of the first sample instant [s] (the experiment's start time).

    Attributes
    ----------
    inputs, outputs : tuple of str
        Signal names (`drc_fmu.control.parameters`): for the paper the inputs
        ``strain_crank``, ``strain_follower``, ``q_meas``, ``dq_gate`` (the last two optional)
        and the outputs ``q_ref``, ``qd_ref``, ``tau``, ``l``, ``beta``, ``dq``,
        ``strain_dyn_crank``, ``strain_dyn_follower``.

    Raises
    ------
    ValueError
        Naming the parameter, its value and its allowed range.
    """

    def __init__(self, params: DRCParameters, t0: float = 0.0):
        problems = params.errors()
        if problems:
            raise ValueError("; ".join(problems))
        self.params = params
        self.r, self.n = params.r, params.n
        self.inputs = input_names(params)
        self.outputs = output_names(params)
        self._strains = self.inputs[:self.n]
        k = self.n
        if params.plan == "input":
            self._plan_inputs = (self.inputs[k:k + self.r], self.inputs[k + self.r:k + 2 * self.r])
            k += 2 * self.r
        self._q_meas = self.inputs[k:k + self.r]
        A_dir, gains, C = params.array("A_dir"), params.array("gains"), params.array("C")
        self.A = tuple(tuple(float(A_dir[i, j]) * float(gains[j]) for j in range(self.n))
                       for i in range(self.r))
        self.C = tuple(tuple(float(x) for x in row) for row in C)
        self.psi = float(params.psi)
        self.I_cut = float(params.I_cut)
        self.sample_period = float(params.sample_period)
        self.enabled = bool(params.drc_enabled)
        self.dynamic_drc = params.drc_strain == "dynamic"
        self.maps = params.maps
        self.measured = params.map_angle == "measured"
        x = self.I_cut * self.sample_period
        # one RK4 step of dtau/dt = -I_cut tau, i.e. the sample where beta = 0 at every stage
        self._rk4_decay = 1.0 - x + x * x / 2.0 - x ** 3 / 6.0 + x ** 4 / 24.0
        self.builtin = params.plan == "builtin"
        if self.builtin:
            self.plan = BuiltinPlan(params)
            self.laws = self.plan.laws
            self.motion = self.laws[0] if self.r == 1 else None
        else:
            self.plan = self.history = PlanHistory(self.r, params.history)
            self.motion = None
        self.correction = None
        if params.dq_enabled:
            self.correction = ReferenceCorrection(
                params.array("dq_gain"), params.dq_wp, params.dq_zp, params.dq_wh, params.dq_max,
                params.dq_rate_max, params.dq_fade, self.sample_period)
        self._needs_y = self.maps is not None and (self.dynamic_drc or self.correction is not None)
        self.reset(t0)

    # ------------------------------------------------------------- state
    def reset(self, t0: float = 0.0) -> None:
        """Back to tau = 0, dq = 0 at the first sample instant t0 [s]."""
        if not math.isfinite(t0) or abs(t0) / self.sample_period >= 2.0 ** 52:
            raise ValueError(f"start time t0 = {t0!r} s must be finite and |t0| / sample_period < 2^52 "
                             "(the sample grid must be countable from it)")
        self.t0 = float(t0)
        self._n = 0                      # index of the latest sample instant reached
        self._tau = 0.0                  # tau at t_n [s]
        self._latched = None             # the inputs held over [t_n, t_n+1], once read
        self._held_w = (0.0,) * self.r   # w held over [t_n-1, t_n] (for dl/dt at t_n)
        self._held_y = (0.0,) * self.n   # the dynamic strain used over [t_n-1, t_n]
        if not self.builtin:
            self.history.reset(self.t0, self.params.array("q_start"))
        if self.correction is not None:
            self.correction.reset()

    def get_state(self):
        """Snapshot of the internal state (plain data, for FMU state save/restore)."""
        core = (self.t0, self._n, self._tau, self._latched, self._held_w, self._held_y)
        extra = (None if self.builtin else self.history.get_state(),
                 None if self.correction is None else self.correction.get_state())
        return core + extra

    def set_state(self, state) -> None:
        """Restore a snapshot from :meth:`get_state` (bit-exact replay)."""
        self.t0, self._n, self._tau, self._latched, self._held_w, self._held_y = state[:6]
        if not self.builtin:
            self.history.set_state(state[6])
        if self.correction is not None:
            self.correction.set_state(state[7])

    # ------------------------------------------------------------ the law
    def _rate(self, tau, b, w):
        """dtau/dt = -I_cut tau - beta^T w / (beta^T C beta + psi) for beta b and held w = A eps."""
        C, r = self.C, self.r
        num = b[0] * w[0]
        den = b[0] * b[0] * C[0][0]
        for i in range(r):
            if i:
                num += b[i] * w[i]
            for j in range(r):
                if i or j:
                    den += b[i] * b[j] * C[i][j]
        den += self.psi
        return -self.I_cut * tau - (num / den if den > 0.0 else 0.0)

    def tau_rate(self, t, tau, w):
        """dtau/dt [s/s] at time t [s] for tau [s] and held w = A eps (r values)."""
        if not self.enabled:
            return 0.0
        return self._rate(tau, self.plan.beta(t - tau), w)

    def _rk4(self, n, tau, w):
        """One RK4 sample of tau from t_n with w held."""
        h = self.sample_period
        t = self.t0 + n * h
        l = t - tau
        if not self.enabled:
            return tau
        # Outside the motion beta = 0 at all four stages, so the law is the leak alone: before the
        # start tau is exactly 0, after the end l keeps growing (dl/dt = 1 + I_cut tau > 0).
        # Most samples of a run are there.
        if self.builtin and ((tau == 0.0 and l + h <= self.plan.t_start) or (
                l >= self.plan.t_end and 1.0 + self.I_cut * tau > 0.0)):
            return tau * self._rk4_decay
        half = 0.5 * h
        beta = self.plan.beta
        k1 = self._rate(tau, beta(l), w)
        x = tau + half * k1
        k2 = self._rate(x, beta(t + half - x), w)
        x = tau + half * k2
        k3 = self._rate(x, beta(t + half - x), w)
        x = tau + h * k3
        k4 = self._rate(x, beta(t + h - x), w)
        return tau + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def _dynamic_strain(self, n, tau, eps, q_meas):
        """y = eps - s(x) - a(x) qdd - b(x) beta^2 at t_n: the maps at the posture x."""
        if self.maps is None:
            return eps
        l = self.t0 + n * self.sample_period - tau
        q, beta = self.plan.at(l)
        if self.measured:
            x = q_meas[0]
        else:
            x = q[0] if self.correction is None else q[0] + self.correction.dq[0]
        expected = self.maps.quasi_static(x, self.plan.accel(l), beta)
        return tuple(e - s for e, s in zip(eps, expected))

    def _sample(self, n, tau, held, last):
        """One sample from t_n with the inputs held: tau at t_n+1; the correction advanced.

        The dynamic strain is a function of this sample's state alone; when neither the law nor
        the correction reads it, it is formed only for the `last` sample of a step (the output).
        """
        eps, q_meas, gate = held
        y = self._dynamic_strain(n, tau, eps, q_meas) if (last or self._needs_y) else eps
        source = y if self.dynamic_drc else eps
        w = []
        for row in self.A:               # w = A eps, accumulated left to right (as the C law)
            acc = row[0] * source[0]
            for j in range(1, self.n):
                acc += row[j] * source[j]
            w.append(acc)
        w = tuple(w)
        tau = self._rk4(n, tau, w)
        if self.correction is not None:
            self.correction.sample(y, gate)
        return tau, w, tuple(y)

    # ---------------------------------------------------------- stepping
    def _read(self, inputs: Mapping, names, param):
        """The named inputs as floats; the declaration's message for a missing or bad one."""
        try:
            values = [inputs[name] for name in names]
        except KeyError as exc:
            raise KeyError(f"input {exc.args[0]!r} missing; inputs are {', '.join(self.inputs)}") from None
        low = -math.inf if param.low is None else param.low
        high = math.inf if param.high is None else param.high
        try:
            values = [float(v) for v in values]
            for v in values:     # nan fails both comparisons, inf - inf is nan
                if not (low <= v <= high and v - v == 0.0):
                    break
            else:
                return values
        except (TypeError, ValueError):
            pass
        for name, value in zip(names, [inputs[name] for name in names]):
            why = param.check(value)
            if why:
                unit = f" {param.unit}" if param.unit and param.unit != "1" else ""
                raise ValueError(f"{name} = {value!r}{unit} rejected: {why}")
        return [float(inputs[name]) for name in names]

    def step(self, t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]:
        """Advance from t by h [s] with the inputs (by name) given for this step.

        Parameters
        ----------
        t, h : float
            Communication point and step size [s]; h > 0.
        inputs : mapping
            ``strain_<gauge>`` [1]; planner mode ``q_plan``/``qd_plan`` [rad, rad/s];
            ``q_meas`` [rad] (read when ``map_angle = "measured"``); ``dq_gate`` [0, 1]
            (default 1). Held over the step.

        Returns
        -------
        dict
            The outputs at the last sample instant <= t + h, by name.
        """
        eps = tuple(self._read(inputs, self._strains, STRAIN))
        q_meas = tuple(self._read(inputs, self._q_meas, Q_MEAS)) if self.measured else None
        gate = self._read(inputs, ("dq_gate",), DQ_GATE)[0] if "dq_gate" in inputs else 1.0
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"step size h = {h!r} s must be finite and > 0")
        if (t + h - self.t0) / self.sample_period - self._n > MAX_SAMPLES_PER_STEP:
            raise ValueError(f"step size h = {h!r} s spans more than {MAX_SAMPLES_PER_STEP:.0e} samples of "
                             f"sample_period = {self.sample_period!r} s: take shorter steps")
        record = (eps, q_meas, gate)
        undo = None
        if not self.builtin:
            q = self._read(inputs, self._plan_inputs[0], PLAN_INPUTS[0])
            qd = self._read(inputs, self._plan_inputs[1], PLAN_INPUTS[1])
            undo = self.history.append(t, q, qd)
        x_end = (t + h - self.t0) / self.sample_period
        m = math.floor(x_end + 1e-6)             # snap to the grid within 1e-6 samples
        on_grid = abs(x_end - round(x_end)) <= 1e-6
        n, tau, latched = self._n, self._tau, self._latched
        w, y = self._held_w, self._held_y
        if latched is None and n < x_end - 1e-6:
            latched = record                     # t_n is the start of this step
        before = None if self.builtin else (self._n, self._tau, self._latched, self._held_w, self._held_y,
                                            None if self.correction is None else self.correction.get_state())
        try:
            while n < m:
                tau, w, y = self._sample(n, tau, latched, n == m - 1)
                n += 1
                latched = record if (n < m or not on_grid) else None
            self._n, self._tau, self._latched, self._held_w, self._held_y = n, tau, latched, w, y
            return self.output()
        except PlanHistoryError:
            # a step the plan history cannot serve changes nothing (planner mode only)
            self._n, self._tau, self._latched, self._held_w, self._held_y = before[:5]
            if self.correction is not None:
                self.correction.set_state(before[5])
            self.history.undo(undo)
            raise

    def output(self) -> dict[str, float]:
        """The outputs at the latest sample instant, by name."""
        t = self.t0 + self._n * self.sample_period
        tau = self._tau
        l = t - tau
        q, beta = self.plan.at(l)
        rate = self._rate(tau, beta, self._held_w) if self.enabled else 0.0
        dl = 1.0 - rate
        qd = [b * dl for b in beta]
        if self.correction is None:
            dq = [0.0] * self.r
        else:
            dq = list(self.correction.dq)
            q = [a + b for a, b in zip(q, dq)]
            qd = [a + b for a, b in zip(qd, self.correction.rate())]
        return dict(zip(self.outputs, [*q, *qd, tau, l, *beta, *dq, *self._held_y]))

    # ------------------------------------------------------- analysis aid
    def gain(self, beta):
        """K(beta) [s per unit strain], r = 1: shape ``beta.shape + (n,)``."""
        if self.r != 1:
            raise ValueError("gain(beta) is the one-actuator form; use A, C of this controller")
        return gain(beta, self.A[0], self.C[0][0], self.psi)

    def tau_bound(self, strain_max):
        """Bound of |tau| [s] for |eps_j| <= strain_max[j] over this plan's betas.

        r = 1: the peak of |K(beta)| over the built-in law's |beta|. Any r: by
        Cauchy-Schwarz in the C metric, |beta^T a_j| / (beta^T C beta + psi)
        <= sqrt(a_j^T C^-1 a_j) / (2 sqrt(psi)) for each column a_j of A
        (C positive definite, psi > 0).
        """
        if self.r == 1:
            beta_max = self.motion.peak_velocity if self.builtin and self.plan.pulses is None else math.inf
            return tau_bound(self.A[0], self.C[0][0], self.psi, self.I_cut, strain_max, beta_max)
        A, C = np.array(self.A), np.array(self.C)
        per_gauge = np.sqrt(np.einsum("ij,ij->j", A, np.linalg.solve(C, A))) / (2.0 * math.sqrt(self.psi))
        return float(per_gauge @ np.abs(strain_max)) / self.I_cut


def simulate(controller: DelayedReferenceControl, times, inputs, names=None) -> np.ndarray:
    """Run ``controller`` over communication points ``times`` [s] (len N+1).

    ``inputs`` has shape (N, len(names)): the input of each step, in the order of ``names``
    (default: the strains, then the planner inputs in planner mode). Returns an
    (N+1, len(outputs)) array of the outputs in the order of ``controller.outputs`` (row 0:
    after reset). A convenience for tests and replay.
    """
    if names is None:
        names = controller.inputs[:controller.n + (2 * controller.r if not controller.builtin else 0)]
    controller.reset(times[0])
    inputs = np.asarray(inputs, dtype=float).reshape(len(times) - 1, len(names))
    out = np.empty((len(times), len(controller.outputs)))
    out[0] = list(controller.output().values())
    for i in range(len(times) - 1):
        row = dict(zip(names, inputs[i].tolist()))
        out[i + 1] = list(controller.step(times[i], times[i + 1] - times[i], row).values())
    return out
