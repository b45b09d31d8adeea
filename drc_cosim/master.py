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

The run is organised the way FMPy's ``simulation.py`` organises ``simulateCS``: an
exchange object (:class:`_Exchange`: per component, the setter of its connected inputs and
the reader of its outputs), a recorder (:class:`_Recorder`), an initialization phase and a
step loop. A failing FMI call raises FMPy's ``FMICallException``, whose ``function`` and
``status`` say what failed; the loop index says which component.

The master knows nothing of what the FMUs model.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from fmpy.fmi1 import FMICallException

from .component import STATUS_LABELS, Component, LogSink, print_log
from .errors import CosimError, UnknownNameError, suggest
from .experiment import ComponentSpec, Experiment, Failure, RunResult  # noqa: F401 - ComponentSpec re-exported
from .naming import record_names, split_name
from .results import CsvWriter

__all__ = ["Master", "RunResult", "Failure", "Experiment", "ComponentSpec", "run"]


class _ComponentFailure(Exception):
    """An exception raised while the master was calling component `component` (None: the master)."""

    def __init__(self, component: str | None, error: BaseException, function: str | None = None):
        super().__init__(component, error)
        self.component, self.error = component, error
        self.function = getattr(error, "function", None) or function or "(outside an FMI call)"


def _timed(function, totals, key=None):
    """`function(i)` with its wall time added to ``totals[key]`` (``totals[i]`` when no key)."""
    clock = time.perf_counter

    def timed(i):
        c0 = clock()
        function(i)
        totals[i if key is None else key] += clock() - c0
    return timed


def _catch_sigint(flag: list):
    """Make Ctrl-C set `flag` instead of raising inside whatever runs (inside an FMU's Python doStep
    it would become an FMU error, or be handed back mid-step); a second Ctrl-C raises as usual.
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


class _Exchange:
    """The values moved between FMUs: per component, the buffer of what it was last read to
    hold, the reader refilling it and the setter of its connected inputs from those buffers.

    ``reads[i]`` lists the ScalarVariables of component i read after each of its steps (the
    sources of connections and the recorded variables); ``inputs[i]`` lists
    (input value reference, (source component, slot)) pairs.
    """

    def __init__(self, components: list[Component], reads: list[list], inputs: list[list]):
        self.readers = [self._reader(c, variables) for c, variables in zip(components, reads)]
        self.setters = [(c.real_setter([vr for vr, _ in ins]) if ins else None, [s for _, s in ins])
                        for c, ins in zip(components, inputs)]
        self.values: list[list[float]] = [[] for _ in self.readers]

    @staticmethod
    def _reader(comp: Component, variables: list) -> Callable[[], list]:
        reals = [v.valueReference for v in variables if v.type == "Real"]
        if len(reals) == len(variables):  # the usual case: one fmi2GetReal call
            return comp.real_getter(reals)
        fmu = comp.fmu
        getters = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Enumeration": fmu.getInteger,
                   "Boolean": fmu.getBoolean}
        order = [(getters[v.type], v.valueReference) for v in variables]
        return lambda: [float(get([vr])[0]) for get, vr in order]

    def set_inputs(self, i: int) -> None:
        setter, slots = self.setters[i]
        if setter is not None:
            values = self.values
            setter([values[ci][ix] for ci, ix in slots])

    def read(self, i: int) -> None:
        self.values[i] = self.readers[i]()


class _Recorder:
    """Rows ``[t, recorded values...]`` taken from the exchange buffers, kept in memory (numpy
    blocks of `BLOCK` rows, 8 bytes a value) and streamed to a CSV when the experiment names
    one (flushed every `flush_every` rows)."""

    BLOCK = 4096

    def __init__(self, columns: list[str], slots: list[tuple[int, int]], output: Path | None, flush_every: int):
        self.columns = ["time", *columns]
        self.slots = slots
        self._blocks: list[np.ndarray] = []
        self._k = self.BLOCK  # next free row of the last block
        self.writer = CsvWriter(output, self.columns, flush_every) if output else None

    def sample(self, t: float, values: list[list[float]]) -> None:
        row = [t, *[values[ci][ix] for ci, ix in self.slots]]
        if self._k == self.BLOCK:
            self._blocks.append(np.empty((self.BLOCK, len(self.columns))))
            self._k = 0
        self._blocks[-1][self._k] = row
        self._k += 1
        if self.writer is not None:
            self.writer.write(row)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()

    def data(self) -> np.ndarray:
        """The recorded rows, one per communication point reached."""
        if not self._blocks:
            return np.empty((0, len(self.columns)))
        return np.concatenate([*self._blocks[:-1], self._blocks[-1][:self._k]])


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
        # names and types checked before anything runs; these are the values set at initialization
        self.start = [comp.scalar_start(spec.start) for spec, comp in zip(experiment.components, self.components)]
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
        slot_of: dict[tuple[int, int, str], tuple[int, int]] = {}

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
        self.columns = record_names(self.exp.record, {c.name: c.names() for c in self.components}, self.lookup)
        self._record = []
        for ref in self.columns:
            ci, var = self.lookup(ref)
            if var.type not in ("Real", "Integer", "Boolean", "Enumeration"):
                raise CosimError(f"cannot record {ref}: {var.type} variables are not numeric")
            # a connected input is recorded as its source at t_k: the value the FMU holds at t_k
            source = self.source_of.get(f"{self.components[ci].name}.{var.name}")
            self._record.append(slot(*self.lookup(source)) if source else slot(ci, var))

    # -- running ----------------------------------------------------------------------------

    def _initialize(self, debug_logging: bool) -> None:
        """Instantiate, set up and initialize every FMU with its start values (FMI 2.0 order)."""
        exp = self.exp
        comp = None
        try:
            for comp, start in zip(self.components, self.start):
                fmu = comp.instantiate(debug_logging)
                fmu.setupExperiment(startTime=exp.start_time, stopTime=exp.stop_time)
                fmu.enterInitializationMode()
                comp.apply_start_values(start)
            for comp in self.components:
                comp.fmu.exitInitializationMode()
        except Exception as e:  # noqa: BLE001 - attributed to the component being initialized
            raise _ComponentFailure(comp.name if comp else None, e, "fmi2Instantiate") from e

    def _step_loop(self, exchange: _Exchange, recorder: _Recorder, stop_request: list, progress,
                   progress_every: int, tm: dict | None) -> int:
        """Step from start_time to stop_time; return the number of steps done.

        A failure inside raises :class:`_ComponentFailure` carrying the component and the
        steps done so far (``.steps``).
        """
        exp = self.exp
        h, t0, n = exp.step, exp.start_time, exp.n_steps
        fmus = [c.fmu for c in self.components]
        set_inputs, read = exchange.set_inputs, exchange.read

        def do_step(i):
            fmus[i].doStep(t, h)

        if tm is not None:
            set_inputs, read = (_timed(f, tm, "exchange") for f in (set_inputs, read))
            do_step = _timed(do_step, tm["doStep"])
        clock = time.perf_counter
        # Jacobi: everybody reads the values of t_k, then steps; Gauss-Seidel: in component
        # order, each one reads what the ones before it have just produced for t_k+1
        groups = [range(len(fmus))] if exp.algorithm == "jacobi" else [[i] for i in range(len(fmus))]
        done, i = 0, None
        try:
            recorder.sample(t0, exchange.values)
            for k in range(n):
                t = t0 + k * h
                for group in groups:
                    for i in group:
                        set_inputs(i)
                    for i in group:
                        do_step(i)
                    for i in group:
                        read(i)
                i = None
                c0 = clock() if tm is not None else 0.0
                recorder.sample(t0 + (k + 1) * h, exchange.values)
                done = k + 1  # rows 0..done are recorded: where a failure is reported from
                if tm is not None:
                    tm["record"] += clock() - c0
                    tm["steps"] += 1
                if progress is not None and done % progress_every == 0:
                    progress(done, n)
                if stop_request:
                    raise KeyboardInterrupt
        except (Exception, KeyboardInterrupt) as e:  # noqa: BLE001 - any failure ends the run cleanly
            failure = _ComponentFailure(None if i is None else self.components[i].name, e)
            failure.steps = done
            raise failure from e
        return done

    def _failure(self, f: _ComponentFailure, done: int, between_steps: bool) -> Failure:
        exp = self.exp
        t = exp.start_time + done * exp.step
        e = f.error
        if isinstance(e, KeyboardInterrupt):
            return Failure(t, done, None, "between steps" if between_steps else f.function, "interrupted", None,
                           "KeyboardInterrupt (Ctrl-C)")
        comp = self.components[self.index[f.component]] if f.component in self.index else None
        last_log = comp.last_log if comp else None
        if isinstance(e, FMICallException):
            status = STATUS_LABELS[e.status] if 0 <= e.status < len(STATUS_LABELS) else str(e.status)
            return Failure(t, done, f.component, e.function, status, last_log, str(e))
        return Failure(t, done, f.component, f.function, "exception", last_log, f"{type(e).__name__}: {e}")

    def run(self, progress: Callable[[int, int], None] | None = None, progress_every: int = 100,
            timing: bool = False, debug_logging: bool = False) -> RunResult:
        """Instantiate, initialize, step to the stop time (or the first failure) and free everything.

        Parameters
        ----------
        progress : callable, optional
            ``progress(k, n)`` every `progress_every` steps and at the end.
        timing : bool
            Accumulate wall time per FMU doStep, get/set exchange and recording into
            ``RunResult.timing`` (off: one test per step).
        debug_logging : bool
            Enable all FMU log categories (also "ok" messages).
        """
        exp = self.exp
        t0, h, n = exp.start_time, exp.step, exp.n_steps
        recorder = _Recorder(self.columns, self._record, exp.output, exp.flush_every)
        tm = {"doStep": [0.0] * len(self.components), "exchange": 0.0, "record": 0.0, "steps": 0} if timing else None
        t_start_run = time.perf_counter()
        stop_request: list = []  # Ctrl-C sets it; the loop stops at the next communication point
        previous_handler = _catch_sigint(stop_request)
        done, failure = 0, None
        try:
            self._initialize(debug_logging)
            exchange = _Exchange(self.components, self._reads, self._inputs)
            for i, comp in enumerate(self.components):  # the outputs at start_time, after initialization
                try:
                    exchange.read(i)
                except Exception as e:  # noqa: BLE001
                    raise _ComponentFailure(comp.name, e, "fmi2GetReal") from e
            done = self._step_loop(exchange, recorder, stop_request, progress, progress_every, tm)
        except _ComponentFailure as f:
            done = getattr(f, "steps", 0)
            failure = self._failure(f, done, bool(stop_request))
        except KeyboardInterrupt as e:  # a second Ctrl-C during initialization
            failure = self._failure(_ComponentFailure(None, e), done, False)
        finally:
            _restore_sigint(previous_handler)
            recorder.close()
            for comp in self.components:
                fatal = failure is not None and failure.component == comp.name and failure.status == "fatal"
                comp.free(terminate=not fatal)
        if progress is not None:
            progress(done, n)
        timing_out = None
        if tm is not None:
            timing_out = {"wall": time.perf_counter() - t_start_run, "steps": tm["steps"], "exchange": tm["exchange"],
                          "record": tm["record"], "doStep": dict(zip([c.name for c in self.components], tm["doStep"]))}
        return RunResult(exp.name, exp.algorithm, failure is None, done, t0 + done * h, recorder.columns,
                         exp.output, failure, timing_out, recorder.data())


def run(experiment: Experiment, log_sink: LogSink | None = print_log, **kwargs) -> RunResult:
    """Resolve and run `experiment`; keyword arguments go to :meth:`Master.run`."""
    return Master(experiment, log_sink).run(**kwargs)
