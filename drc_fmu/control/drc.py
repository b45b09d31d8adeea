"""Delayed Reference Control outer loop (paper section 3, eq. (5)-(16); DESIGN.md section 3).

With l = t - tau (eq. (7)), q_ref*(t) = q_ref(l) and beta = dq_ref/dl at l, the
paper's eq. (16) with the first-order high-pass G(s) = s/(s + I_cut) G0 and one
rigid DOF (r = 1) is the scalar ODE

    dtau/dt = -I_cut tau - K(beta) eps(t),
    K(beta) = beta (M_ER^T Omega G0) / (beta^2 M_ER^T Omega M_ER + psi),

with G0 = g [k_crank, k_follower] (g a direction in elastic coordinates) and
eps = [strain_crank, strain_follower]. Because G0 is rank one, K(beta) eps
reduces to plain-float constants computed once:

    K(beta) eps = beta (a_c eps_c + a_f eps_f) / (beta^2 m2 + psi),
    a_i = (M_ER^T Omega g) k_i,   m2 = M_ER^T Omega M_ER.

Discretization: a digital controller
------------------------------------
The controller runs on a fixed sample grid t_n = t0 + n * sample_period (n an
integer: no accumulated float time). At each sample instant t_n it reads the
strain input (the value given for the communication step that contains t_n),
holds it over [t_n, t_n+1] and advances tau by one explicit RK4 step (the
paper's 1 kHz RK4). A call ``step(t, h, strains)`` of any length -- shorter
than, longer than, or not a multiple of the sample period -- processes every
sample instant in [t, t + h) and returns the outputs of the last sample
instant <= t + h (zero-order hold). Hence the outputs at common times are
identical for 1 ms, 0.25 ms, 10 ms or 3.7 ms steps whenever the strain input
is the same at the sample instants. ``qd_ref`` = beta * dl/dt uses the strain
held over the interval that ended at that instant, so no output depends on
the current input (no direct feed-through).

With ``drc_enabled = False`` the same grid runs with tau = 0: the outputs are
the planned motion law sampled at the instants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .motion import DEFAULT_ACCEL_FRACTION, MotionLaw, check_motion_parameters, is_finite_real

N_ELASTIC = 15
"""e: elastic DOFs of the paper's four-bar model (and fixed size of the FMU vectors)."""


@dataclass
class DRCParameters:
    """Every parameter of the controller, named as in the FMU (DESIGN.md section 4).

    Units: ``I_cut`` [rad/s], ``q_start``/``q_end`` [rad], ``t_start``/``t_motion``/
    ``sample_period`` [s]; ``k_crank``/``k_follower`` act on strain [1];
    ``M_ER`` is the e x 1 inertial coupling block of eq. (2) at q_e, ``Omega``
    the diagonal of the weighting matrix, ``g`` the gain direction.
    """

    k_crank: float = 1.0
    k_follower: float = 1.0
    I_cut: float = 0.15
    psi: float = 1e-4
    M_ER: np.ndarray = field(default_factory=lambda: np.ones(N_ELASTIC))
    Omega: np.ndarray = field(default_factory=lambda: np.ones(N_ELASTIC))
    g: np.ndarray | None = None          # None: g = M_ER / |M_ER|
    drc_enabled: bool = True
    q_start: float = 0.0
    q_end: float = 0.7
    t_start: float = 0.5
    t_motion: float = 0.6
    profile: str = "trapezoidal"
    accel_fraction: float = DEFAULT_ACCEL_FRACTION
    sample_period: float = 1e-3

    def errors(self):
        """List of problems, each naming the parameter and its allowed range."""
        problems = []
        for name in ("k_crank", "k_follower", "I_cut", "psi", "sample_period"):
            value = getattr(self, name)
            if not is_finite_real(value):
                problems.append(f"{name} = {value!r} must be a finite real number")
        if is_finite_real(self.I_cut) and self.I_cut < 0.0:
            problems.append(f"I_cut = {self.I_cut!r} rad/s is outside the allowed range [0, inf)")
        if is_finite_real(self.psi) and self.psi < 0.0:
            problems.append(f"psi = {self.psi!r} is outside the allowed range [0, inf)")
        if is_finite_real(self.sample_period) and not self.sample_period > 0.0:
            problems.append(f"sample_period = {self.sample_period!r} s is outside the "
                            "allowed range (0, inf)")
        vectors = {"M_ER": self.M_ER, "Omega": self.Omega}
        if self.g is not None:
            vectors["g"] = self.g
        sizes = set()
        for name, vec in vectors.items():
            arr = np.asarray(vec, dtype=float)
            sizes.add(arr.shape)
            if arr.ndim != 1 or not np.all(np.isfinite(arr)):
                problems.append(f"{name} must be a finite 1-D vector, got {vec!r}")
        if len(sizes) > 1:
            problems.append(f"M_ER, Omega and g must have the same length, got {sorted(sizes)}")
        if np.any(np.asarray(self.Omega, dtype=float) <= 0.0):
            problems.append("Omega[i] must all be in (0, inf): Omega is a positive-definite "
                            "diagonal weighting")
        if self.g is None and not np.any(np.asarray(self.M_ER, dtype=float)):
            problems.append("M_ER must not be all zero when g is derived from it (g = M_ER/|M_ER|)")
        problems += check_motion_parameters(self.q_start, self.q_end, self.t_start,
                                            self.t_motion, self.profile, self.accel_fraction)
        if self.drc_enabled and is_finite_real(self.q_start) and self.q_end == self.q_start:
            problems.append(f"q_end = q_start = {self.q_end!r} rad with drc_enabled: the planned "
                            "velocity beta is 0 everywhere, so the DRC cannot act; "
                            "choose q_end != q_start or drc_enabled = false")
        return problems

    def motion_law(self):
        """The planned reference q_ref(l) these parameters describe."""
        return MotionLaw(q_start=float(self.q_start), q_end=float(self.q_end),
                         t_start=float(self.t_start), t_motion=float(self.t_motion),
                         profile=self.profile, accel_fraction=float(self.accel_fraction))

    def as_dict(self):
        """Plain ``{name: value}`` copy (vectors as lists)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = np.asarray(value, dtype=float).tolist() if isinstance(value, np.ndarray) else value
        return out


def gain_constants(M_ER, Omega, g, k_crank, k_follower):
    """Scalar constants of K(beta) for a rank-one G0 = g [k_crank, k_follower].

    Returns
    -------
    a_crank, a_follower, m2 : float
        a_i = (M_ER^T Omega g) k_i and m2 = M_ER^T Omega M_ER, so that
        K(beta) = beta [a_crank, a_follower] / (beta^2 m2 + psi).
    """
    M_ER = np.asarray(M_ER, dtype=float)
    Omega = np.asarray(Omega, dtype=float)
    g = M_ER / np.linalg.norm(M_ER) if g is None else np.asarray(g, dtype=float)
    coupling = float(M_ER @ (Omega * g))
    return coupling * float(k_crank), coupling * float(k_follower), float(M_ER @ (Omega * M_ER))


def gain(beta, a, m2, psi):
    """K(beta) [s per unit strain], vectorized over beta [rad/s].

    Parameters
    ----------
    beta : float or array
        Planned velocity dq_ref/dl [rad/s].
    a : sequence of float
        (a_crank, a_follower) from :func:`gain_constants`.
    m2, psi : float
        M_ER^T Omega M_ER and the regularization.

    Returns
    -------
    numpy.ndarray
        Shape ``beta.shape + (2,)``; 0 where the denominator vanishes (beta = psi = 0).
    """
    beta = np.asarray(beta, dtype=float)
    den = beta ** 2 * m2 + psi
    scale = np.divide(beta, den, out=np.zeros_like(beta), where=den > 0.0)
    return scale[..., None] * np.asarray(a, dtype=float)


def gain_peak(a, m2, psi, beta_max=math.inf):
    """max |K_i(beta)| over |beta| <= beta_max, per gauge [s per unit strain].

    |beta| / (beta^2 m2 + psi) peaks at beta* = sqrt(psi / m2) with value
    1 / (2 sqrt(m2 psi)); below beta* it is increasing. With it the ODE gives
    the bound |tau| <= sum_i |K_i|max |eps_i|max / I_cut.
    """
    a = np.abs(np.asarray(a, dtype=float))
    if m2 <= 0.0:
        return a * (beta_max / psi if psi > 0.0 else 0.0)
    beta_star = math.sqrt(psi / m2)
    if beta_max < beta_star:
        return a * beta_max / (beta_max ** 2 * m2 + psi)
    return a / (2.0 * math.sqrt(m2 * psi)) if psi > 0.0 else a * math.inf


def tau_bound(a, m2, psi, I_cut, strain_max, beta_max=math.inf):
    """Upper bound of |tau| [s] for |eps_i| <= strain_max[i] (continuous-time ODE)."""
    return float(np.dot(gain_peak(a, m2, psi, beta_max), np.abs(strain_max))) / I_cut


class DelayedReferenceControl:
    """The DRC outer loop as a digital controller (see the module docstring).

    Parameters
    ----------
    params : DRCParameters
        Validated on construction.
    t0 : float
        Time of the first sample instant [s] (the experiment's start time).

    Raises
    ------
    ValueError
        Naming the parameter and its allowed range.
    """

    OUTPUTS = ("q_ref", "qd_ref", "tau", "l", "beta")

    def __init__(self, params: DRCParameters, t0: float = 0.0):
        problems = params.errors()
        if problems:
            raise ValueError("; ".join(problems))
        self.params = params
        self.motion = params.motion_law()
        self.a_crank, self.a_follower, self.m2 = gain_constants(
            params.M_ER, params.Omega, params.g, params.k_crank, params.k_follower)
        self.psi = float(params.psi)
        self.I_cut = float(params.I_cut)
        self.sample_period = float(params.sample_period)
        self.enabled = bool(params.drc_enabled)
        x = self.I_cut * self.sample_period
        # one RK4 step of dtau/dt = -I_cut tau, i.e. the sample where beta = 0 at every stage
        self._rk4_decay = 1.0 - x + x * x / 2.0 - x ** 3 / 6.0 + x ** 4 / 24.0
        self._beta = self.motion.velocity_function()
        self.reset(t0)

    # ------------------------------------------------------------- state
    def reset(self, t0: float = 0.0):
        """Back to tau = 0 at the first sample instant t0 [s]."""
        if not is_finite_real(t0):
            raise ValueError(f"start time t0 = {t0!r} s must be finite")
        self.t0 = float(t0)
        self._n = 0               # index of the latest sample instant reached
        self._tau = 0.0           # tau at t_n [s]
        self._latched = None      # a_c eps_c + a_f eps_f held over [t_n, t_n+1], once read
        self._held = 0.0          # the same over [t_n-1, t_n] (for dl/dt at t_n)

    def get_state(self):
        """Immutable snapshot of the internal state (for FMU state save/restore)."""
        return (self.t0, self._n, self._tau, self._latched, self._held)

    def set_state(self, state):
        """Restore a snapshot from :meth:`get_state` (bit-exact replay)."""
        self.t0, self._n, self._tau, self._latched, self._held = state

    @property
    def sample_index(self):
        """Index n of the latest sample instant t_n = t0 + n * sample_period."""
        return self._n

    # ------------------------------------------------------------ the law
    def tau_rate(self, t, tau, strain_term):
        """dtau/dt [s/s] at time t [s] for tau [s] and held a . eps."""
        if not self.enabled:
            return 0.0
        return self._rate(tau, self._beta(t - tau), strain_term)

    def _rate(self, tau, beta, strain_term):
        den = beta * beta * self.m2 + self.psi
        return -self.I_cut * tau - (beta * strain_term / den if den > 0.0 else 0.0)

    def _rk4(self, n, tau, s):
        """One RK4 sample from t_n with a . eps = s held (tau_rate inlined: this is the hot path)."""
        h = self.sample_period
        t = self.t0 + n * h
        l = t - tau
        # Outside the motion beta = 0 at all four stages, so K = 0: before the start tau is exactly 0,
        # after the end l keeps growing (dl/dt = 1 + I_cut tau > 0). Most samples of a run are there.
        if not self.enabled or (tau == 0.0 and l + h <= self.motion.t_start) or (
                l >= self.motion.t_end and 1.0 + self.I_cut * tau > 0.0):
            return tau * self._rk4_decay if self.enabled else tau
        beta, i_cut, m2, psi, half = self._beta, self.I_cut, self.m2, self.psi, 0.5 * h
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

    # ---------------------------------------------------------- stepping
    def step(self, t, h, strains):
        """Advance from t by h [s] with the strains [1] given for this step.

        Parameters
        ----------
        t, h : float
            Communication point and step size [s]; h >= 0.
        strains : (float, float)
            (strain_crank, strain_follower) [1], held over the step.

        Returns
        -------
        tuple of float
            (q_ref [rad], qd_ref [rad/s], tau [s], l [s], beta [rad/s]) at the
            last sample instant <= t + h.
        """
        eps_c, eps_f = strains
        if not (math.isfinite(eps_c) and math.isfinite(eps_f)):
            bad = "strain_crank" if not math.isfinite(eps_c) else "strain_follower"
            raise ValueError(f"{bad} = {strains[bad == 'strain_follower']!r} must be a finite number")
        if not (h >= 0.0 and math.isfinite(h)):
            raise ValueError(f"step size h = {h!r} s must be finite and >= 0")
        s = self.a_crank * eps_c + self.a_follower * eps_f
        x_end = (t + h - self.t0) / self.sample_period
        m = math.floor(x_end + 1e-6)             # snap to the grid within 1e-6 samples
        on_grid = abs(x_end - round(x_end)) <= 1e-6
        if self._latched is None and self._n < x_end - 1e-6:
            self._latched = s                    # t_n is the start of this step
        n, tau = self._n, self._tau
        while n < m:
            held = self._latched
            tau = self._rk4(n, tau, held)
            n += 1
            self._held = held
            self._latched = s if (n < m or not on_grid) else None
        self._n, self._tau = n, tau
        return self.outputs()

    def outputs(self):
        """(q_ref, qd_ref, tau, l, beta) at the latest sample instant."""
        t = self.t0 + self._n * self.sample_period
        tau = self._tau
        l = t - tau
        q_ref, beta = self.motion.at(l)
        rate = self._rate(tau, beta, self._held) if self.enabled else 0.0
        return q_ref, beta * (1.0 - rate), tau, l, beta

    # ------------------------------------------------------- analysis aid
    def gain(self, beta):
        """K(beta) [s per unit strain], shape ``beta.shape + (2,)``."""
        return gain(beta, (self.a_crank, self.a_follower), self.m2, self.psi)

    def tau_bound(self, strain_max):
        """Bound of |tau| [s] for |eps_i| <= strain_max[i] over this motion law's betas."""
        return tau_bound((self.a_crank, self.a_follower), self.m2, self.psi, self.I_cut,
                         strain_max, self.motion.peak_velocity)


def simulate(controller, times, strains):
    """Run ``controller`` over communication points ``times`` [s] (len N+1).

    ``strains`` has shape (N, 2): the input for each step. Returns an (N+1, 5)
    array of outputs (row 0: after reset). A convenience for tests and replay.
    """
    controller.reset(times[0])
    out = np.empty((len(times), 5))
    out[0] = controller.outputs()
    for i in range(len(times) - 1):
        out[i + 1] = controller.step(times[i], times[i + 1] - times[i], strains[i])
    return out
