"""Helpers shared by the tests: FMUs run in subprocesses, since every pythonfmu FMU
loaded into one process shares that process's interpreter and sys.modules."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

PROJECT = Path(__file__).resolve().parents[1]

README_PAPER = "drc-cosim paper -o results/paper"
"""The README's paper job (its first command after the install), run once per test run by `paper_job`."""
README_COMPARE = "drc-cosim compare -o out/study --study tiny"
"""The README's comparison study command, run once per test run by `tiny_study`."""


def fmpy_cli_command(python, *args: str) -> list[str]:
    """`python -m fmpy ARGS`: fmpy's own command line, exactly as a user runs it (exit code and output
    are fmpy's; nothing is done at exit that a user would not do)."""
    return [str(python), "-m", "fmpy", *args]


def fmpy_cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the fmpy command line (see `fmpy_cli_command`) and return the completed process."""
    return subprocess.run(fmpy_cli_command(sys.executable, *args), cwd=PROJECT, capture_output=True,
                          text=True, timeout=timeout)


DRIVERS = PROJECT / "tests" / "drivers"
"""Driver programs the FMU tests run in fresh interpreters: real modules, also runnable as scripts."""


def run_driver(script: str, *args: str, timeout: float = 600, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``tests/drivers/<script>.py ARGS`` in a fresh interpreter from the project folder."""
    proc = subprocess.run([sys.executable, str(DRIVERS / f"{script}.py"), *args], cwd=PROJECT, capture_output=True,
                          text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"driver {script} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def driver_json(script: str, *args: str, timeout: float = 600):
    """Run a driver (`run_driver`) that prints one JSON document as its last stdout line; return it parsed."""
    return json.loads(run_driver(script, *args, timeout=timeout).stdout.strip().splitlines()[-1])


def drive_scenario(module: str, fmu, scenario: str, timeout: float = 600, **args):
    """Run scenario `scenario` of the driver module ``tests/drivers/<module>.py`` on `fmu` with
    keyword arguments `args` (JSON); return the scenario's result (see `fmu_session.scenario_main`)."""
    return driver_json(module, str(fmu), scenario, "--args", json.dumps(args), timeout=timeout)


def drive_scenario_cases(module: str, fmu, scenario: str, cases: list[dict], timeout: float = 600) -> list:
    """Like `drive_scenario`, for several cases of one scenario in one fresh interpreter (``--cases``): each
    case on a session of its own (its own unzipped copy and instances); the results in the order of `cases`."""
    return driver_json(module, str(fmu), scenario, "--cases", json.dumps(cases), timeout=timeout)
