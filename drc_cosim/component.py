"""One FMU instance in a co-simulation: loading, name resolution, start values, logging.

Everything here is generic FMI 2.0 co-simulation through FMPy's ``FMU2Slave``; nothing
knows what the FMU models. Names are resolved to value references once, so the
master's step loop only moves lists of floats.
"""

from __future__ import annotations

import atexit
import shutil
import sys
from collections.abc import Callable, Mapping
from ctypes import byref
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference, free)

from .errors import CosimError, UnknownNameError, suggest
from .naming import expand_start

STATUS_LABELS = ("ok", "warning", "discard", "error", "fatal", "pending")

LogSink = Callable[[str, str, str, str], None]
"""``sink(component, status_label, category, message)`` receives every FMU log message."""

SETTABLE_CAUSALITIES = ("parameter", "input")


def print_log(component: str, status: str, category: str, message: str) -> None:
    """Default log sink: one line per FMU message on stderr."""
    print(f"[{component}] {status.upper()} {category}: {message}", file=sys.stderr)


def check_fmu_path(path: Path) -> Path:
    """`path` if it is an existing file, else UnknownNameError naming the folders searched and the FMUs there."""
    from .scenario import FMU_DIR_ENV, fmu_search_dir

    path = Path(path)
    if path.is_file():
        return path
    folder, search = path.parent, fmu_search_dir()
    found = sorted(p.name for p in folder.glob("*.fmu")) if folder.is_dir() else []
    where = f"in {folder}" if folder.is_dir() else f"(folder {folder} does not exist either)"
    also = "" if search.resolve() == folder.resolve() else (
        f" Not in the FMU folder {search} either (${FMU_DIR_ENV}, else ./fmus).")
    raise UnknownNameError(f"FMU file {path} not found." + also + suggest(path.name, found, f"FMUs {where}")
                           + (" Build the project's FMUs with `drc-cosim build`." if path.suffix == ".fmu" else ""))


_LOG_ROUTES: dict[bytes, "Component"] = {}

# One unzip folder per FMU file for the life of the process, because (1) it saves ~43 ms of
# unzip + delete per instantiation (FlexibleFourBar.fmu, measured), and (2) FMUs built with
# pythonfmu's own binary segfault in fmi2Instantiate when loaded again from a new folder once
# their script cannot run a second time there (pythonfmu imports an FMU's Python code once per
# process, from the first folder it was given).
_UNZIPPED: dict[tuple[str, int], str] = {}


def unzipped(path: Path) -> str:
    """The folder `path` is unzipped into, the same one for every instance in this process."""
    key = (str(Path(path).resolve()), Path(path).stat().st_mtime_ns)
    if key not in _UNZIPPED:
        _UNZIPPED[key] = extract(str(path))
    return _UNZIPPED[key]


@atexit.register
def remove_unzipped() -> None:
    """Delete the unzip folders; only when no FMU will be instantiated any more (at exit)."""
    for folder in _UNZIPPED.values():
        shutil.rmtree(folder, ignore_errors=True)
    _UNZIPPED.clear()
# Parsed (and schema-validated) model descriptions, and loaded FMU libraries, for the life of the
# process, so that the second run of a scenario in a process (several tests, a sweep) pays neither
# again: read_model_description with validation is ~45 ms per FMU and FMU2Slave's library load and
# function table (inspect-based) ~45 ms per instance (measured on the paper's FMUs).
_DESCRIPTIONS: dict[tuple[str, int, int], object] = {}
_LIBRARIES: dict[tuple[str, str], list[FMU2Slave]] = {}


def model_description(path: Path | str):
    """FMPy's parsed modelDescription of the FMU at `path` (validated), cached per file version."""
    path = Path(path).resolve()
    stat = path.stat()
    key = (str(path), stat.st_mtime_ns, stat.st_size)
    if key not in _DESCRIPTIONS:
        _DESCRIPTIONS[key] = read_model_description(str(path))
    return _DESCRIPTIONS[key]


def _loaded(unzip_dir: str, md) -> FMU2Slave:
    """An FMU2Slave on the FMU's library, loaded once per unzip folder and reused by later instances."""
    free = _LIBRARIES.setdefault((unzip_dir, md.coSimulation.modelIdentifier), [])
    if free:
        return free.pop()
    return FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir, modelIdentifier=md.coSimulation.modelIdentifier)


def _release(unzip_dir: str, md, fmu: FMU2Slave) -> None:
    _LIBRARIES.setdefault((unzip_dir, md.coSimulation.modelIdentifier), []).append(fmu)


_CALLBACKS: list = []


def _dispatch_log(_component, instance: bytes, status: int, category: bytes, message: bytes) -> None:
    comp = _LOG_ROUTES.get(instance or b"")
    if comp is not None:
        comp._on_log(status, category, message)
    else:
        print_log((instance or b"?").decode("utf-8", "replace"), STATUS_LABELS[status] if 0 <= status < 6
                  else str(status), (category or b"").decode("utf-8", "replace"),
                  (message or b"").decode("utf-8", "replace"))


def _shared_callbacks() -> fmi2CallbackFunctions:
    """One callbacks struct for the process, routing messages by instance name.

    FMPy's logger proxy (which formats the variadic message in C) keeps a single Python
    logger per process, so per-instance callback structs would all end up calling the
    last one registered; routing by instance name keeps each message with its component.
    """
    if not _CALLBACKS:
        from fmpy.logging import addLoggerProxy

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(_dispatch_log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(callbacks))
        _CALLBACKS.append(callbacks)  # ctypes callbacks must outlive every instance
    return _CALLBACKS[0]


class Component:
    """An FMU loaded under an instance name; instantiate with :meth:`instantiate`.

    Parameters
    ----------
    name : str
        Instance name used in connections ("name.variable") and log lines.
    fmu_path : path
        The ``.fmu`` file (FMI 2.0 with co-simulation).
    log_sink : callable, optional
        Receives ``(component, status, category, message)`` for each FMU log message.
    """

    def __init__(self, name: str, fmu_path: Path | str, log_sink: LogSink | None = print_log):
        self.name = name
        self.path = check_fmu_path(Path(fmu_path))
        self.md = model_description(self.path)
        if self.md.fmiVersion != "2.0" or self.md.coSimulation is None:
            raise CosimError(f"component {name!r}: {self.path} is not an FMI 2.0 co-simulation FMU "
                             f"(fmiVersion {self.md.fmiVersion}, co-simulation "
                             f"{'yes' if self.md.coSimulation else 'no'})")
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.log_sink = log_sink
        self.last_log: str | None = None
        self.fmu: FMU2Slave | None = None
        self._unzip_dir: str | None = None

    # -- names -------------------------------------------------------------------------------

    def variable(self, name: str):
        """The ScalarVariable called `name`, or UnknownNameError listing this FMU's variables."""
        try:
            return self.variables[name]
        except KeyError:
            raise UnknownNameError(f"component {self.name!r} ({self.path.name}) has no variable {name!r}."
                                   + suggest(name, self.variables, "variables")) from None

    def names(self, causalities=("input", "output")) -> list[str]:
        """Variable names of the given causalities, in modelDescription order."""
        return [v.name for v in self.md.modelVariables if v.causality in causalities]

    def scalar_start(self, start: Mapping[str, object]) -> dict[str, object]:
        """`start` with vectors expanded to scalars (see :mod:`drc_cosim.naming`), each value type-checked."""
        scalars = expand_start(start, self.variables, self.name)
        return {name: self._coerce(self.variable(name), value) for name, value in scalars.items()}

    # -- life cycle --------------------------------------------------------------------------

    def _on_log(self, status: int, category: bytes, message: bytes) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        label = STATUS_LABELS[status] if 0 <= status < len(STATUS_LABELS) else str(status)
        self.last_log = f"{label}: {text}"
        if self.log_sink is not None:
            self.log_sink(self.name, label, (category or b"").decode("utf-8", "replace"), text)

    def instantiate(self, debug_logging: bool = False) -> FMU2Slave:
        """Unzip, load and instantiate the FMU with a logger forwarding its messages.

        With `debug_logging` all log categories are enabled (also "ok" messages);
        otherwise the FMU reports warnings and errors only.
        """
        self._unzip_dir = unzipped(self.path)
        callbacks = _shared_callbacks()
        _LOG_ROUTES[self.name.encode("utf-8")] = self
        self.fmu = _loaded(self._unzip_dir, self.md)
        self.fmu.instanceName = self.name
        try:
            self.fmu.instantiate(callbacks=callbacks, loggingOn=True)
        except Exception:
            _release(self._unzip_dir, self.md, self.fmu)
            self.fmu = None
            raise
        if debug_logging:
            categories = [c.name for c in self.md.logCategories or []]
            self.fmu.setDebugLogging(True, categories)
        return self.fmu

    def real_getter(self, vrs: list[int]) -> Callable[[], list[float]]:
        """A function returning the current values of Real `vrs`.

        The value-reference and value arrays are built once and passed to FMPy's
        ``fmi2GetReal`` (the FMI function itself, public on ``FMU2Slave``), which raises
        ``FMICallException`` on a status above warning; ``FMU2Slave.getReal`` would build
        both arrays on every call, a third of the exchange time in the paper runs.
        """
        n = len(vrs)
        if n == 0:
            return lambda: []
        fmu = self.fmu
        call, component = fmu.fmi2GetReal, fmu.component
        vr, buf = (fmi2ValueReference * n)(*vrs), (fmi2Real * n)()

        def get():
            call(component, vr, n, buf)
            return buf[:]
        return get

    def real_setter(self, vrs: list[int]) -> Callable[[list[float]], None]:
        """A function setting Real `vrs` to a list of values (arrays built once); see `real_getter`."""
        n = len(vrs)
        fmu = self.fmu
        call, component = fmu.fmi2SetReal, fmu.component
        vr, buf = (fmi2ValueReference * n)(*vrs), (fmi2Real * n)()

        def set_(values):
            buf[:] = values
            call(component, vr, n, buf)
        return set_

    def apply_start_values(self, values: Mapping[str, object]) -> None:
        """Set start values (call in initialization mode, or before it) with type checks."""
        typed: dict[str, tuple[list[int], list]] = {}
        for scalar, value in self.scalar_start(values).items():
            var = self.variables[scalar]
            vrs, vals = typed.setdefault(var.type, ([], []))
            vrs.append(var.valueReference)
            vals.append(value)
        setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Enumeration": self.fmu.setInteger,
                   "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}
        for kind, (vrs, vals) in typed.items():
            setters[kind](vrs, vals)

    def _coerce(self, var, value):
        """`value` converted for setting `var` as a start value; CosimError if it cannot be."""
        if var.causality not in SETTABLE_CAUSALITIES:
            raise CosimError(f"component {self.name!r}: {var.name} is a(n) {var.causality}, only "
                             f"parameters and inputs take start values")
        kind = var.type
        ok = {"Real": isinstance(value, (int, float)) and not isinstance(value, bool),
              "Integer": isinstance(value, int) and not isinstance(value, bool),
              "Enumeration": isinstance(value, int) and not isinstance(value, bool),
              "Boolean": isinstance(value, bool),
              "String": isinstance(value, str)}[kind]
        if not ok:
            raise CosimError(f"component {self.name!r}: {var.name} is {kind}, got {value!r} "
                             f"({type(value).__name__})")
        return float(value) if kind == "Real" else value

    def free(self, terminate: bool = True) -> None:
        """Terminate (unless the FMU is in a state that forbids it) and free the instance."""
        if self.fmu is not None:
            try:
                if terminate:
                    self.fmu.terminate()
            except Exception:  # noqa: BLE001 - freeing must go on whatever terminate says
                pass
            try:
                self.fmu.fmi2FreeInstance(self.fmu.component)
            except Exception:  # noqa: BLE001
                pass
            self.fmu.component = None
            _release(self._unzip_dir, self.md, self.fmu)  # the library stays loaded for the next instance
            self.fmu = None
        if _LOG_ROUTES.get(self.name.encode("utf-8")) is self:
            del _LOG_ROUTES[self.name.encode("utf-8")]
        self._unzip_dir = None  # the folder stays until exit: see `unzipped`
