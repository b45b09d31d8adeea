"""An FMI 2.0 co-simulation FMU as a Block: the same loop drives Python blocks and FMUs.

``FmuBlock("fmus/FlexibleFourBar.fmu", "plant", start={...})`` has ``inputs`` and
``outputs`` (its input and output variables, modelDescription order), ``reset(t0)``
(instantiate the first time, ``fmi2Reset`` after; set up, start values, initialize),
``output()``, ``step(t, h, inputs)``, and ``get_state``/``set_state`` through the FMU's
own state (``fmi2GetFMUstate``/``fmi2SetFMUstate``, when the FMU can). So
``interconnect({"DRC": FmuBlock(...), "plant": Plant()}, ...)`` mixes an FMU with a
Python block, and the co-simulation master is this class under the loop of
`drc_cosim.loop` with FMU policy on top.

In the loop (:meth:`FmuBlock.loop_port`) a step is one ``fmi2SetReal`` of the driven
inputs, ``fmi2DoStep`` and one ``fmi2GetReal`` of the values the loop reads, each a call
of the FMU's C function with its argument arrays built once (FMPy's functions as loaded,
without the Python wrapper that logs and checks each call: the status is checked here,
and an error raises FMPy's ``FMICallException`` as the wrapper would). With FMPy's call
logger on (``fmu.fmiCallLogger``) the wrapped methods are used instead.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Real, fmi2True, fmi2ValueReference

from .component import Component, LogSink, print_log
from .errors import CosimError
from .loop import PortFailure

__all__ = ["FmuBlock"]

_WARNING = 1  # fmi2Warning: statuses above it are failures


class _State:
    """An FMU state handle, freed when dropped (or when its instance is freed first)."""

    def __init__(self, block: "FmuBlock", handle):
        self.block, self.handle, self.instance = block, handle, block._instance

    def __del__(self):
        block = self.block
        if block.fmu is not None and block._instance == self.instance:
            try:
                block.fmu.freeFMUstate(self.handle)
            except Exception:  # noqa: BLE001 - nothing to do about it while collecting garbage
                pass


class FmuBlock(Component):
    """An FMU under an instance name, usable wherever a Block is.

    Parameters
    ----------
    fmu : path
        The ``.fmu`` file (FMI 2.0 co-simulation).
    name : str, optional
        Instance name (log lines, failure reports); default the file's stem.
    start : mapping, optional
        Start values by variable name (a list fills ``x[1]..x[n]``), set at every reset.
    log_sink : callable, optional
        Receives ``(component, status, category, message)`` for each FMU log message.
    debug_logging : bool
        Enable every log category (also "ok" messages).
    """

    def __init__(self, fmu: Path | str, name: str | None = None, start: Mapping | None = None,
                 log_sink: LogSink | None = print_log, debug_logging: bool = False):
        super().__init__(name or Path(fmu).stem, fmu, log_sink)
        self.start = self.scalar_start(dict(start or {}))
        self.debug_logging = debug_logging
        causal = {v.name: v.causality for v in self.md.modelVariables}
        self.inputs = tuple(n for n, c in causal.items() if c == "input")
        self.outputs = tuple(n for n, c in causal.items() if c == "output")
        self.record_all = tuple(self.names())
        self._instance = 0
        self._time = None

    # -- Block ----------------------------------------------------------------------------------

    def reset(self, t0: float = 0.0, stop_time: float | None = None) -> None:
        """Initialize at `t0` [s] with the start values: instantiate the first time, ``fmi2Reset`` after."""
        if self.fmu is None:
            self.instantiate(self.debug_logging)
            self._instance += 1
        else:
            self.fmu.reset()
        self.fmu.setupExperiment(startTime=t0, stopTime=stop_time)
        self.fmu.enterInitializationMode()
        self.apply_start_values(self.start)
        self.fmu.exitInitializationMode()
        self._time = float(t0)

    def _fmu(self):
        if self.fmu is None:
            raise CosimError(f"component {self.name!r}: call reset() first (the FMU is not instantiated)")
        return self.fmu

    def output(self) -> dict[str, float]:
        """The Real outputs now, by name (other types as numbers)."""
        return dict(zip(self.outputs, self._reader(list(self.outputs))()))

    def step(self, t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]:
        """Set `inputs` (Real inputs by name), ``fmi2DoStep`` from `t` by `h` [s], return the outputs."""
        fmu = self._fmu()
        if inputs:
            names = list(inputs)
            fmu.setReal([self.variable(n).valueReference for n in names], [float(inputs[n]) for n in names])
        fmu.doStep(t, h)
        self._time = t + h
        return self.output()

    def get_state(self):
        """A snapshot of the FMU (``fmi2GetFMUstate``), valid while this instance lives."""
        if not self.md.coSimulation.canGetAndSetFMUstate:
            raise CosimError(f"component {self.name!r}: {self.path.name} cannot get and set its state "
                             f"(canGetAndSetFMUstate is false)")
        return _State(self, self._fmu().getFMUstate())

    def set_state(self, state) -> None:
        """Restore a snapshot of :meth:`get_state` (of this instance)."""
        if not isinstance(state, _State) or state.block is not self or state.instance != self._instance:
            raise CosimError(f"component {self.name!r}: set_state needs a state taken by get_state of this "
                             f"instance, got {type(state).__name__}")
        self._fmu().setFMUstate(state.handle)

    def close(self) -> None:
        """Terminate and free the instance (a later reset instantiates again)."""
        self.free()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- the loop's fast path -------------------------------------------------------------------

    def readable(self, name: str) -> bool:
        """Any variable can be read and recorded."""
        return name in self.variables

    def _reader(self, names: list[str]):
        """``read() -> list`` of the current values of `names` (Reals in one fmi2GetReal)."""
        variables = [self.variable(n) for n in names]
        if all(v.type == "Real" for v in variables):
            return self._real_call("fmi2GetReal", [v.valueReference for v in variables], get=True)
        fmu = self._fmu()
        getters = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Enumeration": fmu.getInteger,
                   "Boolean": fmu.getBoolean}
        for v in variables:
            if v.type not in getters:
                raise CosimError(f"cannot read {self.name}.{v.name}: {v.type} variables are not numeric")
        order = [(getters[v.type], v.valueReference) for v in variables]
        return lambda: [float(get([vr])[0]) for get, vr in order]

    def _real_call(self, function: str, vrs: list[int], get: bool):
        """fmi2GetReal (``f() -> list``) or fmi2SetReal (``f(values)``) on `vrs`, arrays built once."""
        n = len(vrs)
        if n == 0:
            return (lambda: []) if get else (lambda values: None)
        fmu = self._fmu()
        vr, buf = (fmi2ValueReference * n)(*vrs), (fmi2Real * n)()
        component = fmu.component
        if fmu.fmiCallLogger is not None:  # keep FMPy's logged calls
            call = getattr(fmu, function)
        else:
            raw = getattr(fmu.dll, function)

            def call(c, v, size, b):
                status = raw(c, v, size, b)
                if status > _WARNING:
                    raise FMICallException(function=function, status=status)
        if get:
            def get_():
                call(component, vr, n, buf)
                return buf[:]
            return get_

        def set_(values):
            buf[:] = values
            call(component, vr, n, buf)
        return set_

    def _do_step(self):
        """``do_step(t, h)``: fmi2DoStep with the status check."""
        fmu = self._fmu()
        if fmu.fmiCallLogger is not None:
            return fmu.doStep
        raw, component = fmu.dll.fmi2DoStep, fmu.component

        def do_step(t, h):
            status = raw(component, t, h, fmi2True)
            if status > _WARNING:
                raise FMICallException(function="fmi2DoStep", status=status)
        return do_step

    def loop_port(self, driven, reads) -> "_FmuPort":
        """This FMU as the loop drives it: `driven` inputs set, `reads` read, per step."""
        for name in driven:
            var = self.variable(name)
            if var.type != "Real":
                raise CosimError(f"{self.name}.{name} is {var.type}: only Real inputs can be driven")
        return _FmuPort(self, list(driven), list(reads))


class _FmuPort:
    """The loop's handle on an FmuBlock; the call arrays are built when the FMU is instantiated."""

    def __init__(self, block: FmuBlock, driven: list[str], reads: list[str]):
        self.block, self.driven, self.reads = block, driven, reads
        self.name = block.name
        self._fused_parts = None

    def start(self, t0: float, stop_time: float) -> None:
        b = self.block
        b.reset(t0, stop_time)
        self._set = b._real_call("fmi2SetReal", [b.variable(n).valueReference for n in self.driven], get=False)
        self.read = b._reader(self.reads)
        self._step = b._do_step()
        fmu = b.fmu
        self._fused_parts = None
        if fmu.fmiCallLogger is None and all(b.variable(n).type == "Real" for n in self.reads):
            self.step = self._fused(fmu)
            return
        setter, do_step, read, name = self._set, self._step, self.read, self.name

        def step(t, h, u):
            try:
                setter(u)
                do_step(t, h)
                return read()
            except Exception as e:  # noqa: BLE001 - attributed to this component by the loop
                raise PortFailure(name, e) from e
        self.step = step

    def stepper(self, gather):
        """``f(t, h, values, row) -> list``: the loop's gather and this step in one frame (Jacobi fast path)."""
        fused = getattr(self, "_fused_parts", None)
        source = getattr(gather, "source", None)
        if fused is None or source is None:
            step = self.step
            return lambda t, h, values, row: step(t, h, gather(values, row, t))
        ci, pick = source
        set_real, do_step, get_real, c, ivr, ni, ibuf, ovr, no, obuf, fail, name = fused

        # `_fused`'s step with the gather inlined, written out again on purpose: calling that step
        # from here would add a Python frame to every FMU step of every run (benchmarks/bench_master.py)
        def step(t, h, values, row):
            try:
                if ni:
                    ibuf[:] = pick(values[ci])
                    status = set_real(c, ivr, ni, ibuf)
                    if status > _WARNING:
                        fail("fmi2SetReal", status)
                status = do_step(c, t, h, fmi2True)
                if status > _WARNING:
                    fail("fmi2DoStep", status)
                if no:
                    status = get_real(c, ovr, no, obuf)
                    if status > _WARNING:
                        fail("fmi2GetReal", status)
                return obuf[:]
            except PortFailure:
                raise
            except Exception as e:  # noqa: BLE001 - e.g. a value ctypes cannot convert
                raise PortFailure(name, e) from e
        return step

    def _fused(self, fmu):
        """One Python frame per step: fmi2SetReal, fmi2DoStep, fmi2GetReal on arrays built once."""
        b, name = self.block, self.name
        c = fmu.component
        set_real, do_step, get_real = fmu.dll.fmi2SetReal, fmu.dll.fmi2DoStep, fmu.dll.fmi2GetReal
        ins = [b.variable(n).valueReference for n in self.driven]
        outs = [b.variable(n).valueReference for n in self.reads]
        ni, no = len(ins), len(outs)
        ivr, ibuf = (fmi2ValueReference * ni)(*ins), (fmi2Real * ni)()
        ovr, obuf = (fmi2ValueReference * no)(*outs), (fmi2Real * no)()

        def fail(function, status):
            raise PortFailure(name, FMICallException(function=function, status=status))
        self._fused_parts = (set_real, do_step, get_real, c, ivr, ni, ibuf, ovr, no, obuf, fail, name)

        def step(t, h, u):
            try:
                if ni:
                    ibuf[:] = u
                    status = set_real(c, ivr, ni, ibuf)
                    if status > _WARNING:
                        fail("fmi2SetReal", status)
                status = do_step(c, t, h, fmi2True)
                if status > _WARNING:
                    fail("fmi2DoStep", status)
                if no:
                    status = get_real(c, ovr, no, obuf)
                    if status > _WARNING:
                        fail("fmi2GetReal", status)
                return obuf[:]
            except PortFailure:
                raise
            except Exception as e:  # noqa: BLE001 - e.g. a value ctypes cannot convert
                raise PortFailure(name, e) from e
        return step

    def timed(self, tm: dict):
        name, clock = self.name, time.perf_counter
        tm["doStep"].setdefault(name, 0.0)

        def timed_step(t, h, u):
            c0 = clock()
            try:
                self._set(u)
                c1 = clock()
                self._step(t, h)
                c2 = clock()
                values = self.read()
            except Exception as e:  # noqa: BLE001
                raise PortFailure(name, e) from e
            c3 = clock()
            tm["exchange"] += (c1 - c0) + (c3 - c2)
            tm["doStep"][name] += c2 - c1
            return values
        return timed_step


