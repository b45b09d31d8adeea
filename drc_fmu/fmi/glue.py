"""FMI 2.0 co-simulation glue shared by the project's FMUs.

This is the only module of `drc_fmu` that imports pythonfmu. An FMU script
declares its variables as data (`VARIABLES`, a tuple of `Var`) and implements
three small hooks on top of `FmuModel`:

``setup()``
    called when initialization mode is left, after every value passed its
    range check; builds the maths objects from ``self.v`` and returns a list
    of error strings for cross-parameter problems (empty when fine).
``step(t, h)``
    advances from ``t`` by ``h`` and returns the outputs, in the order the
    outputs are declared in `VARIABLES` (a sequence) or by name (a mapping);
    the glue checks them and writes them into ``self.v``.
``internal_state()`` / ``restore_internal_state(s)``
    a deep-copyable snapshot of everything that is not an FMI variable, so
    that fmi2GetFMUstate / fmi2SetFMUstate roll back bit-exactly.

Error handling: FMI statuses, and why these
--------------------------------------------
FMI 2.0 gives a refused call three failure statuses: fmi2Discard (a doStep that could be
repeated with a smaller step; with fmi2Terminated the slave asks to end the run normally),
fmi2Error (this instance cannot go on; the master may fmi2SetFMUstate to an earlier state,
fmi2Reset or free it) and fmi2Fatal (every instance of the FMU is dead). The glue answers
everything it refuses with **fmi2Error**, the message naming the variable, the value and the
allowed range, through the importer's logger (the project's export library,
`drc_fmu.fmi.export`, forwards Warning and worse even when ``loggingOn`` is false):

* a bad value passed to fmi2SetReal/Integer/Boolean/String (NaN, inf, out of range, unknown
  choice, a fixed parameter after initialization, an output): the call returns fmi2Error after
  the other values of the same call are taken; the bad value is not (the previous value stays);
* every later fmi2DoStep returns fmi2Error with the same reason until the variable is set again
  to a valid value, the FMU is reset or an earlier FMU state is restored;
* cross-parameter errors found by ``setup()`` and exceptions it raises (for instance a linkage
  that does not assemble): fmi2ExitInitializationMode returns fmi2Error;
* fmi2DoStep out of order (before initialization, after terminate), with a zero, negative or
  non-finite step, or with a current time that is not the FMU's own (time going backwards);
* a step whose model code raised, or whose outputs would not be finite: the outputs keep their
  last valid values and the instance stays failed until reset or an earlier state is restored.
  No NaN ever reaches the importer.

Why not fmi2Discard, which pythonfmu's own binary offers for ``do_step`` returning False: its
binary also sets fmi2Terminated then, and FMPy (0.3.32, ``simulateCS``) reads Discard plus
Terminated as "the FMU ended the run": ``fmpy simulate`` wrote a CSV cut short and exited 0.
With fmi2Error FMPy raises ``FMICallException`` and its command line exits 1, the FMU's message
on the terminal. How a master recovers: catch the status, then fmi2Reset (start values again)
or fmi2SetFMUstate with a state saved before (bit-exact replay from there); as a convenience
beyond the standard, setting the offending input to a valid value also clears the error.

The status travels as a Python exception with an ``fmi2_status`` attribute
(:class:`FmuStatusError`), which the project's export library maps to that status; under
pythonfmu's own binary (Windows) it would be fmi2Fatal, with the same message.

An FMU state carries the variables (parameters included) and the hooks'
internal state; restoring it into an instance whose maths objects were built
from other parameters, or into a fresh one (pythonfmu answers fmi2Reset with a
new instance), first rebuilds them with ``setup()``.
"""

from __future__ import annotations

import copy
import math
import pickle
import traceback
from collections.abc import Mapping
from typing import Any

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from .variables import Var, annotate_model_description  # noqa: F401 - Var: the FMU scripts import it from here

_CAUSALITY = {
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
    "parameter": Fmi2Causality.parameter,
}

# Fraction of the step size by which the master's current time may differ from the FMU's own time
# (plus a few ulps: a master's t0 + k h and the FMU's sum of steps part after hours of 1 ms steps).
_TIME_TOLERANCE = 1e-6


class FmuStatusError(Exception):
    """A refused FMI call: the export library returns ``fmi2_status`` (fmi2Error) and logs the message."""

    fmi2_status = int(Fmi2Status.error.value)


class FmuModel(Fmi2Slave):
    """Base class of the project's FMUs: variables as data, FMI rules enforced once."""

    VARIABLES: tuple[Var, ...] = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v: dict[str, Any] = {}
        self._spec: dict[str, Var] = {}
        self._errors: dict[str, str] = {}
        self._refused: list[str] = []    # what the current fmi2Set* call refused (raised at its end)
        self._phase = "instantiated"
        self._time = 0.0
        self._start_time = 0.0
        self.assigned: set[str] = set()   # variables the importer has set (base names)
        self._real_getters: dict[int, Any] = {}
        self._real_setters: dict[int, Any] = {}
        for var in self.VARIABLES:
            self._spec[var.name] = var
            self.v[var.name] = np.array(var.start, dtype=float) if var.size and var.kind is float else copy.copy(var.start)
            for index, scalar in enumerate(var.scalar_names()):
                self._register(var, scalar, index if var.size else None)
        self._outputs = [var.name for var in self.VARIABLES if var.causality == "output"]
        self._scalar_outputs_only = not any(var.size for var in self.VARIABLES if var.causality == "output")

    # ------------------------------------------------------------------ hooks
    def setup(self) -> list[str]:
        return []

    def step(self, t: float, h: float):
        raise NotImplementedError

    def write_outputs(self, values) -> None:
        """Store outputs given as `step` returns them (e.g. the initial ones, from `setup`)."""
        if isinstance(values, Mapping):
            values = [values[name] for name in self._outputs]
        for name, value in zip(self._outputs, values):
            self.v[name] = value

    def internal_state(self) -> Any:
        return None

    def restore_internal_state(self, state: Any) -> None:
        pass

    # -------------------------------------------------------- registration
    def _register(self, var: Var, scalar: str, index: int | None):
        kind = var.kind
        fmi_type = {float: Real, int: Integer, bool: Boolean, str: String}[kind]
        if index is None:
            getter = lambda name=var.name: self.v[name]
        else:
            getter = lambda name=var.name, i=index: self.v[name][i]
        setter = lambda value, var=var, kind=kind, scalar=scalar, index=index: self._set(var, kind, scalar, index,
                                                                                          value)
        if var.causality == "input" and kind is float and index is None and not (var.low_open or var.high_open):
            slow = setter
            low = -math.inf if var.low is None else var.low
            high = math.inf if var.high is None else var.high

            def setter(value, name=var.name, scalar=scalar):  # the per-step path of a real input
                value = float(value)
                if low <= value <= high and value - value == 0.0:  # value - value: nan for nan and +-inf
                    self.v[name] = value
                    self.assigned.add(name)
                    if self._errors:
                        self._errors.pop(scalar, None)
                else:
                    slow(value)
        kwargs = dict(causality=_CAUSALITY[var.causality], description=var.description or None,
                      getter=getter, setter=setter)
        if var.causality == "parameter":
            kwargs.update(variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact)
        elif var.causality == "output":
            kwargs.update(variability=Fmi2Variability.discrete if kind is not float else Fmi2Variability.continuous,
                          initial=Fmi2Initial.exact)
        else:
            kwargs.update(variability=Fmi2Variability.continuous if kind is float else Fmi2Variability.discrete)
        self.register_variable(fmi_type(scalar, **kwargs))
        if kind is float:
            vr = len(self.vars) - 1
            self._real_getters[vr] = getter
            self._real_setters[vr] = setter

    # pythonfmu's own get_real/set_real re-check every variable's type on every call; the
    # project's FMUs are called millions of times, so Real access goes through tables built once.
    def get_real(self, vrs):
        getters = self._real_getters
        try:
            return [getters[vr]() for vr in vrs]
        except KeyError:  # not a Real: let pythonfmu raise its TypeError
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        setters = self._real_setters
        try:
            for vr, value in zip(vrs, values):
                setters[vr](value)
        except KeyError:
            super().set_real(vrs, values)
        if self._refused:
            self._raise_refused()

    def set_integer(self, vrs, values):
        super().set_integer(vrs, values)
        if self._refused:
            self._raise_refused()

    def set_boolean(self, vrs, values):
        super().set_boolean(vrs, values)
        if self._refused:
            self._raise_refused()

    def set_string(self, vrs, values):
        super().set_string(vrs, values)
        if self._refused:
            self._raise_refused()

    def _raise_refused(self):
        messages, self._refused = self._refused, []
        raise FmuStatusError(f"[{self.instance_name}] " + "; ".join(messages))

    def _set(self, var: Var, kind: type, scalar: str, index: int | None, value):
        value = kind(value)
        if var.causality == "output":
            self._reject(scalar, f"{scalar} is an output and cannot be set")
            return
        if var.causality == "parameter" and self._phase not in ("instantiated", "initialization"):
            self._reject(scalar, f"{scalar} is a fixed parameter: set it before fmi2ExitInitializationMode "
                                 f"(or after fmi2Reset); value {value!r} ignored")
            return
        why = var.check(value)
        if why is not None:
            old = self.v[var.name] if index is None else self.v[var.name][index]
            self._reject(scalar, f"{scalar} = {value!r} rejected: {why}; keeping {old!r}")
            return
        self._errors.pop(scalar, None)
        self.assigned.add(var.name)
        if index is None:
            self.v[var.name] = value
        else:
            self.v[var.name][index] = value

    def _reject(self, key: str, message: str):
        """Refuse a value: remembered (doStep refuses until it is fixed) and raised when the call ends."""
        self._errors[key] = message
        self._refused.append(message)

    def _fail(self, message: str):
        raise FmuStatusError(f"[{self.instance_name}] {message}")

    # ------------------------------------------------------- FMI life cycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time or 0.0)

    def enter_initialization_mode(self):
        self._phase = "initialization"

    def exit_initialization_mode(self):
        self._time = self._start_time
        try:
            problems = list(self.setup())
        except Exception as exc:  # the maths modules raise ValueError naming the variable
            problems = [f"{type(exc).__name__}: {exc}"]
        for problem in problems:
            self._errors["setup"] = problem
        self._phase = "error" if problems else "stepping"
        self._built_from = None if problems else self._parameters()
        if problems:
            self._fail("initialization failed: " + "; ".join(problems))

    def do_step(self, current_time, step_size, no_set_fmu_state_prior=False):
        if self._phase != "stepping":
            self._fail(self._out_of_order())
        if self._errors:
            self._fail("doStep refused: " + "; ".join(self._errors.values()))
        if not (step_size > 0.0 and math.isfinite(step_size)):
            self._fail(f"communication step size = {step_size!r} rejected: must be a finite number > 0")
        if abs(current_time - self._time) > (_TIME_TOLERANCE * step_size
                                             + 4.0 * math.ulp(max(abs(current_time), abs(self._time)))):
            self._fail(f"current time {current_time!r} does not match the FMU time {self._time!r}: "
                              "time must advance without gaps or going backwards "
                              "(restore an FMU state to roll back)")
        try:
            values = self.step(current_time, step_size)
            if isinstance(values, Mapping):
                values = [values[name] for name in self._outputs]
            # one sum tells whether all are finite (nan and inf propagate); the outputs are physical
            # quantities, far from the ~1e308 at which a sum of finite values could overflow
            finite = math.isfinite(sum(values)) if self._scalar_outputs_only else all(
                np.all(np.isfinite(value)) for value in values)
        except Exception as exc:
            self._phase = "failed"
            self._fail(f"step at t = {current_time:g} s failed ({type(exc).__name__}: {exc}); "
                              f"reset the FMU or restore a saved state. "
                              + traceback.format_exc(limit=3).replace("\n", " | "))
        if not finite:
            self._phase = "failed"
            bad = ", ".join(f"{name} = {value!r}" for name, value in zip(self._outputs, values)
                            if not np.all(np.isfinite(value)))
            self._fail(f"step at t = {current_time:g} s produced {bad}; outputs keep their last "
                              "finite values; reset the FMU or restore a saved state")
        v = self.v
        for name, value in zip(self._outputs, values):
            v[name] = value
        self._time = current_time + step_size
        return True

    def _out_of_order(self) -> str:
        return {
            "instantiated": "doStep called before initialization: call fmi2SetupExperiment, "
                            "fmi2EnterInitializationMode and fmi2ExitInitializationMode first",
            "initialization": "doStep called in initialization mode: call fmi2ExitInitializationMode first",
            "terminated": "doStep called after fmi2Terminate: call fmi2Reset to start a new run",
            "error": "doStep refused: initialization failed: " + "; ".join(self._errors.values()),
            "failed": "doStep refused: an earlier step failed; reset the FMU or restore a saved state",
        }[self._phase]

    def terminate(self):
        self._phase = "terminated"

    # fmi2Reset needs nothing here: pythonfmu 0.7 answers it by building a fresh instance of the
    # class (the start values, phase "instantiated"), so no state can survive a reset.

    # --------------------------------------------------------- FMU state
    def _parameters(self) -> tuple:
        """The parameter values the maths objects were (or would be) built from, comparable with ==."""
        return tuple(tuple(self.v[name]) if var.size else self.v[name]
                     for name, var in self._spec.items() if var.causality == "parameter")

    def _get_fmu_state(self):
        return {
            "v": copy.deepcopy(self.v),
            "errors": dict(self._errors),
            "phase": self._phase,
            "time": self._time,
            "start_time": self._start_time,
            "internal": copy.deepcopy(self.internal_state()),
        }

    def _set_fmu_state(self, state):
        self.v = copy.deepcopy(state["v"])
        self._errors = dict(state["errors"])
        self._phase = state["phase"]
        self._time = state["time"]
        self._start_time = state["start_time"]
        if state["internal"] is None:
            return
        if self._parameters() != getattr(self, "_built_from", None):
            # the saved run used other parameters, or this is a fresh instance (after fmi2Reset):
            # rebuild the maths objects from the saved parameters before restoring their state
            try:
                problems = self.setup()
            except Exception as exc:
                problems = [f"{type(exc).__name__}: {exc}"]
            if problems:
                self._phase = "failed"
                self._fail("fmi2SetFMUstate: the saved parameters no longer build a model: " + "; ".join(problems))
            self._built_from = self._parameters()
            self.v = copy.deepcopy(state["v"])  # setup() wrote initial outputs
        self.restore_internal_state(copy.deepcopy(state["internal"]))

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return pickle.loads(data)

    # ------------------------------------------------- modelDescription.xml
    def to_xml(self, model_options=dict()):
        root = annotate_model_description(super().to_xml(model_options), self.VARIABLES)
        declare_no_feedthrough(root)
        return root


def declare_no_feedthrough(root) -> None:
    """Declare in ``<ModelStructure>`` that no output depends on an input at the same instant.

    True of every FmuModel by construction: fmi2Set* only stores a value (``_set``), and the
    outputs change only in fmi2DoStep (``step(t, h)`` returns the outputs at t + h, computed from
    the inputs held over the step) and when initialization mode is left. An fmi2GetReal after an
    fmi2SetReal at the same communication point returns the same outputs as before it: for the
    plant they are states of its integrator, for a sampled controller values of the last sample.
    ``dependencies=""`` says exactly that (FMI 2.0: an empty list means "depends on no knowns");
    without the attribute an importer must assume every output depends on every input, i.e. an
    algebraic loop through any feedback connection.
    """
    for unknown in root.iterfind("ModelStructure/Outputs/Unknown"):
        unknown.set("dependencies", "")
