"""Run a co-simulation experiment in libcosim (Open Simulation Platform), a second, independent master.

libcosim (PyPI ``libcosimpy``, a C++ library behind ctypes) loads the FMUs with FMI Library
and calls them in-process, so pythonfmu FMUs run exactly as they ship. Its fixed-step
algorithm steps every FMU from t_k to t_k+1 and only then transfers outputs to inputs:
that is Jacobi exchange, the same as the FMPy master's default (``algorithm = "jacobi"``).

What comes in is the same :class:`cosim.master.Experiment` the FMPy master runs (or a dict
with the same fields, or a scenario TOML read by :mod:`cosim.scenario`); what comes out is a
:class:`cosim.results.Results` with the same column names ("time", "comp.var"), row k at
t_k = start_time + k * step, so the two masters' results can be compared column by column.

    python -m cosim.libcosim_run scenario.toml --out run.csv

Time in libcosim is an integer number of nanoseconds: the step must be a whole number of ns.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .component import CosimError, UnknownNameError, suggest
from .results import CsvWriter, Results

NS = 1_000_000_000  # libcosim time unit per second


def _libcosim():
    """The libcosimpy classes, imported late so that `cosim` imports without libcosim installed."""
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


def as_experiment(scenario, fmu_dir: Path | str | None = None):
    """An Experiment-like object from an Experiment, a mapping of its fields, or a scenario TOML path.

    A TOML path is read by :func:`cosim.scenario.load_scenario` (with `fmu_dir`, each FMU is
    taken by file name from that folder). A mapping needs ``components`` (each a mapping with
    ``name``, ``fmu``, optional ``start``), ``connections`` (pairs "comp.out", "comp.in"),
    ``step`` and ``stop_time`` [s]; optional ``start_time`` [s], ``record``, ``algorithm``.
    """
    if isinstance(scenario, (str, Path)):
        from .scenario import load_scenario

        return load_scenario(scenario, fmu_dir=fmu_dir)
    if isinstance(scenario, Mapping):
        comps = [SimpleNamespace(name=c["name"], fmu=Path(c["fmu"]), start=dict(c.get("start", {})))
                 for c in scenario["components"]]
        return SimpleNamespace(components=comps, connections=[tuple(c) for c in scenario["connections"]],
                               step=float(scenario["step"]), stop_time=float(scenario["stop_time"]),
                               start_time=float(scenario.get("start_time", 0.0)),
                               record=scenario.get("record", "*"), algorithm=scenario.get("algorithm", "jacobi"),
                               name=scenario.get("name", "run"))
    return scenario


class LibcosimRun:
    """An experiment set up in a libcosim execution: slaves added, start values and connections applied.

    Parameters
    ----------
    experiment : Experiment, mapping or path
        See :func:`as_experiment`. Only Jacobi exchange exists in libcosim's fixed-step algorithm.
    log_level : str
        libcosim's own log threshold ("warning" keeps FMU and library chatter off stderr).
    """

    def __init__(self, experiment, log_level: str = "warning", fmu_dir: Path | str | None = None):
        self.exp = as_experiment(experiment, fmu_dir)
        if getattr(self.exp, "algorithm", "jacobi") != "jacobi":
            raise CosimError(f"libcosim's fixed-step algorithm exchanges values Jacobi-style; the experiment "
                             f"asks for {self.exp.algorithm!r}")
        self.lc = _libcosim()
        self.lc.log_output_level(getattr(self.lc.LogLevel, log_level.upper()))
        self.step_ns = to_ns(self.exp.step, "step")
        self.start_ns = to_ns(getattr(self.exp, "start_time", 0.0), "start_time")
        self.n_steps = int(round((self.exp.stop_time - getattr(self.exp, "start_time", 0.0)) / self.exp.step))
        self.execution = self.lc.Execution.from_step_size(self.step_ns)
        self.index: dict[str, int] = {}
        self.variables: dict[str, dict[str, object]] = {}
        for spec in self.exp.components:
            path = Path(spec.fmu)
            if not path.is_file():
                raise UnknownNameError(f"FMU file {path} not found for component {spec.name!r}")
            slave = self.lc.LocalSlave(fmu_path=str(path.resolve()), instance_name=spec.name)
            self.index[spec.name] = self.execution.add_local_slave(slave)
            self.variables[spec.name] = {v.name.decode(): v for v in self.execution.slave_variables(self.index[spec.name])}
        for spec in self.exp.components:
            for name, value in spec.start.items():
                self.set_initial(spec.name, name, value)
        self.source_of: dict[str, str] = {}
        for src, dst in self.exp.connections:
            self.connect(src, dst)
            self.source_of[dst] = src
        self.columns = self._record_names()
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
        comp, _, var = ref.partition(".")
        if comp not in self.index:
            raise UnknownNameError(f"no component {comp!r}." + suggest(comp, self.index, "components"))
        table = self.variables[comp]
        if var not in table:
            raise UnknownNameError(f"component {comp!r} has no variable {var!r}." + suggest(var, table, "variables"))
        return self.index[comp], table[var]

    def _record_names(self) -> list[str]:
        record = getattr(self.exp, "record", "*")
        items = [record] if isinstance(record, str) else list(record)
        io = (self.lc.Causality.INPUT.value, self.lc.Causality.OUTPUT.value)
        names: list[str] = []
        for item in items:
            comps = list(self.index) if item == "*" else [item[:-2]] if item.endswith(".*") else None
            if comps is None:
                self.variable(item)
                names.append(item)
                continue
            for comp in comps:
                vars_ = sorted(self.variables[comp].values(), key=lambda v: v.reference)
                names += [f"{comp}.{v.name.decode()}" for v in vars_ if v.causality in io]
        return list(dict.fromkeys(names))

    # -- set-up --------------------------------------------------------------------------------
    def set_initial(self, comp: str, name: str, value) -> None:
        """Start value of parameter or input `name` (a list fills ``name[1..n]``)."""
        if isinstance(value, (list, tuple)) and name not in self.variables.get(comp, {}):
            for i, item in enumerate(value, start=1):
                self.set_initial(comp, f"{name}[{i}]", item)
            return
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

    def override(self, ref: str, value: float) -> None:
        """Force a Real input or output to `value` from now on (libcosim's override manipulator)."""
        index, var = self.variable(ref)
        self.manipulator.slave_real_values(index, [var.reference], [float(value)])

    def run(self, output: Path | str | None = None, on_step=None) -> Results:
        """Step to the stop time, one communication step at a time, recording every row.

        Parameters
        ----------
        output : path, optional
            Also stream the rows to this CSV.
        on_step : callable, optional
            ``on_step(k, run)`` before step k (e.g. to :meth:`override` a value mid-run).

        Returns
        -------
        Results
            Row k holds the values at t_k. Row 0 is what libcosim observed after its
            initialization (its first ``step`` call initializes the FMUs and steps once).
        """
        read = self._reader()
        data = np.empty((self.n_steps + 1, len(self.columns) + 1))
        data[:, 0] = [(self.start_ns + k * self.step_ns) / NS for k in range(self.n_steps + 1)]
        writer = CsvWriter(output, ["time", *self.columns]) if output else None
        try:
            for k in range(self.n_steps):
                if on_step is not None:
                    on_step(k, self)
                if not self.execution.step(1):
                    status = self.execution.status()
                    raise CosimError(f"libcosim step {k} (t = {data[k, 0]:g} s) failed: {status}")
                if k == 0:
                    self._read_initial(data[0, 1:])
                read(data[k + 1, 1:])
        finally:
            if writer is not None:
                for row in data:
                    writer.write(row)
                writer.close()
        return Results(["time", *self.columns], data, Path(output) if output else None)


def run(experiment, output: Path | str | None = None, log_level: str = "warning",
        fmu_dir: Path | str | None = None) -> Results:
    """Set up `experiment` in libcosim and run it; see :class:`LibcosimRun`."""
    return LibcosimRun(experiment, log_level, fmu_dir).run(output)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.libcosim_run", description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help="scenario .toml (a path, or a file name in cosim/scenarios)")
    parser.add_argument("--out", default=None, help="results CSV")
    parser.add_argument("--fmu-dir", default=None, help="take the FMUs (by file name) from this folder")
    args = parser.parse_args(argv)
    res = run(args.scenario, args.out, fmu_dir=args.fmu_dir)
    print(f"{len(res) - 1} steps to t = {res.time[-1]:g} s" + (f", written to {args.out}" if args.out else ""),
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
