"""Helpers shared by the tests: FMUs run in subprocesses, since every pythonfmu FMU
loaded into one process shares that process's interpreter and sys.modules."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

PROJECT = Path(__file__).resolve().parents[1]


def run_python(code: str, timeout: float = 600, check: bool = True) -> subprocess.CompletedProcess:
    """Run `code` in a fresh interpreter from the project folder; return the completed process."""
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=PROJECT, capture_output=True,
                          text=True, timeout=timeout)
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
