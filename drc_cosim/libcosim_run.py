"""Run a co-simulation experiment in libcosim (Open Simulation Platform), a second, independent master.

libcosim (PyPI ``libcosimpy``, a C++ library behind ctypes) loads the FMUs with FMI Library
and calls them in-process, so pythonfmu FMUs run exactly as they ship. Its fixed-step
algorithm steps every FMU from t_k to t_k+1 and only then transfers outputs to inputs:
that is Jacobi exchange, the same as the FMPy master's default (``algorithm = "jacobi"``).

What comes in is the same :class:`drc_cosim.experiment.Experiment` the FMPy master runs (or a
scenario file, bundled name or table, through :func:`drc_cosim.scenario.as_experiment`); what
comes out is the same :class:`drc_cosim.experiment.RunResult`, with the same column names
("time", "comp.var", in the same order: :func:`drc_cosim.naming.record_names` on the
modelDescription) and row k at t_k = start_time + k * step, so the two masters' results
can be compared column by column.

    python -m drc_cosim.libcosim_run scenario.toml --out run.csv

Time in libcosim is an integer number of nanoseconds: the step must be a whole number of ns.

Exogenous inputs (a scenario's ``[inputs]``, :mod:`drc_cosim.signals`) are set through
libcosim's override manipulator before each step, the value of t_k for the step from t_k:
the FMPy master's rule, so both masters give the same numbers. Transforms of connected values
(``[transforms]``) are refused (:class:`NotSupportedError`): libcosim moves a connected value
inside its step, and libcosimpy offers no call between its initialization and the first step
where the master could read the source at the start time and set the transformed value.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from fmpy import read_model_description

from .component import check_fmu_path
from .errors import CosimError, UnknownNameError, suggest
from .experiment import Experiment, Failure, RunResult
from .naming import expand_start, record_names, split_name
from .results import CsvWriter, Results
from .scenario import as_experiment
from .signals import Chain, check_chain

NS = 1_000_000_000  # libcosim time unit per second


class NotSupportedError(CosimError):
    """An experiment libcosim cannot run as asked (Gauss-Seidel exchange, transforms); the FMPy master can."""


def _libcosim():
    """The libcosimpy classes, imported late so that `drc_cosim` imports without libcosim installed."""
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    return SimpleNamespace(Execution=CosimExecution, LocalSlave=CosimLocalSlave, Observer=CosimObserver,
                           Manipulator=CosimManipulator, Type=CosimVariableType,
                           Causality=CosimVariableCausality, LogLevel=CosimLogLevel,
                           log_output_level=log_output_level)


def to_ns(seconds: float, what: str) -> int:
    """`seconds` as integer nanoseconds; ValueError if it is not a whole number of ns."""
    ns = round(seconds * NS)
    if not np.isfinite(seconds) or abs(ns - seconds * NS) > 1e-3:
        raise ValueError(f"{what} = {seconds!r} s must be a finite whole number of nanoseconds for libcosim")
    return int(ns)


class LibcosimRun:
    """An experiment set up in a libcosim execution: slaves added, start values and connections applied.

    Parameters
    ----------
    experiment : Experiment, path, bundled scenario name or scenario table
        See :func:`drc_cosim.scenario.as_experiment`. Only Jacobi exchange exists in libcosim's
        fixed-step algorithm.
    log_level : str
        libcosim's own log threshold ("warning" keeps FMU and library chatter off stderr).
    """

    def __init__(self, experiment, log_level: str = "warning", fmu_dir: Path | str | None = None):
        self.exp: Experiment = as_experiment(experiment, fmu_dir)
        if self.exp.algorithm != "jacobi":
            raise NotSupportedError(f"libcosim's fixed-step algorithm exchanges values Jacobi-style; the experiment "
                                    f"asks for {self.exp.algorithm!r}")
        if self.exp.transforms:
            raise NotSupportedError(f"libcosim cannot apply transforms of connected values (transforms of "
                                    f"{', '.join(self.exp.transforms)}): it moves connected values inside its step, "
                                    f"with no hook before the first one; run this scenario with the FMPy master")
        self.lc = _libcosim()
        self.lc.log_output_level(getattr(self.lc.LogLevel, log_level.upper()))
        self.step_ns = to_ns(self.exp.step, "step")
        self.start_ns = to_ns(self.exp.start_time, "start_time")
        self.n_steps = self.exp.n_steps
        self.execution = self.lc.Execution.from_step_size(self.step_ns)
        self.index: dict[str, int] = {}
        self.variables: dict[str, dict[str, object]] = {}
        self.io_names: dict[str, list[str]] = {}
        for spec in self.exp.components:
            path = check_fmu_path(Path(spec.fmu))
            slave = self.lc.LocalSlave(fmu_path=str(path.resolve()), instance_name=spec.name)
            self.index[spec.name] = self.execution.add_local_slave(slave)
            self.variables[spec.name] = {v.name.decode(): v for v in self.execution.slave_variables(self.index[spec.name])}
            # modelDescription order, as the FMPy master records: the same columns from both masters
            self.io_names[spec.name] = [v.name for v in read_model_description(str(path), validate=False).modelVariables
                                        if v.causality in ("input", "output")]
        for spec in self.exp.components:
            for name, value in expand_start(spec.start, self.variables[spec.name], spec.name).items():
                self.set_initial(spec.name, name, value)
        self.source_of: dict[str, str] = {}
        for src, dst in self.exp.connections:
            self.connect(src, dst)
            self.source_of[dst] = src
        self.signals: list[tuple[int, int, Chain]] = []  # (slave index, value reference, chain)
        for ref, chain in self.exp.inputs.items():
            index, var = self.variable(ref)
            if var.causality != self.lc.Causality.INPUT.value or var.type != self.lc.Type.REAL.value:
                raise CosimError(f"inputs.{ref}: signals drive Real inputs only")
            if ref in self.source_of:
                raise CosimError(f"input {ref} is driven twice ({self.source_of[ref]} and input signal {ref})")
            self.signals.append((index, var.reference, Chain(check_chain(chain, f"inputs.{ref}"), False,
                                                             self.exp.start_time, self.exp.step, self.n_steps + 1)))
        self._signal_of = {ref: i for i, ref in enumerate(self.exp.inputs)}
        self.columns = record_names(self.exp.record, self.io_names, self.variable)
        self.observer = self.lc.Observer.create_last_value()
        self.execution.add_observer(self.observer)
        # the last-value observer is read after each step; the initial row (after libcosim's
        # initialization, before step 1) only a time-series observer keeps
        self.initial = self.lc.Observer.create_time_series()
        self.execution.add_observer(self.initial)
        # a connected input is recorded as its source's value at t_k (libcosim's observer would show the
        # value the input had during the step just taken), the FMPy master's convention
        self._observed = [self.variable(self.source_of.get(ref, ref)) for ref in self.columns]
        for index, var in self._observed:
            self.initial.start_time_series(index, var.reference, self.lc.Type.REAL)
        self.manipulator = self.lc.Manipulator.create_override()
        self.execution.add_manipulator(self.manipulator)

    # -- names -------------------------------------------------------------------------------
    def variable(self, ref: str):
        """(slave index, libcosim variable description) for "comp.var"."""
        comp, var = split_name(ref)
        if comp not in self.index:
            raise UnknownNameError(f"no component {comp!r}." + suggest(comp, self.index, "components"))
        table = self.variables[comp]
        if var not in table:
            raise UnknownNameError(f"component {comp!r} has no variable {var!r}." + suggest(var, table, "variables"))
        return self.index[comp], table[var]

    # -- set-up --------------------------------------------------------------------------------
    def set_initial(self, comp: str, name: str, value) -> None:
        """Start value of scalar parameter or input `name` (vectors: :func:`drc_cosim.naming.expand_start`)."""
        index, var = self.variable(f"{comp}.{name}")
        C = self.lc.Causality
        if var.causality not in (C.PARAMETER.value, C.INPUT.value):
            raise CosimError(f"component {comp!r}: {name} is a(n) {C(var.causality).name.lower()}, only "
                             "parameters and inputs take start values")
        T = self.lc.Type
        setters = {T.REAL.value: (self.execution.real_initial_value, float),
                   T.INTEGER.value: (self.execution.integer_initial_value, int),
                   T.BOOLEAN.value: (self.execution.boolean_initial_value, bool),
                   T.STRING.value: (self.execution.string_initial_value, str)}
        setter, cast = setters[var.type]
        if not setter(index, var.reference, cast(value)):
            raise CosimError(f"libcosim refused start value {comp}.{name} = {value!r}")

    def connect(self, src: str, dst: str) -> None:
        si, svar = self.variable(src)
        di, dvar = self.variable(dst)
        if svar.causality != self.lc.Causality.OUTPUT.value or dvar.causality != self.lc.Causality.INPUT.value:
            raise CosimError(f"connection {src} -> {dst} must go from an output to an input")
        # libcosimpy returns libcosim's raw status here (0 = success), unlike its other setters
        if self.execution.connect_real_variables(si, svar.reference, di, dvar.reference) not in (0, True):
            raise CosimError(f"libcosim refused connection {src} -> {dst}")

    # -- running ---------------------------------------------------------------------------------
    def _reader(self):
        by_slave: dict[int, list[tuple[int, int]]] = {}
        for column, (index, var) in enumerate(self._observed):
            by_slave.setdefault(index, []).append((column, var.reference))
        groups = [(index, [c for c, _ in items], [r for _, r in items]) for index, items in by_slave.items()]

        def read(row: np.ndarray) -> None:
            for index, cols, refs in groups:
                row[cols] = self.observer.last_real_values(index, refs)
        return read

    def _read_initial(self, row: np.ndarray) -> None:
        for column, (index, var) in enumerate(self._observed):
            # libcosimpy trims samples whose step number is 0 as if unused, minus one: asking for two
            # samples from step 0 returns exactly the step-0 one
            _, steps, values = self.initial.time_series_real_samples(index, var.reference, 0, 2)
            row[column] = values[0] if steps and steps[0] == 0 else np.nan
        for index, reference in {(index, var.reference) for index, var in self._observed}:
            self.initial.stop_time_series(index, reference, self.lc.Type.REAL)

    def run(self, output: Path | str | None = None, progress=None, progress_every: int = 100) -> RunResult:
        """Step to the stop time (or the first failure, or Ctrl-C), recording every row.

        Parameters
        ----------
        output : path, optional
            Also stream the rows to this CSV (default: the experiment's ``output``).
        progress : callable, optional
            ``progress(k, n)`` every `progress_every` steps and at the end.

        Returns
        -------
        RunResult
            Row k holds the values at t_k. Row 0 is what libcosim observed after its
            initialization (its first ``step`` call initializes the FMUs and steps once).
            libcosim reports a failed step without the component or FMI function: the
            failure names the master and libcosim's last error message.
        """
        exp = self.exp
        output = output if output is not None else exp.output
        read = self._reader()
        n = self.n_steps
        data = np.empty((n + 1, len(self.columns) + 1))
        data[:, 0] = [(self.start_ns + k * self.step_ns) / NS for k in range(n + 1)]
        writer = CsvWriter(output, ["time", *self.columns], exp.flush_every) if output else None
        # exogenous inputs: all their values up front (a few per step), grouped per slave for one call
        signal_values = [chain.values(0, n + 1) for _, _, chain in self.signals]
        by_slave: dict[int, list[int]] = {}
        for i, (index, _, _) in enumerate(self.signals):
            by_slave.setdefault(index, []).append(i)
        overrides = [(index, [self.signals[i][1] for i in items], items) for index, items in by_slave.items()]
        recorded = [(1 + col, self._signal_of[ref]) for col, ref in enumerate(self.columns) if ref in self._signal_of]
        for col, i in recorded:
            data[:, col] = signal_values[i]
        done, failure = 0, None
        try:
            for k in range(n):
                for index, refs, items in overrides:
                    if not self.manipulator.slave_real_values(index, refs, [signal_values[i][k] for i in items]):
                        raise CosimError(f"libcosim refused the input signal values of slave {index} at step {k}")
                if not self.execution.step(1):
                    status = self.execution.status()
                    failure = Failure(data[k, 0], k, None, "cosim_execution_step", "error", None,
                                      f"libcosim step {k} failed: {getattr(status, 'error_code', status)}")
                    break
                if k == 0:
                    self._read_initial(data[0, 1:])
                    for col, i in recorded:
                        data[0, col] = signal_values[i][0]
                    if writer is not None:
                        writer.write(data[0])
                read(data[k + 1, 1:])
                for col, i in recorded:
                    data[k + 1, col] = signal_values[i][k + 1]
                if writer is not None:
                    writer.write(data[k + 1])
                done = k + 1
                if progress is not None and done % progress_every == 0:
                    progress(done, n)
        except KeyboardInterrupt:
            failure = Failure(data[done, 0], done, None, "between steps", "interrupted", None,
                              "KeyboardInterrupt (Ctrl-C)")
        finally:
            if writer is not None:
                writer.close()
        if progress is not None:
            progress(done, n)
        rows = data[:done + 1] if done > 0 else data[:0]
        return RunResult(exp.name, exp.algorithm, failure is None, done, float(data[done, 0]), ["time", *self.columns],
                         Path(output) if output else None, failure, None, rows)


def run(experiment, output: Path | str | None = None, log_level: str = "warning",
        fmu_dir: Path | str | None = None) -> Results:
    """Set up `experiment` in libcosim, run it, return its rows as :class:`drc_cosim.results.Results`.

    A run that stops early raises CosimError (use :class:`LibcosimRun` for the partial rows).
    """
    result = LibcosimRun(experiment, log_level, fmu_dir).run(output)
    if not result.completed:
        raise CosimError(f"{result.name} {result.failure}")
    return Results(result.columns, result.data, result.output)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drc_cosim.libcosim_run", description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help="scenario .toml (a path, or a bundled scenario's name)")
    parser.add_argument("--out", default=None, help="results CSV")
    parser.add_argument("--fmu-dir", default=None, help="take the FMUs (by file name) from this folder")
    args = parser.parse_args(argv)
    try:
        res = LibcosimRun(args.scenario, fmu_dir=args.fmu_dir).run(args.out)
    except (CosimError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{res.steps} steps to t = {res.t_end:g} s" + (f", written to {args.out}" if args.out else ""),
          file=sys.stderr)
    if not res.completed:
        print(f"error: {res.name} {res.failure}", file=sys.stderr)
        return 130 if res.failure.interrupted else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
