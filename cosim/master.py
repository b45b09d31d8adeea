"""Fixed-step FMI 2.0 co-simulation master on FMPy's ``FMU2Slave``.

The master connects Real outputs to Real inputs of co-simulation FMUs and advances them
on the grid ``t_k = start_time + k * step`` (an integer step counter, so no round-off
drift over many steps). Two exchange orders:

- ``jacobi`` (default): every FMU gets its inputs from the outputs all FMUs had at t_k,
  then all step from t_k to t_k+1. Right when no FMU has direct feed-through, and the
  result does not depend on the component order.
- ``gauss-seidel``: the FMUs step one after the other in component order; each gets its
  inputs from the latest outputs, so a later FMU sees outputs at t_k+1 of earlier ones.

Recording: row k holds, at t_k, every recorded output as read from its FMU; a recorded
*connected input* holds the value of its source at t_k, which under both orders is the
value the FMU holds at t_k (see :func:`_record_slots`). Rows stream to CSV as the run
goes, so a run stopped by an FMU error status or Ctrl-C keeps every row up to the last
communication point reached, and :class:`RunResult` says where and why it stopped.

The master knows nothing of what the FMUs model.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy.fmi1 import FMICallException

from .component import STATUS_LABELS, Component, CosimError, LogSink, UnknownNameError, print_log, suggest
from .results import CsvWriter

ALGORITHMS = ("jacobi", "gauss-seidel")


@dataclass
class ComponentSpec:
    """A named FMU instance and its start values (name -> value; a list fills ``x[1..n]``)."""

    name: str
    fmu: Path
    start: dict = field(default_factory=dict)


@dataclass
class Experiment:
    """Everything the master needs; built from a scenario file by :mod:`cosim.scenario`.

    Parameters
    ----------
    components : sequence of ComponentSpec
        In Gauss-Seidel stepping order.
    connections : sequence of (str, str)
        ("comp.output", "comp.input") pairs, Real variables.
    step, stop_time, start_time : float
        Communication step and time span [s].
    record : "*" or sequence of str
        "comp.var", "comp.*" (its inputs and outputs) or "*" (all inputs and outputs).
    output : path or None
        CSV file; None keeps the rows in memory only (``RunResult.data``).
    """

    components: Sequence[ComponentSpec]
    connections: Sequence[tuple[str, str]]
    step: float
    stop_time: float
    start_time: float = 0.0
    algorithm: str = "jacobi"
    record: str | Sequence[str] = "*"
    output: Path | None = None
    flush_every: int = 200
    name: str = "run"

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        if not (self.step > 0 and np.isfinite(self.step)):
            raise ValueError(f"step must be a finite number > 0 s, got {self.step!r}")
        span = (self.stop_time - self.start_time) / self.step
        if not span >= 0 or abs(span - round(span)) > 1e-6:
            raise ValueError(f"stop_time - start_time ({self.stop_time} - {self.start_time} s) must be a "
                             f"non-negative whole number of steps of {self.step} s")
        if not isinstance(self.flush_every, int) or self.flush_every < 1:
            raise ValueError(f"flush_every must be an integer >= 1, got {self.flush_every!r}")

    @property
    def n_steps(self) -> int:
        return int(round((self.stop_time - self.start_time) / self.step))


@dataclass
class Failure:
    """Where and why a run stopped early."""

    time: float
    step: int
    component: str | None
    function: str
    status: str
    last_log: str | None
    message: str

    def __str__(self) -> str:
        who = f"component {self.component!r}" if self.component else "the master"
        log = f"; last FMU log: {self.last_log}" if self.last_log else ""
        return (f"stopped at t = {self.time:.6g} s (step {self.step}) in {who}, {self.function}: "
                f"{self.status}{log} ({self.message})")


@dataclass
class RunResult:
    """Outcome of :meth:`Master.run`. ``data`` holds the rows when no CSV was written."""

    name: str
    algorithm: str
    completed: bool
    steps: int
    t_end: float
    columns: list[str]
    output: Path | None
    failure: Failure | None = None
    timing: dict | None = None
    data: np.ndarray | None = None


def _timed(function, totals, key=None):
    """`function(i)` with its wall time added to ``totals[key]`` (``totals[i]`` when no key)."""
    clock = time.perf_counter

    def timed(i):
        c0 = clock()
        function(i)
        totals[i if key is None else key] += clock() - c0
    return timed


def _catch_sigint(flag: list):
    """Make Ctrl-C set `flag` instead of raising inside whatever runs (an FMU's Python doStep
    would turn the KeyboardInterrupt into fmi2Fatal); a second Ctrl-C raises as usual.
    Returns the previous handler, or None off the main thread (where nothing is changed)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        if flag:
            signal.signal(signal.SIGINT, previous)
            raise KeyboardInterrupt
        flag.append(True)
    signal.signal(signal.SIGINT, handler)
    return previous


def _restore_sigint(previous) -> None:
    if previous is not None:
        signal.signal(signal.SIGINT, previous)


def split_name(ref: str) -> tuple[str, str]:
    """("comp", "var") from "comp.var" (the variable part may itself contain dots)."""
    comp, dot, var = ref.partition(".")
    if not dot or not comp or not var:
        raise CosimError(f"{ref!r} is not of the form 'component.variable'")
    return comp, var


class Master:
    """Resolve an :class:`Experiment` (load model descriptions, names -> value references), then run it.

    All name errors are raised here, before any FMU is instantiated.
    """

    def __init__(self, experiment: Experiment, log_sink: LogSink | None = print_log):
        self.exp = experiment
        self.components: list[Component] = []
        for spec in experiment.components:
            if any(c.name == spec.name for c in self.components):
                raise CosimError(f"component name {spec.name!r} is used twice")
            if "." in spec.name:
                raise CosimError(f"component name {spec.name!r} must not contain '.'")
            self.components.append(Component(spec.name, spec.fmu, log_sink))
        self.index = {c.name: i for i, c in enumerate(self.components)}
        for spec, comp in zip(experiment.components, self.components):
            for name, value in spec.start.items():
                for scalar, v in comp.expand(name, value):
                    comp._coerce(comp.variable(scalar), v)  # types checked before anything runs
        self._resolve()

    def component(self, name: str) -> Component:
        try:
            return self.components[self.index[name]]
        except KeyError:
            raise UnknownNameError(f"no component {name!r} in this scenario."
                                   + suggest(name, self.index, "components")) from None

    def lookup(self, ref: str):
        """(component index, ScalarVariable) for "comp.var"."""
        comp, var = split_name(ref)
        c = self.component(comp)
        return self.index[comp], c.variable(var)

    # -- resolution: names -> value references and buffer slots, done once ------------------

    def _resolve(self) -> None:
        n = len(self.components)
        self._reads: list[list] = [[] for _ in range(n)]  # per component: ScalarVariables read each step
        slot_of: dict[tuple[int, int], tuple[int, int]] = {}

        def slot(ci, var):
            key = (ci, var.valueReference, var.type)
            if key not in slot_of:
                slot_of[key] = (ci, len(self._reads[ci]))
                self._reads[ci].append(var)
            return slot_of[key]

        self._inputs: list[list[tuple[int, tuple[int, int]]]] = [[] for _ in range(n)]
        self.source_of: dict[str, str] = {}
        for src, dst in self.exp.connections:
            si, svar = self.lookup(src)
            di, dvar = self.lookup(dst)
            if svar.causality != "output":
                raise CosimError(f"connection {src} -> {dst}: {src} is a(n) {svar.causality}, not an output")
            if dvar.causality != "input":
                raise CosimError(f"connection {src} -> {dst}: {dst} is a(n) {dvar.causality}, not an input")
            if svar.type != "Real" or dvar.type != "Real":
                raise CosimError(f"connection {src} -> {dst}: only Real variables can be connected "
                                 f"({svar.type} -> {dvar.type})")
            key = f"{self.components[di].name}.{dvar.name}"
            if key in self.source_of:
                raise CosimError(f"input {dst} is connected twice ({self.source_of[key]} and {src})")
            self.source_of[key] = f"{self.components[si].name}.{svar.name}"
            self._inputs[di].append((dvar.valueReference, slot(si, svar)))
        self.columns = self._record_names()
        self._record = []
        for ref in self.columns:
            ci, var = self.lookup(ref)
            if var.type not in ("Real", "Integer", "Boolean", "Enumeration"):
                raise CosimError(f"cannot record {ref}: {var.type} variables are not numeric")
            source = self.source_of.get(f"{self.components[ci].name}.{var.name}")
            self._record.append(slot(*self.lookup(source)) if source else slot(ci, var))

    def _record_names(self) -> list[str]:
        spec = self.exp.record
        items = [spec] if isinstance(spec, str) else list(spec)
        names: list[str] = []
        for item in items:
            if item == "*":
                names += [f"{c.name}.{v}" for c in self.components for v in c.names()]
            elif item.endswith(".*"):
                names += [f"{item[:-2]}.{v}" for v in self.component(item[:-2]).names()]
            else:
                self.lookup(item)
                names.append(item)
        return list(dict.fromkeys(names))

    def _readers(self) -> list[Callable[[], list]]:
        """Per component, a function returning the current values of its read slots as floats."""
        readers = []
        for comp, variables in zip(self.components, self._reads):
            fmu = comp.fmu
            reals = [v.valueReference for v in variables if v.type == "Real"]
            if len(reals) == len(variables):  # the usual case: one getReal call
                readers.append(comp.real_getter(reals))
                continue
            getters = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Enumeration": fmu.getInteger,
                       "Boolean": fmu.getBoolean}
            order = [(getters[v.type], v.valueReference) for v in variables]

            def read(order=order):
                return [float(get([vr])[0]) for get, vr in order]
            readers.append(read)
        return readers

    # -- running ----------------------------------------------------------------------------

    def run(self, progress: Callable[[int, int], None] | None = None, progress_every: int = 100,
            timing: bool = False, debug_logging: bool = False) -> RunResult:
        """Instantiate, initialize, step to the stop time (or the first failure) and free everything.

        Parameters
        ----------
        progress : callable, optional
            ``progress(k, n)`` every `progress_every` steps and at the end.
        timing : bool
            Accumulate wall time per FMU doStep, get/set exchange and CSV writing into
            ``RunResult.timing`` (off: a couple of boolean tests per step).
        debug_logging : bool
            Enable all FMU log categories (also "ok" messages).
        """
        exp = self.exp
        h, t0, n = exp.step, exp.start_time, exp.n_steps
        jacobi = exp.algorithm == "jacobi"
        writer = CsvWriter(exp.output, ["time", *self.columns], exp.flush_every) if exp.output else None
        memory: list[list[float]] | None = [] if writer is None else None
        clock = time.perf_counter
        tm = {"doStep": [0.0] * len(self.components), "exchange": 0.0, "record": 0.0, "steps": 0}
        t_start_run = clock()
        stop_request = []  # Ctrl-C sets it; the loop stops at the next communication point
        previous_handler = _catch_sigint(stop_request)
        where = [None, "fmi2Instantiate"]  # component name, FMI function: updated before each call
        done = 0
        failure = None
        try:
            for comp, spec in zip(self.components, exp.components):
                where[:] = [comp.name, "fmi2Instantiate"]
                fmu = comp.instantiate(debug_logging)
                where[1] = "fmi2SetupExperiment"
                fmu.setupExperiment(startTime=t0, stopTime=exp.stop_time)
                where[1] = "fmi2EnterInitializationMode"
                fmu.enterInitializationMode()
                where[1] = "fmi2Set* (start values)"
                comp.apply_start_values(spec.start)
            for comp in self.components:
                where[:] = [comp.name, "fmi2ExitInitializationMode"]
                comp.fmu.exitInitializationMode()
            readers = self._readers()
            fmus = [c.fmu for c in self.components]
            names = [c.name for c in self.components]
            inputs = [(comp.real_setter([vr for vr, _ in ins]) if ins else None, [s for _, s in ins])
                      for comp, ins in zip(self.components, self._inputs)]
            rec = self._record
            where[:] = [None, "fmi2GetReal"]
            vals = [read() for read in readers]

            def emit(t):
                row = [t, *[vals[ci][ix] for ci, ix in rec]]
                if writer is not None:
                    writer.write(row)
                else:
                    memory.append(row)

            def set_inputs(i):
                setter, slots = inputs[i]
                if setter is not None:
                    where[:] = [names[i], "fmi2SetReal"]
                    setter([vals[ci][ix] for ci, ix in slots])

            def do_step(i):
                where[:] = [names[i], "fmi2DoStep"]
                fmus[i].doStep(t, h)

            def read(i):
                where[:] = [names[i], "fmi2GetReal"]
                vals[i] = readers[i]()

            if timing:
                set_inputs, read = (_timed(f, tm, "exchange") for f in (set_inputs, read))
                do_step = _timed(do_step, tm["doStep"])
            # Jacobi: everybody reads the values of t_k, then steps; Gauss-Seidel: in component
            # order, each one reads what the ones before it have just produced for t_k+1
            groups = [range(len(fmus))] if jacobi else [[i] for i in range(len(fmus))]
            emit(t0)
            for k in range(n):
                t = t0 + k * h
                for group in groups:
                    for i in group:
                        set_inputs(i)
                    for i in group:
                        do_step(i)
                    for i in group:
                        read(i)
                if timing:
                    c0 = clock()
                emit(t0 + (k + 1) * h)
                done = k + 1  # rows 0..done are written: where a failure is reported from
                if timing:
                    tm["record"] += clock() - c0
                    tm["steps"] += 1
                if progress is not None and done % progress_every == 0:
                    progress(done, n)
                if stop_request:
                    raise KeyboardInterrupt
        except FMICallException as e:
            comp = self.component(where[0]) if where[0] else None
            status = STATUS_LABELS[e.status] if 0 <= e.status < len(STATUS_LABELS) else str(e.status)
            failure = Failure(t0 + done * h, done, where[0], where[1], status, comp.last_log if comp else None, str(e))
        except KeyboardInterrupt:
            failure = Failure(t0 + done * h, done, None, "between steps" if stop_request else where[1],
                              "interrupted", None, "KeyboardInterrupt (Ctrl-C)")
        except (CosimError, Exception) as e:  # noqa: BLE001 - any FMU/ctypes failure ends the run cleanly
            comp = self.component(where[0]) if where[0] in self.index else None
            failure = Failure(t0 + done * h, done, where[0], where[1], "exception", comp.last_log if comp else None,
                              f"{type(e).__name__}: {e}")
        finally:
            _restore_sigint(previous_handler)
            if writer is not None:
                writer.close()
            for comp in self.components:
                fatal = failure is not None and failure.component == comp.name and failure.status == "fatal"
                comp.free(terminate=not fatal)
        if progress is not None:
            progress(done, n)
        wall = clock() - t_start_run
        timing_out = None
        if timing:
            timing_out = {"wall": wall, "steps": tm["steps"], "exchange": tm["exchange"], "record": tm["record"],
                          "doStep": dict(zip([c.name for c in self.components], tm["doStep"]))}
        data = np.asarray(memory, dtype=float).reshape(-1, len(self.columns) + 1) if memory is not None else None
        return RunResult(exp.name, exp.algorithm, failure is None, done, t0 + done * h, ["time", *self.columns],
                         exp.output, failure, timing_out, data)


def run(experiment: Experiment, log_sink: LogSink | None = print_log, **kwargs) -> RunResult:
    """Resolve and run `experiment`; keyword arguments go to :meth:`Master.run`."""
    return Master(experiment, log_sink).run(**kwargs)

