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
# finalization. pythonfmu 0.7 tears down FMU instances that are still alive at exit (the
# drivers do not free every instance) after Python itself is gone, which aborts the process
# now and then ("corrupted double-linked list", exit -6) although everything ran and was printed.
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


def fmpy_cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the fmpy command line (`python -m fmpy ...`) and return the completed process."""
    return subprocess.run([sys.executable, "-m", "fmpy", *args], cwd=PROJECT, capture_output=True,
                          text=True, timeout=timeout)
