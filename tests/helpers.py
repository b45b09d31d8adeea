"""Helpers shared by the tests: FMUs run in subprocesses, since every pythonfmu FMU
loaded into one process shares that process's interpreter and sys.modules."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

PROJECT = Path(__file__).resolve().parents[1]


# Appended to every driver: once the code has run to its end, leave without interpreter
# finalization. The project's FMUs no longer need this (their binary is the project's build of
# pythonfmu's export library, drc_fmu.fmi.export: no abort at exit, benchmarks/abort_counts.py), but
# the test FMUs under tests/fmus and the probes of test_libcosim/test_ssp are built with
# pythonfmu's FmuBuilder directly and carry its prebuilt binary, which aborts a process at exit now
# and then ("corrupted double-linked list", exit -6; a use-after-free of a static in that binary).
_CLEAN_EXIT = "\nimport os as _os, sys as _sys\n_sys.stdout.flush(); _sys.stderr.flush(); _os._exit(0)\n"


def run_python(code: str, timeout: float = 600, check: bool = True) -> subprocess.CompletedProcess:
    """Run `code` in a fresh interpreter from the project folder; return the completed process."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code) + _CLEAN_EXIT], cwd=PROJECT,
                          capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"subprocess failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def run_json(code: str, timeout: float = 600):
    """Run `code`, which must print one JSON document as its last stdout line; return it parsed."""
    proc = run_python(code, timeout=timeout)
    return json.loads(proc.stdout.strip().splitlines()[-1])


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


# The opening of a driver that loads one FMU (format with fmu=<path>): binds the session of
# `tests/drivers/fmu_session.py` (md, vr, types, LOG, new, put, init, call, get, run; see there) and
# an empty `out`. The body that follows is the test's own scenario.
FMU_PRELUDE = (
    "import json, math, sys\n"
    f"sys.path.insert(0, {str(DRIVERS)!r})\n"
    "from fmu_session import open_fmu\n"
    "_session = open_fmu(r\"{fmu}\")\n"
    "md, vr, types, LOG = _session.md, _session.vr, _session.types, _session.LOG\n"
    "new, put, init, call, get, run = (_session.new, _session.put, _session.init, _session.call, _session.get,\n"
    "                                  _session.run)\n"
    "out = {{}}\n"
)
