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


def fmpy_cli_command(python, *args: str) -> list[str]:
    """`python -m fmpy ARGS`: fmpy's own command-line entry point (fmpy.cli.main) with these arguments,
    then the clean exit of `_CLEAN_EXIT` (a pythonfmu FMU can abort the process in teardown after the
    command has finished and written its results; that would fail the test for nothing fmpy or the FMU
    did while running)."""
    code = ("import sys\nfrom fmpy.cli import main\nsys.argv = ['fmpy', *sys.argv[1:]]\ntry:\n    main()\n"
            "except SystemExit as exc:\n    code = exc.code\nelse:\n    code = 0\n"
            "import os\nsys.stdout.flush(); sys.stderr.flush(); os._exit(code if isinstance(code, int) else 1)\n")
    return [str(python), "-c", code, *args]


def fmpy_cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the fmpy command line (see `fmpy_cli_command`) and return the completed process."""
    return subprocess.run(fmpy_cli_command(sys.executable, *args), cwd=PROJECT, capture_output=True,
                          text=True, timeout=timeout)


# Python source that loads one FMU through FMPy's FMU2Slave, for the subprocess drivers
# (format with fmu=<path>): md, vr, types, LOG ([instance, status, message]), new(name),
# put(f, {name: value}), init(f, values), call(fn) -> [status, error messages], get(f, names),
# run(f, t0, n, h, watch, inputs) -> rows of the watched outputs.
FMU_PRELUDE = """
import json, math, sys
from fmpy import read_model_description, extract, calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackLoggerTYPE, fmi2CallbackFunctions,
                       fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE)
FMU = r"{fmu}"
md = read_model_description(FMU)
vr = {{v.name: v.valueReference for v in md.modelVariables}}
types = {{v.name: v.type for v in md.modelVariables}}
unzipped = extract(FMU)
LOG = []
def _logger(env, name, status, category, message):
    LOG.append([name.decode(), int(status), message.decode()])
cb = fmi2CallbackFunctions()
cb.logger = fmi2CallbackLoggerTYPE(_logger)
cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

def new(name):
    f = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    f.instantiate(callbacks=cb, loggingOn=True)
    return f

def put(f, values):
    for k, v in values.items():
        {{"Real": f.setReal, "Boolean": f.setBoolean, "String": f.setString,
          "Integer": f.setInteger}}[types[k]]([vr[k]], [v])

def init(f, values=None):
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    put(f, values or {{}})
    f.exitInitializationMode()

def call(fn):
    n = len(LOG)
    try:
        fn(); status = 0
    except Exception as exc:
        status = getattr(exc, "status", -1)
    return [status, [m for _, s, m in LOG[n:] if s >= 2]]

def get(f, names):
    return [f.getReal([vr[n]])[0] for n in names]

def run(f, t0, n, h, watch, inputs=None):
    rows = []
    for k in range(n):
        t = t0 + k * h
        if inputs:
            put(f, inputs(t))
        f.doStep(t, h)
        rows.append(get(f, watch))
    return rows
out = {{}}
"""
