"""The Python side of the C FMU hosts: compile ``fmi2_host.c``, translate names to value references, run it.

The host itself (``fmi2_host.c``, command line in its header comment) has no Python and no XML
parser in its process, the way a C tool loads an FMU. Everything a test needs by *name* is
done here: :func:`read_model` reads the value references, types, model identifier and GUID
from ``modelDescription.xml``; :func:`run_host` turns ``{"k_crank": 2.0}`` into
``--set r:7=2.0``, an input CSV with a ``time,strain_crank,...`` header into one with value
references, and the host's output CSV back into arrays by name.

Only the standard library and numpy: a third party could copy this folder.
"""

from __future__ import annotations

import csv
import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
HOST_SOURCE = HERE / "fmi2_host.c"

#: exit codes of fmi2_host (its header comment)
EXIT_OK, EXIT_USAGE, EXIT_FMU_STATUS, EXIT_LOAD, EXIT_IO, EXIT_MISMATCH = range(6)

# --set type prefixes by modelDescription type element
_PREFIX = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b", "String": "s"}


@dataclass(frozen=True)
class Variable:
    """One ``<ScalarVariable>``: what the host needs to address it."""

    name: str
    value_reference: int
    type: str                 # Real, Integer, Enumeration, Boolean or String
    causality: str


@dataclass(frozen=True)
class Model:
    """The parts of an unzipped FMU's modelDescription a co-simulation host needs."""

    directory: Path
    model_identifier: str
    guid: str
    variables: dict[str, Variable] = field(repr=False)

    def vr(self, name: str) -> int:
        """Value reference of the variable ``name`` (KeyError names the known variables)."""
        try:
            return self.variables[name].value_reference
        except KeyError:
            raise KeyError(f"{name!r} is not a variable of {self.model_identifier}; "
                           f"known: {sorted(self.variables)}") from None


@dataclass
class HostRun:
    """Result of one ``fmi2_host`` process."""

    returncode: int
    stdout: str
    stderr: str
    outputs: dict[str, np.ndarray] | None   # "time" and every recorded name; None without output


def unzip(fmu: Path, dest: Path) -> Path:
    """Extract ``fmu`` into ``dest`` (created) and return ``dest``."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


def read_model(fmu_dir: Path) -> Model:
    """Read model identifier, GUID and variables from ``fmu_dir/modelDescription.xml``."""
    fmu_dir = Path(fmu_dir)
    root = ET.parse(fmu_dir / "modelDescription.xml").getroot()
    cosim = root.find("CoSimulation")
    if cosim is None:
        raise ValueError(f"{fmu_dir} is not a co-simulation FMU (no <CoSimulation>)")
    variables = {}
    for sv in root.iter("ScalarVariable"):
        typed = next(iter(sv))
        variables[sv.get("name")] = Variable(sv.get("name"), int(sv.get("valueReference")),
                                             typed.tag, sv.get("causality", "local"))
    return Model(fmu_dir, cosim.get("modelIdentifier"), root.get("guid"), variables)


def compile_host(tmp_path: Path, cc: str = "gcc", flags: Sequence[str] = ()) -> Path:
    """Compile ``fmi2_host.c`` into ``tmp_path/fmi2_host`` with warnings as errors.

    ``-g`` keeps valgrind's reports readable; ``flags`` adds e.g. sanitizers.
    """
    exe = Path(tmp_path) / "fmi2_host"
    subprocess.run([cc, "-std=c99", "-O2", "-g", "-Wall", "-Wextra", "-Werror", *flags,
                    str(HOST_SOURCE), "-o", str(exe), "-ldl"], check=True, capture_output=True)
    return exe


def _set_argument(var: Variable, value) -> str:
    prefix = _PREFIX[var.type]
    if prefix == "b":
        value = int(bool(value))
    elif prefix == "r":
        value = repr(float(value))       # repr round-trips; "nan"/"inf" reach the FMU as such
    return f"{prefix}:{var.value_reference}={value}"


def _write_inputs(model: Model, inputs, path: Path) -> Path:
    """Write ``inputs`` (a CSV path with names in its header, or a mapping of arrays) by VR."""
    if isinstance(inputs, (str, os.PathLike)):
        with open(inputs, newline="") as f:
            rows = list(csv.reader(f))
        header, body = rows[0], rows[1:]
    else:
        header = ["time", *[k for k in inputs if k != "time"]]
        columns = [np.asarray(inputs[k], dtype=float) for k in header]
        body = [[repr(float(v)) for v in row] for row in zip(*columns)]
    if header[0] != "time":
        raise ValueError(f"the first input column must be 'time', got {header[0]!r}")
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *[model.vr(name) for name in header[1:]]])
        w.writerows(body)
    return path


def run_host(host: Path, fmu_dir: Path, *, start_values: Mapping[str, object] | None = None,
             inputs=None, record: Sequence[str] = (), start: float = 0.0, stop: float = 1.0,
             step: float = 1e-3, cycles: int = 1, replay: float | None = None,
             fail_first: Mapping[str, object] | None = None,
             debug_logging: bool = False, wrapper: Sequence[str] = (), work_dir: Path | None = None,
             timeout: float = 600.0) -> HostRun:
    """Run ``fmi2_host`` on the unzipped FMU ``fmu_dir``, everything addressed by variable name.

    Parameters
    ----------
    host : Path
        The compiled host (:func:`compile_host`).
    fmu_dir : Path
        The unzipped FMU (:func:`unzip`).
    start_values : mapping, optional
        Start values by variable name, typed from the modelDescription.
    inputs : path or mapping, optional
        Input CSV with a ``time,<name>,...`` header (FMPy's format), or ``{"time": t, name: x}``.
    record : sequence of str
        Real variables to write to the output CSV; read back into :attr:`HostRun.outputs`.
    start, stop, step : float
        Start time, stop time and communication step [s].
    cycles : int
        Instantiate/.../free cycles in the one process (each must reproduce the first).
    replay : float, optional
        Get and serialize the state at this time [s], run on, restore and re-run; must match.
    fail_first : mapping, optional
        Start values by name (after `start_values`) of one instance before the cycles that the FMU
        must refuse by fmi2ExitInitializationMode (``--fail-first``); it is freed and the cycles run.
    debug_logging : bool
        ``loggingOn`` at instantiation.
    wrapper : sequence of str
        Command prefix, e.g. ``["valgrind", "--error-exitcode=99"]``.
    work_dir : Path, optional
        Folder for the translated input and the output CSV (default: ``fmu_dir``'s parent).
    timeout : float
        Seconds before the process is killed.

    Returns
    -------
    HostRun
    """
    model = read_model(fmu_dir)
    work = Path(work_dir) if work_dir is not None else Path(fmu_dir).parent
    args = [*wrapper, str(host), str(model.directory), model.model_identifier, model.guid,
            "--start", repr(start), "--stop", repr(stop), "--step", repr(step),
            "--cycles", str(cycles), "--quiet"]
    for name, value in (start_values or {}).items():
        args += ["--set", _set_argument(model.variables[name] if name in model.variables
                                        else _unknown(model, name), value)]
    if inputs is not None:
        args += ["--input", str(_write_inputs(model, inputs, work / "host_inputs.csv"))]
    out_csv = None
    if record:
        out_csv = work / "host_outputs.csv"
        out_csv.unlink(missing_ok=True)
        args += ["--record", ",".join(str(model.vr(n)) for n in record), "--output", str(out_csv)]
    if replay is not None:
        args += ["--replay", repr(replay)]
    for name, value in (fail_first or {}).items():
        args += ["--fail-first", _set_argument(model.variables[name] if name in model.variables
                                               else _unknown(model, name), value)]
    if debug_logging:
        args.append("--debug-logging")
    proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout)
    outputs = None
    if out_csv is not None and out_csv.exists():
        table = np.loadtxt(out_csv, delimiter=",", skiprows=1, ndmin=2)
        outputs = {"time": table[:, 0], **{n: table[:, j + 1] for j, n in enumerate(record)}}
    return HostRun(proc.returncode, proc.stdout, proc.stderr, outputs)


def _unknown(model: Model, name: str):
    model.vr(name)      # raises the KeyError that lists the known names


PYTHON_SUPPRESSIONS = HERE / "python.supp"
"""valgrind suppressions for a host running the Python plant FMU (glibc's loader only; the file says why)."""


def memcheck(log: Path, suppressions: Path | None = None) -> list[str]:
    """The `run_host` wrapper of a memcheck run: every error and definite/indirect leak fails (exit 99)."""
    return ["valgrind", "--tool=memcheck", "--leak-check=full", "--errors-for-leak-kinds=definite,indirect",
            "--error-exitcode=99", f"--log-file={log}", *([f"--suppressions={suppressions}"] if suppressions else [])]


def memcheck_problems(text: str) -> list[str]:
    """What a memcheck log reports beyond a clean run: errors, and bytes definitely/indirectly lost."""
    problems = [] if "ERROR SUMMARY: 0 errors" in text else ["memcheck errors"]
    for kind in ("definitely", "indirectly"):
        lost = re.search(rf"{kind} lost: ([\d,]+) bytes", text)
        if lost and lost.group(1) != "0":
            problems.append(f"{kind} lost: {lost.group(1)} bytes")
    return problems


def have(tool: str) -> bool:
    """Whether an optional external tool is on PATH (for skips that name the tool)."""
    return shutil.which(tool) is not None
