"""The whole plant as a Python object: four-bar model + digital servo + integrator.

`Plant` is what the FMU wraps and what tests and analyses drive directly; it
is a block of `drc_cosim.blocks` (inputs ``q_ref``, ``torque_disturbance``;
outputs by name, as the plant FMU), so `drc_cosim.blocks.interconnect` couples
it with the controller. Its own options (model, q0, q_e, integration_step)
are declared once in `PlantOptions`. Two fidelity levels share the servo and
the outputs:

``model="nonlinear"`` (default)
    the ERLS equations ``M(x) x'' = f(x, x') + b T`` of `drc_fmu.mechanics.fourbar`,
    x = [u; q], integrated by generalized-alpha (`integrators.GeneralizedAlpha`).
``model="linear"``
    the model linearized at ``q_e`` (paper eq. (2)) in x = [u - u_s; q - q_e],
    with the current lag, discretized exactly under the held torque command
    (`integrators.ExactZOH`). Strains are ``strain_static + strain_rows (u - u_s)
    + dstrain_dq (q - q_e)``.

Time handling: `step` advances by any positive ``dt``, split into
``ceil(dt / h)`` equal internal steps; the position loop samples once per
internal step. The disturbance is held over ``dt``; the position reference is
interpolated linearly from the previous step's value to the new one across
the internal steps (the "fine interpolation" of a drive fed by a slower
master), so with ``dt = h`` it is simply held.
The plant starts in static equilibrium at ``q0`` with the servo integral
holding the gravity torque, so a constant reference ``q_ref = q0`` keeps it still.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..mechanics.fourbar import FourBar, FourBarParams
from ..mechanics.fourbar_params import PAPER_Q_E
from ..mechanics.kinematics import link_trig
from ..params import Param, check, spec
from .integrators import DEFAULT_RHO_INF, ConvergenceError, ExactZOH, GeneralizedAlpha
from .servo import Servo, ServoGains

MODELS = ("nonlinear", "linear")

# The plant's signals, declared once: the Block's names and the plant FMU's inputs and outputs
# (`drc_fmu.fmi.variables.Var.from_param`). Start values of outputs are placeholders: the FMU
# writes the static equilibrium at initialization.
INPUT_SIGNALS = (
    Param("q_ref", 0.0, unit="rad", low=-math.pi, high=math.pi, description="crank position reference"),
    Param("torque_disturbance", 0.0, unit="N.m", description="external torque on the crank"),
)
OUTPUT_SIGNALS = (
    Param("q", 0.0, unit="rad", description="crank angle (encoder reading)"),
    Param("qd", 0.0, unit="rad/s", description="crank speed"),
    Param("strain_crank", 0.0, unit="1", description="crank gauge surface strain"),
    Param("strain_follower", 0.0, unit="1", description="follower gauge surface strain"),
    Param("strain_coupler", 0.0, unit="1", description="coupler gauge surface strain"),
    Param("motor_torque", 0.0, unit="N.m", description="motor torque at the crank root"),
    Param("follower_angle", 0.0, unit="rad", description="follower angle D->C from +x"),
)
INPUTS = tuple(p.name for p in INPUT_SIGNALS)
OUTPUTS = tuple(p.name for p in OUTPUT_SIGNALS)


@dataclass(frozen=True)
class PlantOptions:
    """The plant's own options (beside the mechanism and the servo), declared once.

    The upper bound of ``integration_step`` keeps the position loop a
    digital loop of a drive (it samples at this step) and the
    generalized-alpha step within what its Newton iterations converge on for
    this mechanism; the paper's test bed runs at 1 ms.
    """

    model: str = spec("nonlinear", choices=MODELS, description="nonlinear ERLS or linearized at q_e")
    q0: float = spec(0.0, unit="rad", description="initial crank angle (static equilibrium)")
    q_e: float = spec(PAPER_Q_E, unit="rad", description="linearization point (linear model)")
    integration_step: float = spec(1e-3, unit="s", low=0.0, low_open=True, high=0.1,
                                   description="internal step of integrator and position loop")


def nonlinear_system(model: FourBar):
    """``(evaluate(x, v) -> (M, f), tangent(x, v) -> (C_t, K_t))`` of `model` in x = [u; q]."""

    def evaluate(x, v):
        return model.evaluate(x[-1], v[-1], x[:-1], v[:-1])

    def tangent(x, v):
        return model.tangent(x[-1], v[-1], x[:-1], v[:-1])

    return evaluate, tangent


def _finite(name: str, value) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} must be a finite number")
    return value


class Plant:
    """Flexible four-bar driven by the P-PI servo, stepped in time: a `drc_cosim.blocks.Block`.

    Block inputs `INPUTS` (``q_ref`` [rad], ``torque_disturbance`` [N.m]),
    outputs `OUTPUTS` by name, as the plant FMU. An input left out of a
    `step` keeps its last value (FMI semantics: ``q_ref`` starts at ``q0``,
    the disturbance at 0).

    Parameters
    ----------
    model : {"nonlinear", "linear"}
        Fidelity level.
    params : FourBarParams, optional
        Mechanism parameters (defaults: paper Table 1).
    servo : ServoGains or None or False
        Servo gains; None = `ServoGains()` defaults; False = no servo (motor
        torque zero, only the disturbance acts), for free-motion studies.
    q0 : float
        Initial crank angle [rad]; the plant starts at rest in static equilibrium.
    h : float
        Internal step [s] (integrator and servo sample): `PlantOptions.integration_step`.
    q_e : float
        Linearization point of the linear model [rad].
    rho_inf : float
        Generalized-alpha spectral radius at infinity (nonlinear model).

    Raises
    ------
    ValueError
        Naming the option or parameter outside its declared range
        (`PlantOptions`, `FourBarParams`, `ServoGains`), or a linkage that
        does not assemble.
    """

    inputs = INPUTS
    outputs = OUTPUTS

    def __init__(self, model: str = PlantOptions.model, params: FourBarParams | None = None,
                 servo: ServoGains | None | bool = None, q0: float = PlantOptions.q0,
                 h: float = PlantOptions.integration_step, q_e: float = PlantOptions.q_e,
                 rho_inf: float = DEFAULT_RHO_INF):
        self.options = check(PlantOptions(model=model, q0=q0, q_e=q_e, integration_step=h))
        self.h = float(h)
        self.q0 = float(q0)
        self.q_e = float(q_e)
        self.kind = model
        self.params = (params or FourBarParams()).validate()
        self.model = FourBar(params=self.params)
        self.servo_on = servo is not False
        self.servo = Servo(servo if isinstance(servo, ServoGains) else None)
        self.rho_inf = rho_inf
        if model == "linear":
            self._build_linear()
        else:
            self._evaluate, self._tangent = nonlinear_system(self.model)
        self.reset()

    @classmethod
    def from_options(cls, options: PlantOptions, params: FourBarParams | None = None,
                     servo: ServoGains | None | bool = None, **kwargs) -> "Plant":
        """A plant from its declared options (what the plant FMU does with its variables)."""
        return cls(options.model, params, servo, q0=options.q0, h=options.integration_step, q_e=options.q_e,
                   **kwargs)

    # --------------------------------------------------------------- set-up
    def _build_linear(self) -> None:
        lin = self.model.linearize(self.q_e)
        self.lin = lin
        mass, damping, stiffness = lin.matrices()
        n = mass.shape[0]
        g = self.servo.gains
        m_inv_b = np.linalg.solve(mass, np.eye(n)[:, -1])
        # z = [dx (n), dx' (n), I, T]; w = [omega_ref, external torque, 1, torque limit]
        a = np.zeros((2 * n + 2, 2 * n + 2))
        a[:n, n:2 * n] = np.eye(n)
        a[n:2 * n, :n] = -np.linalg.solve(mass, stiffness)
        a[n:2 * n, n:2 * n] = -np.linalg.solve(mass, damping)
        a[n:2 * n, -1] = m_inv_b
        a[-1, -1] = -1.0 / g.T_current
        b = np.zeros((2 * n + 2, 4))
        b[n:2 * n, 1] = m_inv_b
        b[n:2 * n, 2] = -lin.torque_static * m_inv_b
        closed, integrating, frozen = a.copy(), a.copy(), a
        bc, bi, bf = b.copy(), b.copy(), b.copy()
        ki = g.Kpv / g.Tiv
        for aa, bb in ((closed, bc), (integrating, bi)):  # I' = Kpv/Tiv (omega_ref - q')
            aa[-2, 2 * n - 1] = -ki
            bb[-2, 0] = ki
        closed[-1, 2 * n - 1] = -g.Kpv / g.T_current  # T_current T' = Kpv e + I - T
        closed[-1, -2] = 1.0 / g.T_current
        bc[-1, 0] = g.Kpv / g.T_current
        for bb in (bi, bf):  # saturated: T_current T' = limit - T
            bb[-1, 3] = 1.0 / g.T_current
        self._zoh = {"closed": ExactZOH(closed, bc), "integrating": ExactZOH(integrating, bi),
                     "frozen": ExactZOH(frozen, bf)}
        self._n = n
        self._stiffness = stiffness
        self._strain_rows = np.asarray(lin.strain_rows, dtype=float)
        self._dstrain_dq = np.asarray(lin.dstrain_dq, dtype=float)
        self._strain_static = np.asarray(lin.strain_static, dtype=float)

    def _linear_equilibrium(self, q: float) -> tuple[np.ndarray, float]:
        """Static deviation dx and holding torque of the linear model at crank angle `q`."""
        k = self._stiffness
        dq = q - self.q_e
        du = -np.linalg.solve(k[:-1, :-1], k[:-1, -1] * dq)
        torque = self.lin.torque_static + float(k[-1, :-1] @ du + k[-1, -1] * dq)
        return np.append(du, dq), torque

    def reset(self, t0: float = 0.0) -> None:
        """Back to rest in static equilibrium at q0 at time `t0` [s], servo holding the gravity torque."""
        self.time = _finite("start time t0", t0)
        q0 = self.q0
        if self.kind == "linear":
            dx, holding = self._linear_equilibrium(q0)
            n = self._n
            self.z = np.zeros(2 * n + 2)
            self.z[:n] = dx
            self.z[-2:] = holding if self.servo_on else 0.0
            self._w = np.array([0.0, 0.0, 1.0, 0.0])
        else:
            u_static, holding = self.model.static_equilibrium(q0)
            x = np.append(u_static, q0)
            self._load = np.zeros(x.size)
            self._load[-1] = holding if self.servo_on else 0.0
            self.integrator = GeneralizedAlpha(self._evaluate, self._tangent, x, np.zeros(x.size), self._load,
                                               rho_inf=self.rho_inf)
        self.servo.reset(q0, holding if self.servo_on else 0.0)
        self._q_ref_last = q0            # the held inputs: a step that leaves one out keeps it
        self._disturbance = 0.0
        self._values = self._outputs()

    def output(self) -> dict:
        """The outputs at the current time, by name (a copy)."""
        return dict(self._values)

    # ---------------------------------------------------------------- state
    def get_state(self) -> dict:
        """Deep copy of everything that evolves (for FMU state save/restore and replay)."""
        core = self.z.copy() if self.kind == "linear" else self.integrator.state()
        return {"time": self.time, "core": copy.deepcopy(core), "servo": self.servo.state(),
                "q_ref_last": self._q_ref_last, "disturbance": self._disturbance, "outputs": dict(self._values)}

    def set_state(self, state: dict) -> None:
        """Restore a snapshot of `get_state` (bit-exact replay)."""
        self.time = state["time"]
        if self.kind == "linear":
            self.z = np.array(state["core"], dtype=float)
        else:
            self.integrator.set_state(state["core"])
        self.servo.set_state(state["servo"])
        self._q_ref_last = state["q_ref_last"]
        self._disturbance = state["disturbance"]
        self._values = dict(state["outputs"])

    # ------------------------------------------------------------- stepping
    @property
    def crank(self) -> tuple[float, float]:
        """True crank angle [rad] and speed [rad/s]."""
        if self.kind == "linear":
            n = self._n
            return self.q_e + float(self.z[n - 1]), float(self.z[2 * n - 1])
        return float(self.integrator.x[-1]), float(self.integrator.v[-1])

    def step(self, t: float, dt: float, inputs: Mapping[str, float]) -> dict:
        """Advance from `t` by `dt` [s] with the inputs held; return the outputs at t + dt.

        Parameters
        ----------
        t : float
            Current time [s] (kept for the record; the plant is time invariant).
        dt : float
            Step length [s], > 0; split into ceil(dt / h) equal internal steps.
        inputs : mapping
            ``q_ref`` (crank position reference [rad]) and/or
            ``torque_disturbance`` (external torque at the crank [N.m]); one
            left out keeps its last value.
        """
        dt = _finite("step size dt", dt)
        if not dt > 0.0:
            raise ValueError(f"step size dt = {dt!r} s must be in (0, inf)")
        if not isinstance(inputs, Mapping):
            raise TypeError(f"inputs must be a mapping by name ({', '.join(INPUTS)}), got {inputs!r}")
        q_ref = inputs.get("q_ref", self._q_ref_last)
        disturbance = inputs.get("torque_disturbance", self._disturbance)
        if len(inputs) != ("q_ref" in inputs) + ("torque_disturbance" in inputs):
            unknown = sorted(set(inputs) - set(INPUTS))
            raise KeyError(f"unknown plant input(s) {', '.join(unknown)}; the inputs are {', '.join(INPUTS)}")
        q_ref = _finite("q_ref", q_ref)
        disturbance = _finite("torque_disturbance", disturbance)
        count = max(1, math.ceil(dt / self.h - 1e-9))
        h = dt / count
        servo = self.servo
        linear = self.kind == "linear"
        start = self._q_ref_last
        for j in range(1, count + 1):
            # fine interpolation of the reference across the communication step (as drives do)
            reference = q_ref if j == count else start + (q_ref - start) * (j / count)
            q, qd = self.crank
            external = disturbance + servo.ripple(q)
            if linear:
                z = self.z
                w = self._w
                w[1] = external
                if self.servo_on:
                    servo.integral, servo.torque = z[-2], z[-1]
                    w[0] = servo.sample(reference, servo.measure(q), qd, h)
                    w[3] = 0.0
                    new = self._zoh["closed"].step(z, w, h)
                    limit = servo.gains.torque_limit
                    if abs(new[-1]) > limit:
                        w[3] = math.copysign(limit, new[-1])
                        new = self._zoh["frozen"].step(z, w, h)
                        if (w[3] > 0.0) != (w[0] - new[2 * self._n - 1] > 0.0):
                            new = self._zoh["integrating"].step(z, w, h)
                    self.z = new
                else:
                    w[0] = w[3] = 0.0
                    self.z = self._zoh["frozen"].step(z, w, h)
            else:
                if self.servo_on:
                    servo.sample(reference, servo.measure(q), qd, h)
                self._load[-1] = external
                self._advance_nonlinear(h, 0)
        if linear and self.servo_on:
            servo.integral, servo.torque = float(self.z[-2]), float(self.z[-1])
        self._q_ref_last = q_ref
        self._disturbance = disturbance
        self.time = float(t) + dt
        self._values = self._outputs()
        return self._values

    def _advance_nonlinear(self, h: float, depth: int) -> None:
        """One integrator step of `h` with the held speed reference; halve it if Newton fails.

        Violent transients (a released crank, a saturated drive whipping the
        light crank root) can defeat the quasi-Newton iterations at 1 ms; the
        step is then retried as two half steps, down to h / 16.
        """
        integrator, servo = self.integrator, self.servo
        # no copy needed: a failed integrator step leaves the integrator and the servo untouched
        try:
            drive = None
            if self.servo_on:
                servo.prepare(float(integrator.v[-1]), h)
                drive = servo.end_torque
            integrator.step(h, self._load, drive)
            if self.servo_on:
                servo.advance(float(integrator.v[-1]))
        except (ConvergenceError, FloatingPointError, ValueError):
            if depth >= 4:
                raise
            self._advance_nonlinear(0.5 * h, depth + 1)
            self._advance_nonlinear(0.5 * h, depth + 1)

    def _outputs(self) -> dict:
        q, qd = self.crank
        if self.kind == "linear":
            n = self._n
            strains = self._strain_static + self._strain_rows @ (self.z[:n - 1]) + self._dstrain_dq * (q - self.q_e)
            torque = float(self.z[-1])
            p = self.params
            trig = link_trig(q, p.frame, p.crank, p.coupler, p.follower)
            follower = math.atan2(trig[5], trig[4])
        else:
            strains, follower = self.model.strains_and_follower_angle(q, self.integrator.x[:-1])
            torque = self.servo.torque if self.servo_on else 0.0
        return {"q": self.servo.measure(q), "qd": qd, "strain_crank": float(strains[0]),
                "strain_follower": float(strains[1]), "strain_coupler": float(strains[2]),
                "motor_torque": torque + (self.servo.ripple(q) if self.servo_on else 0.0),
                "follower_angle": follower}

def simulate(plant: Plant, q_ref, t_end: float, dt: float = 1e-3, torque_disturbance=0.0) -> dict:
    """Step `plant` from rest to `t_end` [s] with communication step `dt`; return output arrays.

    Parameters
    ----------
    q_ref : callable or float
        Reference [rad] as a function of time (sampled at the start of each
        step, held over it) or a constant.
    torque_disturbance : float
        External torque [N.m], held over the run.
    """
    steps = int(round(t_end / dt))
    times = dt * np.arange(steps + 1)
    reference = q_ref if callable(q_ref) else (lambda t, value=float(q_ref): value)
    record = {name: np.empty(steps + 1) for name in OUTPUTS}
    first = plant.output()
    for name in OUTPUTS:
        record[name][0] = first[name]
    for k in range(steps):
        out = plant.step(times[k], dt, {"q_ref": reference(times[k]), "torque_disturbance": torque_disturbance})
        for name in OUTPUTS:
            record[name][k + 1] = out[name]
    record["t"] = times
    return record
