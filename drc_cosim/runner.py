"""Run one scenario with either master and write its results: the layer the CLI, the paper
job, the public API and the pytest plugin all call.

A run writes, into its output folder, ``<output>.csv`` (streamed row by row, see
:mod:`drc_cosim.results`) and ``<output>.status.json``: completed or where it stopped
(:class:`drc_cosim.experiment.Failure`), the master, the time grid, the components' FMU files
and the wiring. A run without an output folder only keeps its rows in memory.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from .component import LogSink, print_log
from .errors import CosimError
from .experiment import Experiment, RunResult
from .results import write_status

MASTERS = ("fmpy", "libcosim")
"""The two masters: the project's FMPy master (:mod:`drc_cosim.master`) and libcosim (:mod:`drc_cosim.libcosim_run`)."""


def quiet_log(component: str, status: str, category: str, message: str) -> None:
    """FMU log sink that passes warnings and errors only."""
    if status != "ok":
        print_log(component, status, category, message)


def run_experiment(exp: Experiment, master: str = "fmpy", log_sink: LogSink | None = print_log,
                   progress: Callable[[int, int], None] | None = None, timing: bool = False,
                   debug_logging: bool = False) -> RunResult:
    """Run `exp` with `master` ("fmpy" or "libcosim"); the CSV (if ``exp.output``) streams as it goes.

    Name and wiring errors raise :class:`drc_cosim.errors.CosimError` before anything runs; a run
    stopped by an FMU or by Ctrl-C returns with ``completed = False`` and its ``failure``.
    libcosim runs Jacobi exchange only and has no per-phase timing or FMU log routing.
    """
    if master == "fmpy":
        from .master import Master

        return Master(exp, log_sink).run(progress=progress, timing=timing, debug_logging=debug_logging)
    if master == "libcosim":
        from .libcosim_run import LibcosimRun

        return LibcosimRun(exp).run(progress=progress)
    raise CosimError(f"master = {master!r}: must be one of {', '.join(MASTERS)}")


def status_path(result: RunResult) -> Path | None:
    """Where the status JSON of `result` goes: next to its CSV."""
    return None if result.output is None else Path(result.output).with_suffix(".status.json")


def write_run_status(exp: Experiment, result: RunResult, master: str) -> Path | None:
    """Write the status JSON of a finished run next to its CSV; return its path (None: no CSV)."""
    path = status_path(result)
    if path is None:
        return None
    write_status(path, {
        "name": exp.name, "master": master, "algorithm": exp.algorithm, "step": exp.step,
        "start_time": exp.start_time, "stop_time": exp.stop_time,
        "completed": result.completed, "steps": result.steps, "t_end": result.t_end,
        "csv": str(result.output), "failure": None if result.failure is None else vars(result.failure),
        "failure_text": None if result.failure is None else str(result.failure), "timing": result.timing,
        "components": {c.name: str(c.fmu) for c in exp.components}, "connections": list(exp.connections)})
    return path


def run_table(table: dict, out: Path | str | None, fmu_dir=None, progress=None, timing: bool = False,
              debug_logging: bool = False, quiet: bool = False, master: str = "fmpy") -> RunResult:
    """Run one merged scenario table into folder `out` (None: in memory); write CSV and status."""
    from .scenario import experiment_from_table

    exp = experiment_from_table(table, out, fmu_dir)
    result = run_experiment(exp, master, quiet_log if quiet else print_log, progress, timing, debug_logging)
    write_run_status(exp, result, master)
    return result
