"""Delayed Reference Control outer loop (paper section 3, eq. (5)-(16); docs/drc.md).

With l = t - tau (eq. (7)), q_ref*(t) = q_plan(l) and beta = dq_plan/dl at l
(r values), the paper's eq. (16) with the first-order high-pass
G(s) = s/(s + I_cut) G0 is the scalar ODE

    dtau/dt = -I_cut tau - (beta^T A eps) / (beta^T C beta + psi),
    A = M_ER^T Omega G0 = A_dir diag(k)   (r x n),
    C = M_ER^T Omega M_ER                 (r x r),

for n gauge strains eps; A and C are computed offline
(`drc_fmu.control.parameters.DRCParameters.from_model`). Because eps is held
over a sample, w = A eps (r values) is formed once per sample and the law is
a few multiply-adds per RK4 stage. For the paper (r = 1, n = 2,
G0 = g [k_crank, k_follower]) this is exactly the scalar law
beta (a_c eps_c + a_f eps_f) / (beta^2 m2 + psi), in the same float operations.

Discretization: a digital controller
------------------------------------
The controller runs on a fixed sample grid t_n = t0 + n * sample_period (n an
integer: no accumulated float time). At each sample instant t_n it reads the
inputs given for the communication step that contains t_n, holds them over
[t_n, t_n+1] and advances tau by one explicit RK4 step (the paper's 1 kHz RK4).
A call ``step(t, h, inputs)`` of any length -- shorter than, longer than, or
not a multiple of the sample period -- processes every sample instant in
[t, t + h) and returns the outputs of the last sample instant <= t + h
(zero-order hold). Hence with the built-in plan the outputs at common times
are identical for 1 ms, 0.25 ms, 10 ms or 3.7 ms steps whenever the strain
input is the same at the sample instants. ``qd_ref`` = beta dl/dt uses the
strain held over the interval that ended at that instant, so no output depends
on the current input (no direct feed-through).

The plan is either built in (one normalized motion law shared by the r joints,
q_plan(l) = q_start + (q_end - q_start) s(l): path-preserving) or written by
the user's planner through the inputs ``q_plan``/``qd_plan``
(`drc_fmu.control.plan_history`). With ``drc_enabled = False`` the same grid
runs with tau = 0: the outputs are the plan sampled at the instants.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .parameters import (MAX_SAMPLES_PER_STEP, PLAN_INPUTS, STRAIN, DRCParameters, input_names,
                         output_names, per_actuator, start_values)
from .plan_history import PlanHistory, PlanHistoryError

__all__ = ["DRCParameters", "DelayedReferenceControl", "PlanHistoryError", "gain", "gain_peak", "input_names",
           "output_names", "per_actuator", "simulate", "start_values", "tau_bound"]


def gain(beta, a, m2, psi):
    """K(beta) [s per unit strain] of a one-actuator DRC, vectorized over beta [rad/s].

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
        Shape ``beta.shape + (n,)``; 0 where the denominator vanishes (beta = psi = 0).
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
        return a * (beta_max / psi if psi > 0.0 else 0.0)
    beta_star = math.sqrt(psi / m2)
    if beta_max < beta_star:
        return a * beta_max / (beta_max ** 2 * m2 + psi)
    return a / (2.0 * math.sqrt(m2 * psi)) if psi > 0.0 else a * math.inf


def tau_bound(a, m2, psi, I_cut, strain_max, beta_max=math.inf):
    """Upper bound of |tau| [s] for |eps_j| <= strain_max[j] (continuous-time ODE, r = 1)."""
    return float(np.dot(gain_peak(a, m2, psi, beta_max), np.abs(strain_max))) / I_cut


class DelayedReferenceControl:
    """The DRC outer loop as a digital controller and a `drc_cosim.blocks.Block`.

    Parameters
    ----------
    params : DRCParameters
        Validated on construction.
    t0 : float
        Time of the first sample instant [s] (the experiment's start time).

    Attributes
    ----------
    inputs, outputs : tuple of str
        Signal names (`drc_fmu.control.parameters`): for the paper
        ``("strain_crank", "strain_follower")`` and
        ``("q_ref", "qd_ref", "tau", "l", "beta")``.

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
        self._plan_inputs = (self.inputs[self.n:self.n + self.r], self.inputs[self.n + self.r:])
        A_dir, gains, C = params.array("A_dir"), params.array("gains"), params.array("C")
        self.A = tuple(tuple(float(A_dir[i, j]) * float(gains[j]) for j in range(self.n))
                       for i in range(self.r))
        self.C = tuple(tuple(float(x) for x in row) for row in C)
        self.psi = float(params.psi)
        self.I_cut = float(params.I_cut)
        self.sample_period = float(params.sample_period)
        self.enabled = bool(params.drc_enabled)
        x = self.I_cut * self.sample_period
        # one RK4 step of dtau/dt = -I_cut tau, i.e. the sample where beta = 0 at every stage
        self._rk4_decay = 1.0 - x + x * x / 2.0 - x ** 3 / 6.0 + x ** 4 / 24.0
        self.builtin = params.plan == "builtin"
        if self.builtin:
            self.laws = params.motion_laws()
            self.motion = self.laws[0] if self.r == 1 else None     # r = 1: output()'s fast path
            self._t_start, self._t_end = self.laws[0].t_start, self.laws[0].t_end
            betas = tuple(law.velocity_function() for law in self.laws)
            self._beta1 = betas[0]
            self._plan_beta = (lambda l, f=betas[0]: (f(l),)) if self.r == 1 else (
                lambda l: tuple(f(l) for f in betas))
            self._plan_at = self._builtin_at
        else:
            self.motion = None
            self.history = PlanHistory(self.r, params.history)
            self._plan_beta = self.history.beta
            self._plan_at = self.history.at
        self._rate = self._scalar_rate(betas[0]) if self.builtin and self.r == 1 else self._vector_rate
        self.reset(t0)

    # ------------------------------------------------------------- state
    def reset(self, t0: float = 0.0) -> None:
        """Back to tau = 0 at the first sample instant t0 [s]."""
        if not math.isfinite(t0) or abs(t0) / self.sample_period >= 2.0 ** 52:
            raise ValueError(f"start time t0 = {t0!r} s must be finite and |t0| / sample_period < 2^52 "
                             "(the sample grid must be countable from it)")
        self.t0 = float(t0)
        self._n = 0                      # index of the latest sample instant reached
        self._tau = 0.0                  # tau at t_n [s]
        self._latched = None             # w = A eps held over [t_n, t_n+1], once read
        self._held = (0.0,) * self.r     # the same over [t_n-1, t_n] (for dl/dt at t_n)
        if not self.builtin:
            self.history.reset(self.t0, self.params.array("q_start"))

    def get_state(self):
        """Immutable snapshot of the internal state (for FMU state save/restore)."""
        core = (self.t0, self._n, self._tau, self._latched, self._held)
        return core if self.builtin else core + (self.history.get_state(),)

    def set_state(self, state) -> None:
        """Restore a snapshot from :meth:`get_state` (bit-exact replay)."""
        self.t0, self._n, self._tau, self._latched, self._held = state[:5]
        if not self.builtin:
            self.history.set_state(state[5])

    # ------------------------------------------------------------ the law
    def _builtin_at(self, l):
        q, beta = [], []
        for law in self.laws:
            qi, bi = law.at(l)
            q.append(qi)
            beta.append(bi)
        return q, beta

    def _scalar_rate(self, beta):
        """dtau/dt at (l, tau) for r = 1, built-in plan: the paper's hot path, plain floats."""
        i_cut, m2, psi = self.I_cut, self.C[0][0], self.psi

        def rate(l, tau, w):
            b = beta(l)
            d = b * b * m2 + psi
            return -i_cut * tau - (b * w[0] / d if d > 0.0 else 0.0)
        return rate

    def _vector_rate(self, l, tau, w):
        """dtau/dt = -I_cut tau - beta^T w / (beta^T C beta + psi), beta = beta(l) (any r)."""
        return self._law(tau, self._plan_beta(l), w)

    def _law(self, tau, b, w):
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
        return self._rate(t - tau, tau, w)

    def _rk4(self, n, tau, w):
        """One RK4 sample from t_n with w = A eps held."""
        h = self.sample_period
        t = self.t0 + n * h
        l = t - tau
        if not self.enabled:
            return tau
        # Outside the motion beta = 0 at all four stages, so the law is the leak alone: before the
        # start tau is exactly 0, after the end l keeps growing (dl/dt = 1 + I_cut tau > 0).
        # Most samples of a run are there.
        if self.builtin and ((tau == 0.0 and l + h <= self._t_start) or (
                l >= self._t_end and 1.0 + self.I_cut * tau > 0.0)):
            return tau * self._rk4_decay
        half = 0.5 * h
        if self.motion is not None:      # r = 1, built-in plan: the law inlined (the study's hot path)
            beta, i_cut, m2, psi, s = self._beta1, self.I_cut, self.C[0][0], self.psi, w[0]
            b = beta(l)
            d = b * b * m2 + psi
            k1 = -i_cut * tau - (b * s / d if d > 0.0 else 0.0)
            x = tau + half * k1
            b = beta(t + half - x)
            d = b * b * m2 + psi
            k2 = -i_cut * x - (b * s / d if d > 0.0 else 0.0)
            x = tau + half * k2
            b = beta(t + half - x)
            d = b * b * m2 + psi
            k3 = -i_cut * x - (b * s / d if d > 0.0 else 0.0)
            x = tau + h * k3
            b = beta(t + h - x)
            d = b * b * m2 + psi
            k4 = -i_cut * x - (b * s / d if d > 0.0 else 0.0)
            return tau + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        rate = self._rate
        k1 = rate(l, tau, w)
        x = tau + half * k1
        k2 = rate(t + half - x, x, w)
        x = tau + half * k2
        k3 = rate(t + half - x, x, w)
        x = tau + h * k3
        k4 = rate(t + h - x, x, w)
        return tau + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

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
            ``strain_<gauge>`` [1] (and, planner mode, ``q_plan``/``qd_plan``
            [rad, rad/s]), held over the step.

        Returns
        -------
        dict
            The outputs at the last sample instant <= t + h, by name.
        """
        eps = self._read(inputs, self._strains, STRAIN)
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"step size h = {h!r} s must be finite and > 0")
        if (t + h - self.t0) / self.sample_period - self._n > MAX_SAMPLES_PER_STEP:
            raise ValueError(f"step size h = {h!r} s spans more than {MAX_SAMPLES_PER_STEP:.0e} samples of "
                             f"sample_period = {self.sample_period!r} s: take shorter steps")
        w = []
        for row in self.A:               # w = A eps, accumulated left to right (as the C law)
            acc = row[0] * eps[0]
            for j in range(1, self.n):
                acc += row[j] * eps[j]
            w.append(acc)
        w = tuple(w)
        undo = None
        if not self.builtin:
            q = self._read(inputs, self._plan_inputs[0], PLAN_INPUTS[0])
            qd = self._read(inputs, self._plan_inputs[1], PLAN_INPUTS[1])
            undo = self.history.append(t, q, qd)
        x_end = (t + h - self.t0) / self.sample_period
        m = math.floor(x_end + 1e-6)             # snap to the grid within 1e-6 samples
        on_grid = abs(x_end - round(x_end)) <= 1e-6
        n, tau, latched, held = self._n, self._tau, self._latched, self._held
        if latched is None and n < x_end - 1e-6:
            latched = w                          # t_n is the start of this step
        before = (self._n, self._tau, self._latched, self._held)
        try:
            while n < m:
                held = latched
                tau = self._rk4(n, tau, held)
                n += 1
                latched = w if (n < m or not on_grid) else None
            self._n, self._tau, self._latched, self._held = n, tau, latched, held
            return self.output()
        except PlanHistoryError:
            # a step the plan history cannot serve changes nothing (planner mode only)
            self._n, self._tau, self._latched, self._held = before
            self.history.undo(undo)
            raise

    def output(self) -> dict[str, float]:
        """The outputs at the latest sample instant, by name."""
        t = self.t0 + self._n * self.sample_period
        tau = self._tau
        l = t - tau
        if self.motion is not None:      # r = 1, built-in plan: the paper's path, the same float operations
            q, b = self.motion.at(l)
            rate = 0.0
            if self.enabled:
                d = b * b * self.C[0][0] + self.psi
                rate = -self.I_cut * tau - (b * self._held[0] / d if d > 0.0 else 0.0)
            return {"q_ref": q, "qd_ref": b * (1.0 - rate), "tau": tau, "l": l, "beta": b}
        q, beta = self._plan_at(l)
        rate = self._law(tau, beta, self._held) if self.enabled else 0.0
        dl = 1.0 - rate
        return dict(zip(self.outputs, [*q, *(b * dl for b in beta), tau, l, *beta]))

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
            beta_max = self.motion.peak_velocity if self.builtin else math.inf
            return tau_bound(self.A[0], self.C[0][0], self.psi, self.I_cut, strain_max, beta_max)
        A, C = np.array(self.A), np.array(self.C)
        per_gauge = np.sqrt(np.einsum("ij,ij->j", A, np.linalg.solve(C, A))) / (2.0 * math.sqrt(self.psi))
        return float(per_gauge @ np.abs(strain_max)) / self.I_cut


def simulate(controller: DelayedReferenceControl, times, inputs) -> np.ndarray:
    """Run ``controller`` over communication points ``times`` [s] (len N+1).

    ``inputs`` has shape (N, len(controller.inputs)): the input of each step, in
    the order of ``controller.inputs``. Returns an (N+1, len(outputs)) array of
    the outputs in the order of ``controller.outputs`` (row 0: after reset).
    A convenience for tests and replay.
    """
    controller.reset(times[0])
    inputs = np.asarray(inputs, dtype=float).reshape(len(times) - 1, len(controller.inputs))
    out = np.empty((len(times), len(controller.outputs)))
    out[0] = list(controller.output().values())
    names = controller.inputs
    for i in range(len(times) - 1):
        row = dict(zip(names, inputs[i].tolist()))
        out[i + 1] = list(controller.step(times[i], times[i + 1] - times[i], row).values())
    return out

