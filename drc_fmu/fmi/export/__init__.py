"""The FMU binary of the project's pythonfmu FMUs (``bridge*.c``), and why it is not pythonfmu's own.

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

The binary is the project's own: ``bridge.c`` and the files ``bridge.h`` lists (C99, CPython's C
API), written for this project and
built from nothing else than CPython's headers and the FMI 2.0 headers that FMPy installs
(``fmpy/c-code``, found through ``import fmpy`` at build time; no copy in the repository). It
implements every function of ``fmi2Functions.h`` (co-simulation) on pythonfmu's Python contract
(``resources/slavemodule.txt``, the ``Fmi2Slave`` methods, the log queue, the FMU state methods);
its header comment states the design. Against the four defects: (1) no object with a destructor
and an interpreter that is never finalized; (2) the script imported fresh for every new resources
folder, under a module name of that folder, never executed again in an old module's namespace;
(3) the link flags below; (4) every Python exception caught, an ``fmi2_status`` attribute honoured
(others fmi2Error), Warning and worse always logged. :func:`build_export_library` compiles it with the system C
compiler (``cc -std=c99``, or ``$CC``), against the headers of the running Python, linked so that:

``-Wl,-z,nodelete``
    the library is never unloaded: in a host without Python the library starts the interpreter,
    which then holds pointers to the library's code and cannot be finalized and started again
    once numpy was imported;
``-Wl,--auxiliary=<libpython soname>`` and ``RUNPATH`` = the build interpreter's ``LIBDIR``
    the binary names its libpython as an *auxiliary* dependency: a host without Python gets it
    loaded (and the bridge promotes it to the global scope, ``dlopen(soname, RTLD_NOLOAD |
    RTLD_GLOBAL)``, before the interpreter imports extension modules that look its symbols up),
    while in a Python host the process's own libpython is used and a missing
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

HERE = Path(__file__).resolve().parent
C_FILES = tuple(HERE / name for name in ("bridge.c", "bridge_state.c", "bridge_log.c", "bridge_model.c"))
SOURCES = (*C_FILES, HERE / "bridge.h")   # what the binary is built from in this repository (build.is_stale)
LIMITED_API = "0x030A0000"   # stable ABI of CPython 3.10: the FMU runs in any CPython >= 3.10 host


class ExportBuildError(RuntimeError):
    """The FMU binary could not be compiled (no C compiler, no Python or FMI headers, ...)."""


def libpython_soname() -> str | None:
    """The soname of the running interpreter's shared libpython (``libpython3.11.so.1.0``), or None."""
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    return name if name and ".so" in name else None


def fmi_headers() -> Path:
    """The folder of the FMI 2.0 headers (``fmi2Functions.h``) that the installed FMPy ships."""
    try:
        import fmpy
    except ImportError as exc:
        raise ExportBuildError("building the FMU binary needs the FMI 2.0 headers of FMPy: "
                               "pip install fmpy") from exc
    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise ExportBuildError(f"FMPy at {folder.parent} has no c-code/fmi2Functions.h")
    return folder


def link_flags() -> list[str]:
    flags = ["-Wl,-z,nodelete", "-ldl"]
    soname = libpython_soname()
    if soname:
        flags.append(f"-Wl,--auxiliary={soname}")
        libdir = sysconfig.get_config_var("LIBDIR")
        if libdir and (Path(libdir) / soname).exists():
            flags += [f"-Wl,-rpath,{libdir}", "-Wl,--enable-new-dtags"]
    return flags


def compile_command(output: Path, cc: str | None = None) -> list[str]:
    """The compiler command that builds the FMU binary into `output`."""
    cc = cc or os.environ.get("CC") or "cc"
    include = sysconfig.get_paths()["include"]
    soname = libpython_soname()
    defines = [f"-DPy_LIMITED_API={LIMITED_API}"] + ([f'-DBRIDGE_LIBPYTHON="{soname}"'] if soname else [])
    return [cc, "-std=c99", "-O2", "-fPIC", "-shared", "-pthread", "-fvisibility=hidden", "-Wall", "-Wextra",
            *defines, f"-I{include}", f"-I{fmi_headers()}", *map(str, C_FILES), "-o", str(output), *link_flags()]


def build_export_library(cache: Path) -> Path:
    """Compile the FMU binary into `cache` (once per source, headers and flag set) and return its path."""
    command = compile_command(Path("OUT"))
    digest = hashlib.sha256(" ".join(command).encode())
    for path in [*SOURCES, *sorted(fmi_headers().glob("fmi2*.h"))]:
        digest.update(path.read_bytes())
    target = Path(cache) / f"fmi2-python-bridge-{digest.hexdigest()[:16]}.so"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_suffix(f".{os.getpid()}.tmp")
    command = compile_command(partial)
    if shutil.which(command[0]) is None:
        raise ExportBuildError(f"building the FMU binary needs a C compiler: {command[0]!r} not found "
                               "(install gcc, or set CC)")
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ExportBuildError(f"compiling the FMU binary (bridge*.c) failed:\n{' '.join(command)}\n"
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
