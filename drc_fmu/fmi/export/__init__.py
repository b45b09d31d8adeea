"""The project's build of pythonfmu's export library (the FMU binary), and why it is not pythonfmu's own.

pythonfmu 0.7.0 ships one prebuilt ``libpythonfmu-export.so`` that every pythonfmu FMU carries as
``binaries/linux64/<model>.so``. Measured on it (docs/third-party.md, "Why the FMUs ship their own
pythonfmu export library"; ``benchmarks/abort_counts.py`` counts it):

1. **Abort at exit.** The library keeps its interpreter owner in a static ``std::shared_ptr`` and
   resets it from an ``__attribute__((destructor))`` function. At ``exit()`` the C++ runtime destroys
   the static first (``__cxa_atexit``), then the ELF fini function writes ``nullptr`` into the
   destroyed ``shared_ptr``: valgrind shows the read of the freed control block in
   ``finalizePythonInterpreter`` after ``__run_exit_handlers`` freed it. Whether the process then
   aborts ("corrupted double-linked list", "free(): corrupted unsorted chunks") depends on what the
   allocator left in that block: now and then in FMPy and libcosim, in every C host run with two
   instantiations. The library is never unloaded before exit (STB_GNU_UNIQUE symbols from
   libstdc++'s <regex> make glibc keep it loaded; FMPy's dlclose does nothing), so every process
   that loaded an FMU takes that path.
2. **Segfault in fmi2Instantiate on reload.** Each fmi2Instantiate re-executes the FMU script's
   source inside the module namespace cached in ``sys.modules`` (the first unzip folder's); when
   that second execution raises (the DRC FMU's design module reads a data file from the first,
   deleted, folder: FMPy's ``simulate_fmu("X.fmu")`` unzips to a new temporary folder and deletes it
   on every call), the exception is ignored, the next C-API call returns NULL and the code calls
   ``Py_DECREF(NULL)``. The same code released a borrowed reference (the module's ``__dict__``)
   on every instantiation, and the error path released the instance that fmi2FreeInstance
   released again.
3. **No C host can load it.** It calls libpython but does not name it (no ``DT_NEEDED``), so
   ``dlopen`` from a program without Python fails: "undefined symbol: _Py_NoneStruct".
4. **Errors are silent.** Messages reach the importer's logger only with ``loggingOn``, and any
   Python exception is fmi2Fatal; FMI 2.0 wants fmi2Error for a bad value given to fmi2Set*.

The sources under ``src/`` are pythonfmu 0.7.0's (MIT, ``LICENSE``), patched; each patched file says
what changed in its header. :func:`build_export_library` compiles them with the system C++
compiler against the headers of the running Python, linked so that:

``-Wl,-z,nodelete``
    the library is never unloaded, by design rather than by accident of libstdc++'s unique symbols:
    in a host without Python the library starts the interpreter, which holds the library's code on
    its stack (and cannot be finalized and started again once numpy was imported);
``-Wl,--auxiliary=<libpython soname>`` and ``RUNPATH`` = the build interpreter's ``LIBDIR``
    the binary names its libpython as an *auxiliary* dependency: a host without Python gets it
    loaded (and ``ensurePython`` promotes it to the global scope so that extension modules find
    its symbols), while in a Python host the process's own libpython is used and a missing
    ``libpython3.X.so`` (a statically linked python, another minor version) is not an error, as
    it would be with ``DT_NEEDED``. The ``Py_LIMITED_API`` (stable ABI, 3.10) build works in any
    CPython >= 3.10 host, as pythonfmu's own binary does.

Only the Linux binary is rebuilt; ``binaries/win64`` keeps pythonfmu's DLL (and its behaviour).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sysconfig
import zipfile
from pathlib import Path

SOURCES = Path(__file__).resolve().parent / "src"
CXX_FILES = ("pythonfmu/fmi2.cpp", "pythonfmu/PySlaveInstance.cpp")
LIMITED_API = "0x030A0000"   # stable ABI of CPython 3.10: the FMU runs in any CPython >= 3.10 host


class ExportBuildError(RuntimeError):
    """The export library could not be compiled (no C++17 compiler, no Python headers, ...)."""


def libpython_soname() -> str | None:
    """The soname of the running interpreter's shared libpython (``libpython3.11.so.1.0``), or None."""
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    return name if name and ".so" in name else None


def link_flags() -> list[str]:
    flags = ["-Wl,-z,nodelete", "-ldl"]
    soname = libpython_soname()
    if soname:
        flags.append(f"-Wl,--auxiliary={soname}")
        libdir = sysconfig.get_config_var("LIBDIR")
        if libdir and (Path(libdir) / soname).exists():
            flags += [f"-Wl,-rpath,{libdir}", "-Wl,--enable-new-dtags"]
    return flags


def compile_command(output: Path, cxx: str | None = None) -> list[str]:
    """The compiler command that builds the export library into `output`."""
    cxx = cxx or os.environ.get("CXX") or "g++"
    include = sysconfig.get_paths()["include"]
    return [cxx, "-std=c++17", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall",
            f"-DPy_LIMITED_API={LIMITED_API}", f"-I{include}", f"-I{SOURCES}",
            *[str(SOURCES / f) for f in CXX_FILES], "-o", str(output), *link_flags()]


def build_export_library(cache: Path) -> Path:
    """Compile the export library into `cache` (once per source and flag set) and return its path."""
    command = compile_command(Path("OUT"))
    digest = hashlib.sha256(" ".join(command).encode())
    for path in sorted(SOURCES.rglob("*")):
        if path.is_file():
            digest.update(path.read_bytes())
    target = Path(cache) / f"libpythonfmu-export-{digest.hexdigest()[:16]}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_suffix(f".{os.getpid()}.tmp")
    command = compile_command(partial)
    if shutil.which(command[0]) is None:
        raise ExportBuildError(f"building the FMU binary needs a C++17 compiler: {command[0]!r} not found "
                               "(install g++, or set CXX)")
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ExportBuildError(f"compiling the pythonfmu export library failed:\n{' '.join(command)}\n"
                               f"{proc.stderr[-4000:]}")
    partial.replace(target)
    return target


def replace_linux_binary(fmu: Path, library: Path) -> None:
    """Swap ``binaries/linux64/<model>.so`` of the FMU archive `fmu` for `library`, in place."""
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as z:
        entries = [(info, z.read(info)) for info in z.infolist()]
    binaries = [info.filename for info, _ in entries if info.filename.startswith("binaries/linux64/")
                and info.filename.endswith(".so")]
    if len(binaries) != 1:
        raise ExportBuildError(f"{fmu}: expected one binaries/linux64/*.so, found {binaries}")
    partial = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
        for info, data in entries:
            if info.filename == binaries[0]:
                info = zipfile.ZipInfo(info.filename, info.date_time)
                info.external_attr = 0o755 << 16
                info.compress_type = zipfile.ZIP_DEFLATED
                data = library.read_bytes()
            z.writestr(info, data)
    partial.replace(fmu)
