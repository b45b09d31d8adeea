"""The public Python API of ``drc_cosim`` (re-exported by the package; see its docstring).

:func:`run` runs a scenario (a file, a bundled name or a table) with overrides and returns
a :class:`Run`: every recorded signal by name as a numpy array, with time, plus where the
run stopped if it did. The CLI's ``run`` command is this function with a terminal around it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import numpy as np

from .component import print_log
from .errors import CosimError
from .experiment import Experiment, Failure, RunResult
from .results import Results

__all__ = ["Run", "run", "Failure"]


class Run(Results):
    """The results of one co-simulation run, in memory.

    ``run["plant.q"]`` is a signal as a numpy array (one value per communication point),
    ``run.time`` the time [s]; ``run.signals`` maps every recorded name to its array.

    Attributes
    ----------
    name, master : str
        The scenario's name and the master that ran it ("fmpy" or "libcosim").
    completed : bool
        False when an FMU stopped the run (``failure`` says where and why) or Ctrl-C did.
    failure : Failure or None
    scenario : dict
        The fully resolved experiment (presets expanded, absolute FMU paths), JSON-able.
    csv, status : Path or None
        The streamed CSV and status JSON when the run had an output folder.
    timing : dict or None
        Wall time per phase when asked for (FMPy master).
    """

    def __init__(self, result: RunResult, exp: Experiment, master: str, status: Path | None):
        from .scenario import describe

        super().__init__(result.columns, result.data, result.output)
        self.name, self.master = result.name, master
        self.completed, self.failure = result.completed, result.failure
        self.steps, self.t_end, self.timing = result.steps, result.t_end, result.timing
        self.experiment = exp
        self.scenario = describe(exp)
        self.csv, self.status = result.output, status
        self._units: dict[str, str] | None = None

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """Every recorded signal by name (without "time")."""
        return {c: self[c] for c in self.columns[1:]}

    @property
    def units(self) -> dict[str, str]:
        """The FMU unit of every recorded signal ("" when the FMU declares none)."""
        if self._units is None:
            from .component import model_description

            units = {}
            for spec in self.experiment.components:
                md = model_description(spec.fmu)
                units.update({f"{spec.name}.{v.name}": (v.unit or v.declaredType and v.declaredType.unit or "")
                              if v.type == "Real" else "" for v in md.modelVariables})
            self._units = {c: units.get(c, "") for c in self.columns[1:]}
        return self._units

    def raise_for_failure(self) -> Run:
        """Raise :class:`drc_cosim.errors.CosimError` with the failure text if the run stopped early; else return self."""
        if not self.completed:
            raise CosimError(f"{self.name} ({self.master}) {self.failure}")
        return self

    def __repr__(self) -> str:
        state = "completed" if self.completed else f"stopped: {self.failure}"
        return f"<Run {self.name!r} {self.master}: {len(self)} rows to t = {self.t_end:g} s, {state}>"


def _log_sink(log: str):
    from .runner import quiet_log

    sinks = {"all": print_log, "warnings": quiet_log, "none": None}
    if log not in sinks:
        raise CosimError(f"log = {log!r}: must be one of {', '.join(sinks)}")
    return sinks[log]


def run(scenario, overrides: Mapping | None = None, *, assignments: Iterable[str] = (),
        output: Path | str | None = None, fmu_dir: Path | str | None = None, master: str = "fmpy",
        progress: bool | Callable[[int, int], None] = False, log: str = "warnings", timing: bool = False,
        debug_logging: bool = False, isolate: bool = False) -> Run:
    """Run one scenario and return its results in memory.

    Parameters
    ----------
    scenario : path, str, mapping or Experiment
        A scenario file, a bundled scenario's name (``"paper_b"``), or a table with the
        keys of a scenario file (``{"step": 1e-3, "stop_time": 2.0, "components": {...},
        "connections": {...}}``; relative paths from the working folder).
    overrides : mapping, optional
        Deep-merged over the scenario, e.g. ``{"stop_time": 2.0, "components": {"plant":
        {"start": {"payload_mass": 0.1}}}}``; keys are checked as a file's are.
    assignments : iterable of str
        Overrides as on the command line, ``"components.plant.start.payload_mass=0.1"``.
    output : path, optional
        Folder to stream ``<name>.csv`` and ``<name>.status.json`` into as the run goes
        (what ``drc-cosim run -o`` writes); default: memory only.
    fmu_dir : path, optional
        Take every component's FMU (by file name) from this folder.
    master : {"fmpy", "libcosim"}
        The project's FMPy master (both exchange orders, per-phase timing) or libcosim
        (Jacobi only).
    progress : bool or callable
        True: a progress line on standard error (:mod:`drc_cosim.progress`); or ``f(k, n)``.
    log : {"warnings", "all", "none"}
        Which FMU log messages reach standard error (FMPy master).
    timing, debug_logging : bool
        Per-phase wall time into ``Run.timing``; all FMU log categories on.
    isolate : bool
        Run in a fresh child process and bring the results back: an FMU that crashes its
        process (a segmentation fault, an abort) then fails this run, not the caller, and
        FMUs whose native code cannot be loaded twice in one process can still be run again
        (pythonfmu 0.7's stock export library could not be re-instantiated from a fresh
        unzip folder; the project's FMUs carry a fixed build, docs/third-party.md). Costs the
        child's start-up, about a second. No progress display in the child.

    Returns
    -------
    Run
        Also when the run stopped early (``completed`` False, ``failure`` set); call
        :meth:`Run.raise_for_failure` to turn that into an exception.

    Raises
    ------
    CosimError
        Bad input, before anything runs: an unknown file, key, component or variable
        (with suggestions), a value of the wrong type, a step that does not divide the span.
    """
    from .runner import run_experiment, write_run_status
    from .scenario import as_experiment, experiment_from_table, load_table

    if isinstance(scenario, Experiment):
        exp = as_experiment(scenario, fmu_dir, output, overrides)
        if output is not None:
            exp.output = Path(output) / f"{exp.name}.csv"
    else:
        exp = experiment_from_table(load_table(scenario, overrides, assignments), output, fmu_dir)
    if isolate:
        result = _run_isolated(exp, master, log)
        return Run(result, exp, master, write_run_status(exp, result, master))
    display = None
    if progress is True:
        from .progress import Progress

        display = Progress([exp.name])
        callback = display.callback(exp.name)
    else:
        callback = progress or None
    try:
        result = run_experiment(exp, master, _log_sink(log), callback, timing, debug_logging)
    except BaseException:
        if display is not None:
            display.close()
        raise
    if display is not None:
        if not result.completed:
            display.fail(exp.name)
        display.close()
    status = write_run_status(exp, result, master)
    return Run(result, exp, master, status)


def _child_main(job: str, answer: str) -> None:
    """The isolated run's child process: unpickle (exp, master, log), run, pickle the RunResult."""
    import os
    import pickle
    import sys

    from .runner import run_experiment

    with open(job, "rb") as f:
        exp, master, log = pickle.load(f)
    result = run_experiment(exp, master, _log_sink(log))
    with open(answer, "wb") as f:
        pickle.dump(result, f)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # the results are out: no interpreter finalization for native FMU code to trip over


def _run_isolated(exp: Experiment, master: str, log: str) -> RunResult:
    """Run `exp` in a fresh Python process; a crash of that process becomes the run's failure."""
    import pickle
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory(prefix="cosim_run_") as tmp:
        job, answer = Path(tmp) / "job.pickle", Path(tmp) / "result.pickle"
        job.write_bytes(pickle.dumps((exp, master, log)))
        code = f"from drc_cosim.api import _child_main; _child_main({str(job)!r}, {str(answer)!r})"
        proc = subprocess.run([sys.executable, "-c", code])
        if proc.returncode == 0 and answer.is_file():
            return pickle.loads(answer.read_bytes())
    how = f"signal {-proc.returncode}" if proc.returncode < 0 else f"exit status {proc.returncode}"
    failure = Failure(exp.start_time, 0, None, "(child process)", "crashed", None,
                      f"the process running the FMUs died ({how})")
    rows, columns = np.empty((0, 1)), ["time"]
    if exp.output is not None and Path(exp.output).is_file():  # what was streamed before the crash
        from .results import read_csv

        done = read_csv(exp.output)
        rows, columns = done.data, done.columns
        if len(done):
            failure.time, failure.step = float(done.time[-1]), len(done) - 1
    return RunResult(exp.name, exp.algorithm, False, failure.step, failure.time, columns, exp.output, failure, None, rows)
