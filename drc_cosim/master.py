"""Fixed-step FMI 2.0 co-simulation master: FMUs as blocks in the one loop, plus FMU policy.

The stepping itself is `drc_cosim.loop.Loop` -- the loop `drc_cosim.blocks.interconnect`
runs for Python blocks -- with every component an `drc_cosim.fmu_block.FmuBlock`, on the
grid ``t_k = start_time + k * step`` (an integer step counter: no drift) in either exchange
order (``jacobi``, the default, or ``gauss-seidel`` in component order). What the master
adds is FMU policy:

- names checked against the modelDescriptions before any FMU is instantiated (causality,
  type, connected twice, with suggestions), start values type-checked;
- the scenario's exogenous inputs and connection transforms (`drc_cosim.signals`);
- recording: row k holds, at t_k, every recorded variable as read from its FMU; a recorded
  *driven input* holds what its wiring gives at t_k (its source's value, through its
  transform; or its signal's value). Rows stream to CSV in chunks of ``flush_every`` as the
  run goes, so a run stopped by an FMU error status or Ctrl-C keeps every row up to the
  last communication point reached;
- Ctrl-C stops the run at the next communication point; an FMU error status or exception
  ends it with a :class:`Failure` naming the component, the FMI function, the status and
  the FMU's last log line; every FMU is terminated (unless fatal) and freed.

The master knows nothing of what the FMUs model.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable

from fmpy.fmi1 import FMICallException

from .component import STATUS_LABELS, LogSink, print_log
from .errors import CosimError, UnknownNameError, suggest
from .experiment import ComponentSpec, Experiment, Failure, RunResult  # noqa: F401 - ComponentSpec re-exported
from .fmu_block import FmuBlock
from .loop import Loop, StepError
from .naming import record_names, split_name
from .results import CsvWriter

__all__ = ["Master", "RunResult", "Failure", "Experiment", "ComponentSpec", "run"]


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


class Master:
    """Resolve an :class:`Experiment` (load model descriptions, check names), then run it.

    All name errors are raised here, before any FMU is instantiated.
    """

    def __init__(self, experiment: Experiment, log_sink: LogSink | None = print_log):
        self.exp = experiment
        self.components: list[FmuBlock] = []
        for spec in experiment.components:
            if any(c.name == spec.name for c in self.components):
                raise CosimError(f"component name {spec.name!r} is used twice")
            if "." in spec.name:
                raise CosimError(f"component name {spec.name!r} must not contain '.'")
            # names and types of the start values are checked here, before anything runs
            self.components.append(FmuBlock(spec.fmu, spec.name, spec.start, log_sink))
        self.index = {c.name: i for i, c in enumerate(self.components)}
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

    # -- resolution: every name checked against the modelDescriptions, once --------------------

    def _resolve(self) -> None:
        exp = self.exp
        self.source_of: dict[str, str] = {}
        for src, dst in exp.connections:
            _, svar = self.lookup(src)
            _, dvar = self.lookup(dst)
            if svar.causality != "output":
                raise CosimError(f"connection {src} -> {dst}: {src} is a(n) {svar.causality}, not an output")
            if dvar.causality != "input":
                raise CosimError(f"connection {src} -> {dst}: {dst} is a(n) {dvar.causality}, not an input")
            if svar.type != "Real" or dvar.type != "Real":
                raise CosimError(f"connection {src} -> {dst}: only Real variables can be connected "
                                 f"({svar.type} -> {dvar.type})")
            if dst in self.source_of:
                raise CosimError(f"input {dst} is connected twice ({self.source_of[dst]} and {src})")
            self.source_of[dst] = src
        for table, what in ((exp.inputs, "inputs"), (exp.transforms, "transforms")):
            for ref in table:
                _, var = self.lookup(ref)
                if var.causality != "input" or var.type != "Real":
                    raise CosimError(f"{what}.{ref}: {ref} is a {var.type} {var.causality}; signals and "
                                     f"transforms drive Real inputs only")
        self.columns = record_names(exp.record, {c.name: c.names() for c in self.components}, self.lookup)
        for ref in self.columns:
            _, var = self.lookup(ref)
            if var.type not in ("Real", "Integer", "Boolean", "Enumeration"):
                raise CosimError(f"cannot record {ref}: {var.type} variables are not numeric")
        self.loop = Loop({c.name: c for c in self.components}, exp.connections, step=exp.step,
                         stop_time=exp.stop_time, start_time=exp.start_time, algorithm=exp.algorithm,
                         inputs=exp.inputs, transforms=exp.transforms, record=self.columns)

    # -- running ----------------------------------------------------------------------------

    def _failure(self, f: StepError, between_steps: bool) -> Failure:
        exp = self.exp
        done = f.steps
        t = exp.start_time + done * exp.step
        e = f.error
        if isinstance(e, KeyboardInterrupt):
            return Failure(t, done, None, "between steps" if between_steps else f.function, "interrupted", None,
                           "KeyboardInterrupt (Ctrl-C)")
        comp = self.components[self.index[f.block]] if f.block in self.index else None
        last_log = comp.last_log if comp else None
        if isinstance(e, FMICallException):
            status = STATUS_LABELS[e.status] if 0 <= e.status < len(STATUS_LABELS) else str(e.status)
            return Failure(t, done, f.block, e.function, status, last_log, str(e))
        # the loop's phases, named as the FMI calls they stand for
        function = {"reset": "fmi2Instantiate", "output": "fmi2GetReal", "step": "(outside an FMI call)"}.get(
            f.function, f.function)
        return Failure(t, done, f.block, function, "exception", last_log, f"{type(e).__name__}: {e}")

    def run(self, progress: Callable[[int, int], None] | None = None, progress_every: int = 100,
            timing: bool = False, debug_logging: bool = False) -> RunResult:
        """Instantiate, initialize, step to the stop time (or the first failure) and free everything.

        Parameters
        ----------
        progress : callable, optional
            ``progress(k, n)`` every `progress_every` steps and at the end.
        timing : bool
            Accumulate wall time per FMU doStep, get/set exchange and recording into
            ``RunResult.timing`` (off: no clock read in the loop).
        debug_logging : bool
            Enable all FMU log categories (also "ok" messages).
        """
        exp = self.exp
        t0, h, n = exp.start_time, exp.step, exp.n_steps
        for comp in self.components:
            comp.debug_logging = debug_logging
        writer = CsvWriter(exp.output, ["time", *self.columns], exp.flush_every) if exp.output else None
        tm = ({"doStep": {c.name: 0.0 for c in self.components}, "exchange": 0.0, "record": 0.0, "steps": 0}
              if timing else None)
        t_start_run = time.perf_counter()
        stop_request: list = []  # Ctrl-C sets it; the loop stops at the next communication point
        previous_handler = _catch_sigint(stop_request)
        failure = None
        try:
            data = self.loop.run(sink=writer.write_rows if writer else None,
                                 chunk=exp.flush_every if writer else 256, progress=progress,
                                 progress_every=progress_every, stop=stop_request, timing=tm)
            done = n
        except StepError as f:
            data, done = f.record, f.steps
            failure = self._failure(f, bool(stop_request))
        finally:
            _restore_sigint(previous_handler)
            if writer is not None:
                writer.close()
            for comp in self.components:
                fatal = failure is not None and failure.component == comp.name and failure.status == "fatal"
                comp.free(terminate=not fatal)
        if progress is not None:
            progress(done, n)
        timing_out = None
        if tm is not None:
            timing_out = {"wall": time.perf_counter() - t_start_run, "steps": tm["steps"], "exchange": tm["exchange"],
                          "record": tm["record"], "doStep": dict(tm["doStep"])}
        return RunResult(exp.name, exp.algorithm, failure is None, done, t0 + done * h, ["time", *self.columns],
                         exp.output, failure, timing_out, data)


def run(experiment: Experiment, log_sink: LogSink | None = print_log, **kwargs) -> RunResult:
    """Resolve and run `experiment`; keyword arguments go to :meth:`Master.run`."""
    return Master(experiment, log_sink).run(**kwargs)
