"""Inner position loop of the crank drive (paper Fig. 3).

As in the paper's test bed, the loop is split over two devices:

* the **position loop** runs digitally at the plant's internal step h (1 kHz
  by default, the xPC target of the paper): at every sample

      omega_ff  = filtered derivative of q_ref   (first-order filter T_ff, exact)
      omega_ref = Kpp (q_ref - q_meas) + omega_ff

  and ``omega_ref`` is held until the next sample;
* the **speed PI and current loops** run inside the drive (the Indramat
  controller) at a rate far above 1 kHz, so they are modelled in continuous
  time between samples, with the crank speed as speed feedback:

      e = omega_ref - q'
      I' = (Kpv / Tiv) e                     (integral part, N.m)
      T_current T' = Kpv e + I - T           (current loop as a first-order lag)

  Over one step q' is taken linear in time (consistent with the second-order
  integrators), so [I, T] is propagated exactly by a first-order-hold matrix
  exponential (`DriveCoefficients`); the step-end torque is affine in the
  step-end crank speed, ``T+ = t0 - d q'+``, which the implicit integrator
  takes into its Newton matrix (`end_torque` returns the slope d).

  Why continuous: the drive's speed feedback acts on the crank root, whose
  high-frequency inertia is only ~2.7e-4 kg.m2 (motor + root of the crank).
  A speed loop sampled at 1 kHz is unstable for Kpv above ~0.5 N.m.s/rad
  (Kpv h / J_hf < 2), i.e. a speed bandwidth below ~10 rad/s on the
  0.06 kg.m2 mechanism; real drives close it at 8-16 kHz.

Torque limit: ``T_current T' = clip(Kpv e + I) - T`` with the integral frozen
while it would push further into the limit (anti-windup by conditional
integration). In the stepped plant the clip is applied to the step-end value
(`end_torque`), continuously in the step-end speed, so the implicit step stays
well posed; the Radau reference applies it continuously in time. Ripple ``ripple_amplitude
sin(ripple_periods q)`` is evaluated at the sample and held. The encoder
(`encoder_lines`, quadrature = 4 counts per line) quantizes the position fed
back and output; 0 lines = ideal.

Default gains (the paper gives none): `design_gains` with speed-loop crossover
``omega_v = 160 rad/s``, three times the first (clamped-crank) elastic mode at
~52 rad/s, so that the servo holds the crank root like a clamp and the first
structural mode stays a lightly damped structural mode, as in the paper's
Table 2 (-2.75 +- 70.4i) -- the vibration DRC is there to damp. A speed loop near
that mode would instead absorb it (it acts as a damper at the root) and
detune the experiment. ``Kpv = omega_v J`` with J = S^T M S at q_e
(0.0597 kg.m2), PI zero a factor 4 below crossover (``Tiv = 4/omega_v``),
position gain a factor 8 below (``Kpp = omega_v/8``, more position gain
lowers the first mode's damping), current loop 50 us (20 krad/s), feed-forward
filter 2 ms. Closed-loop poles of the linearized plant (`closed_loop_eigenvalues`):
servo -18.4 and -53.9 (real), first mode -2.7 +- 46.3i (zeta 0.058), all stable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import check, spec
from . import prepared

SPEED_BANDWIDTH = 160.0
"""Speed-loop crossover of the default design [rad/s]: 3x the first clamped-crank mode (~52 rad/s)."""

RIGID_INERTIA_DEFAULT = 0.059724
"""S^T M S at `PAPER_Q_E` for the paper's parameters [kg.m2] (tests check it against the model)."""


def _positive(default, unit, description):
    return spec(default, unit=unit, low=0.0, low_open=True, description=description)


@dataclass(frozen=True)
class ServoGains:
    """Gains and options of the P-PI position/speed servo with velocity feed-forward.

    Each field is declared once (unit, range, description) with
    `drc_fmu.params.spec`; `validate` and the plant FMU's variables come from
    that declaration. Defaults: `design_gains` at `RIGID_INERTIA_DEFAULT`
    (see the module docstring); the encoder (4 counts per line) is ideal at 0
    lines, the paper's has 20000.
    """

    Kpp: float = _positive(20.0, "1/s", "position loop gain")
    Kpv: float = _positive(9.556, "N.m.s/rad", "speed loop proportional gain")
    Tiv: float = _positive(0.025, "s", "speed loop integral action time")
    T_current: float = _positive(5e-5, "s", "current (torque) loop time constant")
    T_ff: float = _positive(2e-3, "s", "velocity feed-forward derivative filter time constant")
    torque_limit: float = _positive(10.0, "N.m", "motor torque limit (anti-windup)")
    feedforward: bool = spec(True, description="velocity feed-forward on")
    encoder_lines: int = spec(0, low=0, description="encoder radial lines, 4 counts per line; 0 = ideal")
    ripple_amplitude: float = spec(0.0, unit="N.m", low=0.0, description="motor ripple torque amplitude")
    ripple_periods: float = spec(0.0, unit="1", low=0.0, description="ripple periods per crank revolution")

    def validate(self) -> "ServoGains":
        """Raise ValueError naming every gain outside its declared range; return self."""
        return check(self)


def design_gains(rigid_inertia: float, speed_bandwidth: float = SPEED_BANDWIDTH, **options) -> ServoGains:
    """Default servo gains from the rigid inertia about the crank.

    Parameters
    ----------
    rigid_inertia : float
        ``S^T M S`` at q_e [kg.m2] (M_RR of the linearization).
    speed_bandwidth : float
        Speed loop crossover [rad/s]; keep it below the first elastic mode.
    **options
        Other `ServoGains` fields (encoder, ripple, limits).
    """
    if not (rigid_inertia > 0.0 and math.isfinite(rigid_inertia)):
        raise ValueError(f"rigid_inertia = {rigid_inertia!r} must be a finite number in (0, inf)")
    gains = dict(Kpv=speed_bandwidth * rigid_inertia, Tiv=4.0 / speed_bandwidth, Kpp=speed_bandwidth / 8.0)
    gains.update(options)
    return ServoGains(**gains).validate()


class DriveCoefficients:
    """Exact one-step propagation of the drive's [I, T] under a linear speed error.

    For ``y = [I, T]``, ``y' = A y + B e`` with ``A = [[0, 0], [1/Tc, -1/Tc]]``,
    ``B = [Kpv/Tiv, Kpv/Tc]`` and e linear over the step from e0 to e1:
    ``y1 = Phi y0 + G0 e0 + G1 e1`` (first-order hold, from one 4x4 expm).
    """

    def __init__(self, gains: ServoGains, h: float):
        from scipy.linalg import expm

        tc = gains.T_current
        a = np.array([[0.0, 0.0], [1.0 / tc, -1.0 / tc]])
        b = np.array([gains.Kpv / gains.Tiv, gains.Kpv / tc])
        big = np.zeros((4, 4))
        big[:2, :2] = a * h
        big[:2, 2] = b * h
        big[2, 3] = 1.0
        ex = expm(big)
        phi, zoh, ramp = ex[:2, :2], ex[:2, 2], ex[:2, 3]  # ramp: response to e = t/h
        self.phi = phi
        self.g0 = zoh - ramp
        self.g1 = ramp
        self.decay = math.exp(-h / tc)
        self.ki_h = gains.Kpv / gains.Tiv * h
        # plain floats for the hot path
        (self.p00, self.p01), (self.p10, self.p11) = phi.tolist()
        # rows: integral (i_) and torque (t_); columns: speed error at step start (e0) and end (e1)
        (self.i_e0, self.t_e0), (self.i_e1, self.t_e1) = self.g0.tolist(), self.g1.tolist()


class Servo:
    """P position loop (digital) + PI speed and current loops (drive, continuous).

    Parameters
    ----------
    gains : ServoGains
    """

    def __init__(self, gains: ServoGains | None = None):
        self.gains = prepared.validated(gains or ServoGains())
        g = self.gains
        self.count = (2.0 * math.pi / (4 * g.encoder_lines)) if g.encoder_lines else 0.0
        self._coefficients: dict[float, DriveCoefficients] = {}
        self.reset(0.0, 0.0)

    # ------------------------------------------------------------------ state
    def reset(self, q_ref: float, holding_torque: float) -> None:
        """Start at rest on `q_ref` [rad] with integral and torque at `holding_torque` [N.m]."""
        self.integral = float(holding_torque)
        self.torque = float(holding_torque)
        self.omega_ff = 0.0
        self.q_ref_prev = float(q_ref)
        self.omega_ref = 0.0

    def state(self) -> tuple:
        return (self.integral, self.torque, self.omega_ff, self.q_ref_prev, self.omega_ref)

    def set_state(self, state) -> None:
        (self.integral, self.torque, self.omega_ff, self.q_ref_prev, self.omega_ref) = state

    def coefficients(self, h: float) -> DriveCoefficients:
        """The drive's `DriveCoefficients` for step `h` [s] (shared by servos of equal gains)."""
        found = self._coefficients.get(h)
        if found is None:
            if len(self._coefficients) > 16:
                self._coefficients.clear()
            gains = self.gains
            found = self._coefficients[h] = prepared.drive_coefficients(gains, h, lambda: DriveCoefficients(gains, h))
        return found

    # ------------------------------------------------------------ sampling
    def measure(self, q: float) -> float:
        """Encoder reading of the crank angle `q` [rad] (nearest count; exact when ideal)."""
        if self.count:
            return self.count * round(q / self.count)
        return q

    def ripple(self, q: float) -> float:
        """Ripple torque [N.m] at crank angle `q` [rad]."""
        g = self.gains
        if g.ripple_amplitude:
            return g.ripple_amplitude * math.sin(g.ripple_periods * q)
        return 0.0

    def sample(self, q_ref: float, q_meas: float, omega: float, h: float) -> float:
        """Position-loop sample: speed reference [rad/s] held over the next `h` [s]."""
        g = self.gains
        if g.feedforward:
            # Exact discretization of T_ff w' = -w + dq_ref/dt with the reference slope over the sample.
            decay = math.exp(-h / g.T_ff)
            self.omega_ff = decay * self.omega_ff + (1.0 - decay) * (q_ref - self.q_ref_prev) / h
        self.q_ref_prev = q_ref
        self.omega_ref = g.Kpp * (q_ref - q_meas) + self.omega_ff
        return self.omega_ref

    def prepare(self, omega0: float, h: float) -> None:
        """Set up `end_torque` for a step of `h` [s] starting at crank speed `omega0` [rad/s]."""
        c = self.coefficients(h)
        e0 = self.omega_ref - omega0
        self._e0 = e0
        self._h = h
        # unclipped step-end torque t0 - d omega1 (closed speed loop, FOH in the speed error)
        self._t0 = c.p10 * self.integral + c.p11 * self.torque + c.t_e0 * e0 + c.t_e1 * self.omega_ref
        self._d = c.t_e1
        limit = self.gains.torque_limit
        self._high = limit + (self.torque - limit) * c.decay
        self._low = -limit + (self.torque + limit) * c.decay

    def end_torque(self, omega1: float) -> tuple[float, float]:
        """Step-end motor torque [N.m] and -dT/domega1 [N.m.s/rad] for step-end speed `omega1`.

        Within the limit: the closed speed loop (exact for a speed linear in
        time). Beyond it: the current loop driven by the limit, no speed
        feedback. The clip acts on the step-end value, continuously in omega1,
        so the implicit integrator sees a piecewise-linear, monotone drive.
        """
        unclipped = self._t0 - self._d * omega1
        limit = self.gains.torque_limit
        if unclipped > limit:
            return self._high, 0.0
        if unclipped < -limit:
            return self._low, 0.0
        return unclipped, self._d

    def advance(self, omega1: float) -> float:
        """Propagate [I, T] over the prepared step to step-end crank speed `omega1`; return T."""
        c = self.coefficients(self._h)
        e0 = self._e0
        e1 = self.omega_ref - omega1
        torque, slope = self.end_torque(omega1)
        if slope:
            self.integral = c.p00 * self.integral + c.p01 * self.torque + c.i_e0 * e0 + c.i_e1 * e1
        elif (torque > 0.0) != (e1 > 0.0):
            # saturated: integrate only when that pulls the command back inside (anti-windup)
            self.integral += c.ki_h * 0.5 * (e0 + e1)
        self.torque = torque
        return torque


def closed_loop_matrix(lin, gains: ServoGains) -> np.ndarray:
    """Continuous-time dynamics matrix of the linearized plant under the servo.

    State ``[dx (n), dx' (n), I, T]`` with dx = [u - u_s; q - q_e], the speed
    integral I [N.m] and the motor torque T [N.m] (deviations from the static
    holding torque). The reference is constant (feed-forward inactive), the
    encoder ideal, the limit inactive, the position loop continuous: the
    small-signal loop of Fig. 3 (`sampled_closed_loop` keeps the 1 kHz sampling).

    Parameters
    ----------
    lin : Linearization
        From ``FourBar.linearize(q_e)``; needs ``matrices() -> (M, C, K)``.
    gains : ServoGains
    """
    mass, damping, stiffness = lin.matrices()
    n = mass.shape[0]
    m_inv = np.linalg.inv(mass)
    b = np.zeros(n)
    b[-1] = 1.0
    a = np.zeros((2 * n + 2, 2 * n + 2))
    a[:n, n:2 * n] = np.eye(n)
    a[n:2 * n, :n] = -m_inv @ stiffness
    a[n:2 * n, n:2 * n] = -m_inv @ damping
    a[n:2 * n, -1] = m_inv @ b
    # speed error e = -Kpp dq - dq'
    e_row = np.zeros(2 * n + 2)
    e_row[n - 1] = -gains.Kpp
    e_row[2 * n - 1] = -1.0
    a[2 * n] = (gains.Kpv / gains.Tiv) * e_row
    command = gains.Kpv * e_row
    command[2 * n] = 1.0
    a[-1] = command / gains.T_current
    a[-1, -1] -= 1.0 / gains.T_current
    return a


def closed_loop_eigenvalues(lin, gains: ServoGains, h: float | None = None) -> np.ndarray:
    """Closed-loop eigenvalues [1/s] of linearized plant + servo, sorted by |imag| then real.

    With `h` [s] the loop is the sampled one (position loop at `h`, speed
    reference held, as it runs): the eigenvalues ``z`` of the exact discrete-time closed loop
    are returned mapped to ``s = log(z)/h`` so that they read like the
    continuous ones (stable iff all real parts < 0). Without `h` the
    continuous-time loop of `closed_loop_matrix`.
    """
    a = closed_loop_matrix(lin, gains)
    if h is None:
        eig = np.linalg.eigvals(a)
    else:
        eig = np.log(np.linalg.eigvals(sampled_closed_loop(lin, gains, h)).astype(complex)) / h
    return eig[np.lexsort((eig.real, np.abs(eig.imag)))]


def sampled_closed_loop(lin, gains: ServoGains, h: float) -> np.ndarray:
    """Transition matrix over one sample period `h` [s] of the loop as it runs.

    State ``[dx, dx', I, T]`` at sample instants: the position loop samples
    ``omega_ref = -Kpp dq`` (constant reference) and holds it; plant, speed PI
    and current lag evolve in continuous time in between (exactly, by expm).
    """
    from .integrators import ExactZOH

    a_full = closed_loop_matrix(lin, gains)
    m = a_full.shape[0]
    n = (m - 2) // 2
    # Open the position loop: the speed error uses the held omega_ref instead of -Kpp dq.
    a = a_full.copy()
    a[m - 2, n - 1] = 0.0
    a[m - 1, n - 1] = 0.0
    b = np.zeros((m, 1))
    b[m - 2, 0] = gains.Kpv / gains.Tiv
    b[m - 1, 0] = gains.Kpv / gains.T_current
    phi, gam = ExactZOH(a, b).matrices(h)
    position = np.zeros(m)
    position[n - 1] = -gains.Kpp
    return phi + np.outer(gam[:, 0], position)
