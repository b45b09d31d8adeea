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
    Stepped by the compiled kernel (`drc_fmu.plant.kernel`: one C call per step)
    unless ``kernel=False`` or ``DRC_COSIM_NO_KERNEL=1``; the Python path is the
    oracle the kernel is tested against.
``model="linear"``
    the model linearized at ``q_e`` (paper eq. (2)), discretized exactly
    (`drc_fmu.plant.linear.LinearCore`).

Time handling: `step` advances by any positive ``dt``, split into
``ceil(dt / h)`` equal internal steps; the position loop samples once per
internal step. The disturbance is held over ``dt``; the position reference is
interpolated linearly from the previous step's value to the new one across
the internal steps (the "fine interpolation" of a drive fed by a slower
master), so with ``dt = h`` it is simply held.
The plant starts in static equilibrium at ``q0`` with the servo integral
holding the gravity torque, so a constant reference ``q_ref = q0`` keeps it still.

Crank angles (``q_ref``, ``q0``, ``q_e``) are refused outside `crank_range` of the
linkage's lengths (transmission angle >= 10 deg; with the paper's lengths +-2.7569 rad,
the toggle being at +-2.8705 rad): see `drc_fmu.mechanics.kinematics.MIN_TRANSMISSION_ANGLE`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..mechanics.fourbar import FourBar, FourBarParams
from ..mechanics.fourbar_params import PAPER_Q_E
from ..mechanics.kinematics import AssemblyError, crank_range
from ..params import Param, check, spec
from . import kernel as _kernel
from . import prepared
from .integrators import DEFAULT_RHO_INF, ConvergenceError, GeneralizedAlpha
from .linear import LinearCore, linear_block
from .servo import Servo, ServoGains

MODELS = ("nonlinear", "linear")



def crank_limits(params: FourBarParams) -> tuple[float, float]:
    """The crank angles [rad] the plant accepts: `crank_range` of the lengths, rounded inward to 1e-4 rad."""
    low, high = crank_range(params.frame, params.crank, params.coupler, params.follower)
    return math.ceil(low * 1e4) / 1e4, math.floor(high * 1e4) / 1e4


CRANK_LIMIT = crank_limits(FourBarParams())[1]
"""Declared bound of the crank angles [rad], 2.7569 with the default (paper) lengths (`crank_limits`)."""

# The plant's signals, declared once: the Block's names and the plant FMU's inputs and outputs
# (`drc_fmu.fmi.variables.Var.from_param`). Start values of outputs are placeholders: the FMU
# writes the static equilibrium at initialization.
INPUT_SIGNALS = (
    Param("q_ref", 0.0, unit="rad", low=-CRANK_LIMIT, high=CRANK_LIMIT,
          description="crank position reference (transmission angle >= 10 deg)"),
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

SERVO_FIELDS = ("drive_integral", "drive_torque", "omega_ff", "q_ref_sampled", "omega_ref")
"""`get_state` names of the servo's state (`Servo.state` order): [N.m], [N.m], [rad/s], [rad], [rad/s]."""
_INTEGRATOR_ARRAYS = ("x", "v", "acc", "acc_prev", "a")


@dataclass(frozen=True)
class PlantOptions:
    """The plant's own options (beside the mechanism and the servo), declared once.

    The upper bound of ``integration_step`` keeps the position loop a
    digital loop of a drive (it samples at this step) and the
    generalized-alpha step within what its Newton iterations converge on for
    this mechanism; the paper's test bed runs at 1 ms. The crank angles are
    bounded by `CRANK_LIMIT` (the paper's lengths; other lengths are checked
    against their own `crank_range` when the plant is built).
    """

    model: str = spec("nonlinear", choices=MODELS, description="nonlinear ERLS or linearized at q_e")
    q0: float = spec(0.0, unit="rad", low=-CRANK_LIMIT, high=CRANK_LIMIT,
                     description="initial crank angle (static equilibrium)")
    q_e: float = spec(PAPER_Q_E, unit="rad", low=-CRANK_LIMIT, high=CRANK_LIMIT,
                      description="linearization point (linear model)")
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


_WARNED: list[str] = []


def _use_kernel(kernel: bool | None) -> bool:
    """Whether a nonlinear plant runs the compiled step (see `Plant`'s ``kernel``)."""
    if kernel is False or (kernel is None and not _kernel.enabled()):
        return False
    try:
        _kernel.load()
    except _kernel.native.NativeBuildError as exc:
        if kernel:
            raise
        if not _WARNED:   # once per process: the run goes on, about 10x slower
            _WARNED.append(str(exc))
            warnings.warn(f"the compiled plant step is unavailable ({exc}); running the Python model "
                          f"(set {_kernel.DISABLE_ENV}=1 to choose it and silence this)", RuntimeWarning,
                          stacklevel=3)
        return False
    return True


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
    kernel : bool or None
        Nonlinear model only. None (default): the compiled step when it loads
        (compiled once per user on first use), else the Python model with one
        warning; True: the compiled step or `drc_fmu.native.NativeBuildError`;
        False: the Python model (the oracle). ``DRC_COSIM_NO_KERNEL=1`` makes
        None mean False.

    Raises
    ------
    ValueError
        Naming the option or parameter outside its declared range
        (`PlantOptions`, `FourBarParams`, `ServoGains`), a crank angle outside
        `crank_range`, or a linkage that does not assemble.
    """

    inputs = INPUTS
    outputs = OUTPUTS

    def __init__(self, model: str = PlantOptions.model, params: FourBarParams | None = None,
                 servo: ServoGains | None | bool = None, q0: float = PlantOptions.q0,
                 h: float = PlantOptions.integration_step, q_e: float = PlantOptions.q_e,
                 rho_inf: float = DEFAULT_RHO_INF, kernel: bool | None = None):
        params = params or FourBarParams()
        self._key = prepared.value_key(params)   # the key of what is prepared once per values
        self.params = prepared.validated(params, self._key)
        self.q_range = crank_limits(self.params)
        self.options = check(PlantOptions(model=model, q0=q0, q_e=q_e, integration_step=h))
        self.h = float(h)
        self.q0 = self._angle("q0", q0)
        self.q_e = self._angle("q_e", q_e)
        self.kind = model
        # shared by every plant of equal parameter values, read-only (drc_fmu.plant.prepared)
        self.model = prepared.four_bar(self.params, self._key)
        self.servo_on = servo is not False
        self.servo = Servo(servo if isinstance(servo, ServoGains) else None)
        self.rho_inf = rho_inf
        self._out = np.zeros(len(OUTPUTS))
        self._kernel = None
        self._q_low, self._q_high = self.q_range
        self._split_h = None      # the last step length step_vector split (`_split`)
        if model == "linear":
            self._linear = LinearCore(self.model, self.servo, self.servo_on, self.q_e)
        else:
            self._evaluate, self._tangent = nonlinear_system(self.model)
            self._with_kernel = _use_kernel(kernel)
        self.reset()

    @classmethod
    def from_options(cls, options: PlantOptions, params: FourBarParams | None = None,
                     servo: ServoGains | None | bool = None, **kwargs) -> "Plant":
        """A plant from its declared options (what the plant FMU does with its variables)."""
        return cls(options.model, params, servo, q0=options.q0, h=options.integration_step, q_e=options.q_e,
                   **kwargs)

    def _angle(self, name: str, value) -> float:
        """`value` [rad] if it is a crank angle in `q_range`, else ValueError naming it."""
        value = float(value)
        low, high = self.q_range
        if not low <= value <= high:   # also refuses NaN
            raise ValueError(f"{name} = {value!r} rad rejected: must be in [{low:.6g}, {high:.6g}] rad, where the "
                             f"transmission angle of the linkage is >= 10 deg (it toggles at "
                             f"+-{crank_range(*self._lengths(), 0.0)[1]:.6g} rad)")
        return value

    def _lengths(self):
        p = self.params
        return p.frame, p.crank, p.coupler, p.follower

    @property
    def uses_kernel(self) -> bool:
        """True when the nonlinear steps run in the compiled kernel."""
        return self._kernel is not None

    def reset(self, t0: float = 0.0) -> None:
        """Back to rest in static equilibrium at q0 at time `t0` [s], servo holding the gravity torque."""
        self.time = _finite("start time t0", t0)
        q0 = self.q0
        if self.kind == "linear":
            holding = self._linear.reset(q0)
        else:
            x, holding, acc = prepared.static_state(self.model, q0, self.servo_on, self._key)
            self._load = np.zeros(x.size)
            self._load[-1] = holding if self.servo_on else 0.0
            self.integrator = GeneralizedAlpha(self._evaluate, self._tangent, x, np.zeros(x.size), self._load,
                                               rho_inf=self.rho_inf, acc=acc)
        self.servo.reset(q0, holding if self.servo_on else 0.0)
        if self.kind == "nonlinear" and self._with_kernel:
            if self._kernel is None:
                structure = self.model.element_structure
                tables = prepared.kernel_tables(self.model, lambda: _kernel.model_tables(structure()), self._key)
                self._kernel = _kernel.Kernel(None, self.integrator, self.servo if self.servo_on else None,
                                              tables=tables)
            k = self._kernel
            self._kernel_call = (k.call, k._step, k._call)
            for name, array in zip(_INTEGRATOR_ARRAYS, self.integrator.state()[:5]):
                k.views[name][:] = array
            k.servo_view[:] = self.servo.state()
            k.matrix_h[0] = 0.0
            k.invalidate()
            k.call.q_ref_start = q0
            self._out = k.out
        self._q_ref_last = q0            # the held inputs: a step that leaves one out keeps it
        self._disturbance = 0.0
        self._write_outputs()

    def output(self) -> dict:
        """The outputs at the current time, by name (a new dict)."""
        return dict(zip(OUTPUTS, self._out.tolist()))

    # ---------------------------------------------------------------- state
    def get_state(self) -> dict:
        """Everything that evolves, as plain data (floats, float64 arrays, str): save/restore, replay.

        Keys: ``model``, ``time`` [s], ``q_ref_last`` [rad], ``disturbance`` [N.m], ``outputs``
        (7,), the servo's `SERVO_FIELDS`, and for the nonlinear model the integrator's ``x``,
        ``v``, ``acc``, ``acc_prev``, ``a`` (n,) and its quasi-Newton matrix
        ``iteration_matrix`` (n, n) with ``iteration_step`` [s] (0: none yet), for the linear
        model ``z`` (2 n + 2,). Restoring repeats the run bit for bit.
        """
        state = {"model": self.kind, "time": float(self.time), "q_ref_last": float(self._q_ref_last),
                 "disturbance": float(self._disturbance), "outputs": self._out.copy()}
        if self.kind == "linear":
            state["z"] = self._linear.z.copy()
            servo = self.servo.state()
        elif self._kernel is not None:
            k = self._kernel
            state.update({name: k.views[name].copy() for name in _INTEGRATOR_ARRAYS})
            state["iteration_step"] = float(k.matrix_h[0])
            state["iteration_matrix"] = k.matrix.copy()
            servo = k.servo_view.tolist()
        else:
            *arrays, matrix, matrix_h, _ = self.integrator.state()
            state.update(dict(zip(_INTEGRATOR_ARRAYS, arrays)))
            n = arrays[0].size
            state["iteration_step"] = 0.0 if matrix is None else float(matrix_h)
            state["iteration_matrix"] = np.zeros((n, n)) if matrix is None else matrix
            servo = self.servo.state()
        state.update({name: float(value) for name, value in zip(SERVO_FIELDS, servo)})
        return state

    def set_state(self, state: Mapping) -> None:
        """Restore a `get_state` snapshot; ValueError naming the first field that is missing or wrong."""
        if not isinstance(state, Mapping):
            raise ValueError(f"plant state must be a mapping of fields (from Plant.get_state), got {type(state).__name__}")
        if state.get("model") != self.kind:
            raise ValueError(f"plant state field 'model' = {state.get('model')!r} does not match this {self.kind!r} plant")
        n = self.model.n_dof
        arrays = {"outputs": (len(OUTPUTS),)}
        if self.kind == "linear":
            arrays["z"] = (2 * n + 2,)
        else:
            arrays.update({name: (n,) for name in _INTEGRATOR_ARRAYS})
            arrays["iteration_matrix"] = (n, n)
        scalars = ("time", "q_ref_last", "disturbance", *SERVO_FIELDS,
                   *(() if self.kind == "linear" else ("iteration_step",)))
        values = {}
        for name in scalars:
            try:
                values[name] = float(state[name])
            except KeyError:
                raise ValueError(f"plant state field {name!r} is missing") from None
            except (TypeError, ValueError):
                raise ValueError(f"plant state field {name!r} = {state[name]!r} is not a number") from None
            if not math.isfinite(values[name]):
                raise ValueError(f"plant state field {name!r} = {values[name]!r} is not finite")
        for name, shape in arrays.items():
            if name not in state:
                raise ValueError(f"plant state field {name!r} is missing")
            try:
                array = np.array(state[name], dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"plant state field {name!r} is not an array of numbers") from None
            if array.shape != shape:
                raise ValueError(f"plant state field {name!r} has shape {array.shape}, expected {shape}")
            if not np.all(np.isfinite(array)):
                raise ValueError(f"plant state field {name!r} has non-finite entries")
            values[name] = array
        if self.kind != "linear" and values["iteration_step"] < 0.0:
            raise ValueError(f"plant state field 'iteration_step' = {values['iteration_step']!r} s must be >= 0")
        self._angle("q_ref_last", values["q_ref_last"])
        servo = tuple(values[name] for name in SERVO_FIELDS)
        if self.kind == "linear":
            self._linear.z = values["z"]
        elif self._kernel is not None:
            k = self._kernel
            for name in _INTEGRATOR_ARRAYS:
                k.views[name][:] = values[name]
            k.matrix_h[0] = values["iteration_step"]
            k.matrix[:] = values["iteration_matrix"]
            k.servo_view[:] = servo
            k.invalidate()
            k.call.q_ref_start = values["q_ref_last"]
        else:
            step = values["iteration_step"]
            self.integrator.set_state(tuple(values[name] for name in _INTEGRATOR_ARRAYS) + (
                values["iteration_matrix"] if step else None, step if step else None, {}))
        self.servo.set_state(servo)
        self.time = values["time"]
        self._q_ref_last = values["q_ref_last"]
        self._disturbance = values["disturbance"]
        self._out[:] = values["outputs"]

    # ------------------------------------------------------------- stepping
    @property
    def z(self) -> np.ndarray:
        """State ``[dx, dx', I, T]`` of the linear model (the array itself; linear model only)."""
        return self._linear.z

    @property
    def crank(self) -> tuple[float, float]:
        """True crank angle [rad] and speed [rad/s]."""
        if self.kind == "linear":
            return self._linear.crank
        if self._kernel is not None:
            x, v = self._kernel.views["x"], self._kernel.views["v"]
            return float(x[-1]), float(v[-1])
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
        if not isinstance(inputs, Mapping):
            raise TypeError(f"inputs must be a mapping by name ({', '.join(INPUTS)}), got {inputs!r}")
        q_ref = inputs.get("q_ref", self._q_ref_last)
        disturbance = inputs.get("torque_disturbance", self._disturbance)
        if len(inputs) != ("q_ref" in inputs) + ("torque_disturbance" in inputs):
            unknown = sorted(set(inputs) - set(INPUTS))
            raise KeyError(f"unknown plant input(s) {', '.join(unknown)}; the inputs are {', '.join(INPUTS)}")
        return dict(zip(OUTPUTS, self.step_vector(t, dt, q_ref, disturbance).tolist()))

    def step_vector(self, t: float, h: float, q_ref: float, torque_disturbance: float) -> np.ndarray:
        """`step` without dicts: advance from `t` by `h` [s]; return the outputs in `OUTPUTS` order.

        The array (float64, 7) belongs to the plant and is overwritten by the next step; copy
        it to keep it. `step` and `output` stay consistent with it.
        """
        if h != self._split_h:   # a new step length: checked and split into internal steps once
            self._split(h)
        q_ref = float(q_ref)
        if not self._q_low <= q_ref <= self._q_high:   # also NaN
            self._angle("q_ref", q_ref)
        disturbance = float(torque_disturbance)
        if not math.isfinite(disturbance):
            raise ValueError(f"torque_disturbance = {disturbance!r} N.m must be a finite number")
        if self._kernel is not None:   # the C step called here, not through a Kernel method: one frame less per step
            call, step, arg = self._kernel_call
            call.q_ref_end = q_ref
            call.disturbance = disturbance
            code = step(arg)
            if code:
                self._raise(code)
        else:
            self._step_python(q_ref, disturbance, self._sub_h, self._count)
            self._write_outputs()
        self._q_ref_last = q_ref
        self._disturbance = disturbance
        self.time = float(t) + self._dt
        return self._out

    def _split(self, h) -> None:
        """Check the step length `h` [s] and split it into ``ceil(h / self.h)`` internal steps."""
        dt = float(h)
        if not 0.0 < dt < math.inf:
            raise ValueError(f"step size dt = {dt!r} s must be in (0, inf)")
        count = max(1, math.ceil(dt / self.h - 1e-9))
        self._dt, self._count, self._sub_h = dt, count, dt / count
        if self._kernel is not None:
            self._kernel.set_split(dt / count, count)
        self._split_h = h

    def output_vector(self) -> np.ndarray:
        """The outputs at the current time in `OUTPUTS` order (the array `step_vector` returns)."""
        return self._out

    def _raise(self, code: int):
        k = self._kernel
        info = k.info
        if code in (_kernel.ASSEMBLY, _kernel.DIVERGED):
            q = float(info[1])
            if code == _kernel.ASSEMBLY:
                self.model.kinematics(q)   # raises the model's own AssemblyError message
                raise AssemblyError(f"linkage does not assemble at q={q!r} rad")
            raise ConvergenceError(f"the crank angle diverged (q = {q!r} rad) even at step h / 16")
        if code == _kernel.CONVERGENCE:
            raise ConvergenceError(f"generalized-alpha Newton did not converge in {int(info[3])} iterations "
                                   f"(last position correction {info[1]:.3e} m, tol {self.integrator.tol:.1e} m) "
                                   f"at step h = {info[2]:g} s")
        if code == _kernel.SINGULAR:
            raise np.linalg.LinAlgError("singular generalized-alpha iteration matrix")
        raise RuntimeError(f"the plant kernel refused the call (code {code})")

    def _step_python(self, q_ref: float, disturbance: float, h: float, count: int) -> None:
        """The oracle: `count` internal steps of `h` in Python (numpy's warnings kept out: a
        diverging Newton iteration is a failed step, halved or raised, not a warning)."""
        servo = self.servo
        start = self._q_ref_last
        with np.errstate(all="ignore"):
            for j in range(1, count + 1):
                # fine interpolation of the reference across the communication step (as drives do)
                reference = q_ref if j == count else start + (q_ref - start) * (j / count)
                q, qd = self.crank
                external = disturbance + servo.ripple(q)
                if self.kind == "linear":
                    self._linear.advance(reference, external, h)
                    continue
                if self.servo_on:
                    servo.sample(reference, servo.measure(q), qd, h)
                self._load[-1] = external
                self._advance_nonlinear(h, 0)
        if self.kind == "linear":
            self._linear.sync_servo()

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

    def _write_outputs(self) -> None:
        """Fill the output array from the current state."""
        k = self._kernel
        if k is not None:
            if k.outputs():
                self._raise(int(k.info[0]))
            return
        q, qd = self.crank
        if self.kind == "linear":
            s_crank, s_follower, s_coupler, torque, follower = self._linear.outputs()
        else:
            strains, follower = self.model.strains_and_follower_angle(q, self.integrator.x[:-1])
            s_crank, s_follower, s_coupler = (float(s) for s in strains)
            torque = self.servo.torque if self.servo_on else 0.0
        self._out[:] = (self.servo.measure(q), qd, s_crank, s_follower, s_coupler,
                        torque + (self.servo.ripple(q) if self.servo_on else 0.0), follower)

    def linear_block(self, q: float | None = None):
        """Small-signal model (mechanism + servo) about rest at crank angle `q` [rad] (default q_e).

        A `drc_cosim.linear.LinearBlock` with inputs `INPUTS` and outputs `OUTPUTS`
        (deviations); see `drc_fmu.plant.linear.linear_block` for what it represents.
        """
        q = self.q_e if q is None else self._angle("q", q)
        return linear_block(self.model, self.servo if self.servo_on else None, q, INPUTS, OUTPUTS)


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
    record = np.empty((steps + 1, len(OUTPUTS)))
    record[0] = plant.output_vector()
    disturbance = float(torque_disturbance)
    for k in range(steps):
        record[k + 1] = plant.step_vector(times[k], dt, reference(times[k]), disturbance)
    out = {name: record[:, i].copy() for i, name in enumerate(OUTPUTS)}
    out["t"] = times
    return out
