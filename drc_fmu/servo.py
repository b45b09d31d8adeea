"""Inner position loop of the crank drive (paper Fig. 3) as a digital drive.

Structure, sampled every internal step h (1 ms by default):

    omega_ff = filtered derivative of q_ref        (first-order filter, time constant T_ff)
    omega_ref = Kpp (q_ref - q_meas) + omega_ff    (position P loop)
    e_w = omega_ref - omega_meas                   (speed feedback = crank speed)
    T_cmd = clip(Kpv e_w + I, +-torque_limit)      (speed PI, integral part I in N.m)
    I += (Kpv / Tiv) h e_w                         (unless that drives the clip further: anti-windup)

The torque command is held over the step and the current (torque) loop is a
first-order lag ``T_current T' = T_cmd - T`` whose response within the step
is integrated exactly (`lag`). Motor ripple ``ripple_amplitude sin(ripple_periods q)``
is evaluated at the sample instant and held with the command. The encoder
(`encoder_lines` radial lines, quadrature = 4 counts per line) quantizes the
position fed back and output; 0 lines means an ideal sensor.

Default gains (the paper gives none) come from `design_gains`: speed-loop
crossover ``omega_v`` = 40 rad/s, below the first elastic mode of the four-bar
(~60-70 rad/s) so that the loop does not fight the vibration it excites;
``Kpv = omega_v J`` with J the rigid inertia about the crank at q_e
(``S^T M S`` = M_RR); PI zero a factor 4 below crossover (``Tiv = 4/omega_v``);
position loop a factor 4 below the speed loop (``Kpp = omega_v/4``); current
loop ``T_current`` = 0.2 ms (~800 Hz torque bandwidth, typical of a brushless
drive); feed-forward derivative filter ``T_ff`` = 2 ms (smooths the 1 kHz
reference staircase, lags the velocity by 2 ms). `closed_loop_eigenvalues`
shows what these choices give on the linearized plant.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

SPEED_BANDWIDTH = 40.0
"""Speed-loop crossover of the default design [rad/s]; the paper's slow servo poles are -8.9 and -38."""


@dataclass(frozen=True)
class ServoGains:
    """Gains and options of the P-PI position/speed servo with velocity feed-forward.

    Attributes
    ----------
    Kpp : float
        Position loop gain [1/s].
    Kpv : float
        Speed loop proportional gain [N.m.s/rad].
    Tiv : float
        Speed loop integral action time [s].
    T_current : float
        Time constant of the current (torque) loop lag [s].
    T_ff : float
        Time constant of the velocity feed-forward derivative filter [s].
    torque_limit : float
        Motor torque limit [N.m] (symmetric).
    encoder_lines : int
        Radial lines of the encoder (quadrature: 4 counts per line); 0 = ideal.
    ripple_amplitude : float
        Motor ripple torque amplitude [N.m].
    ripple_periods : float
        Ripple periods per crank revolution [1].
    feedforward : bool
        Velocity feed-forward on (True) or off.
    """

    Kpp: float = 10.0
    Kpv: float = 1.85
    Tiv: float = 0.1
    T_current: float = 2e-4
    T_ff: float = 2e-3
    torque_limit: float = 10.0
    encoder_lines: int = 0
    ripple_amplitude: float = 0.0
    ripple_periods: float = 0.0
    feedforward: bool = True

    def validate(self) -> "ServoGains":
        """Raise ValueError naming the first gain outside its allowed range; return self."""
        positive = ("Kpp", "Kpv", "Tiv", "T_current", "T_ff", "torque_limit")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} = {value!r} must be a finite number in (0, inf)")
        for name in ("ripple_amplitude", "ripple_periods"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} = {value!r} must be a finite number in [0, inf)")
        if int(self.encoder_lines) != self.encoder_lines or self.encoder_lines < 0:
            raise ValueError(f"encoder_lines = {self.encoder_lines!r} must be an integer in [0, inf)")
        return self

    def with_(self, **changes) -> "ServoGains":
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return asdict(self)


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
    gains = dict(Kpv=speed_bandwidth * rigid_inertia, Tiv=4.0 / speed_bandwidth, Kpp=speed_bandwidth / 4.0)
    gains.update(options)
    return ServoGains(**gains).validate()


class Servo:
    """Digital P-PI drive with feed-forward, torque limit, anti-windup, encoder and ripple.

    Parameters
    ----------
    gains : ServoGains
    """

    def __init__(self, gains: ServoGains | None = None):
        self.gains = (gains or ServoGains()).validate()
        g = self.gains
        self.count = (2.0 * math.pi / (4 * g.encoder_lines)) if g.encoder_lines else 0.0
        self.integral = 0.0
        self.omega_ff = 0.0
        self.q_ref_prev = 0.0
        self.torque_cmd = 0.0

    # ------------------------------------------------------------------ state
    def reset(self, q_ref: float, holding_torque: float) -> None:
        """Start at rest on `q_ref` [rad] with the integral holding `holding_torque` [N.m]."""
        self.integral = float(holding_torque)
        self.omega_ff = 0.0
        self.q_ref_prev = float(q_ref)
        self.torque_cmd = float(holding_torque)

    def state(self) -> tuple:
        return (self.integral, self.omega_ff, self.q_ref_prev, self.torque_cmd)

    def set_state(self, state) -> None:
        self.integral, self.omega_ff, self.q_ref_prev, self.torque_cmd = (float(s) for s in state)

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

    def command(self, q_ref: float, q_meas: float, omega_meas: float, h: float) -> float:
        """Sample the loop: torque command [N.m] held over the next `h` [s]."""
        g = self.gains
        if g.feedforward:
            # Exact discretization of T_ff w' = -w + dq_ref/dt with the reference slope over the sample.
            decay = math.exp(-h / g.T_ff)
            self.omega_ff = decay * self.omega_ff + (1.0 - decay) * (q_ref - self.q_ref_prev) / h
        self.q_ref_prev = q_ref
        speed_error = g.Kpp * (q_ref - q_meas) + self.omega_ff - omega_meas
        unclipped = g.Kpv * speed_error + self.integral
        limit = g.torque_limit
        torque = min(max(unclipped, -limit), limit)
        # Anti-windup by conditional integration: freeze the integral while it pushes into the limit.
        if torque == unclipped or (unclipped > limit) != (speed_error > 0.0):
            self.integral += (g.Kpv / g.Tiv) * h * speed_error
        self.torque_cmd = torque
        return torque

    def lag(self, torque: float, h: float) -> float:
        """Motor torque after `h` [s] of the current-loop lag from `torque` toward the held command."""
        decay = math.exp(-h / self.gains.T_current)
        return self.torque_cmd + (torque - self.torque_cmd) * decay


def closed_loop_matrix(lin, gains: ServoGains) -> np.ndarray:
    """Continuous-time dynamics matrix of the linearized plant under the servo.

    State ``[dx (n), dx' (n), I, T]`` with dx = [u - u_s; q - q_e], the speed
    integral I [N.m] and the motor torque T [N.m] (deviations from the static
    holding torque). The reference is constant (feed-forward inactive), the
    encoder ideal, the limit inactive: the small-signal loop of Fig. 3.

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

    With `h` [s] the loop is the sampled one (command held over `h`, as the
    drive runs): the eigenvalues ``z`` of the exact discrete-time closed loop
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
    """Transition matrix over one sample of plant + current lag (exact) with the digital PI.

    State ``[dx, dx', T, I, T_cmd]`` at sample instants; the command computed
    at a sample is held until the next one.
    """
    from .integrators import ExactZOH

    a_full = closed_loop_matrix(lin, gains)
    n2 = a_full.shape[0] - 2
    # Continuous part: plant + lag driven by the held command.
    a = np.zeros((n2 + 1, n2 + 1))
    a[:n2, :n2] = a_full[:n2, :n2]
    a[:n2, n2] = a_full[:n2, -1]
    a[n2, n2] = -1.0 / gains.T_current
    b = np.zeros((n2 + 1, 1))
    b[n2, 0] = 1.0 / gains.T_current
    phi, gam = ExactZOH(a, b).matrices(h)
    n = n2 // 2
    e_row = np.zeros(n2 + 1)
    e_row[n - 1] = -gains.Kpp
    e_row[2 * n - 1] = -1.0
    # z = [plant+lag (n2+1), I]: at a sample, T_cmd = Kpv e + I, then I += Kpv h/Tiv e.
    m = n2 + 2
    step = np.zeros((m, m))
    command = np.zeros(m)
    command[:n2 + 1] = gains.Kpv * e_row
    command[-1] = 1.0
    step[:n2 + 1, :n2 + 1] = phi
    step[:n2 + 1] += np.outer(gam[:, 0], command)
    step[-1] = 0.0
    step[-1, :n2 + 1] = (gains.Kpv * h / gains.Tiv) * e_row
    step[-1, -1] = 1.0
    return step
