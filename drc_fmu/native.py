"""Compile small C libraries once per user and load them with ctypes.

The project's compiled kernels (the plant step, the C control law) are plain C99
files with no Python API, loaded with `ctypes` and fed argument arrays prepared
once (FMPy's way of calling FMU binaries). This module is their one build rule:

- the library's file name carries a hash of its sources and compiler flags
  (``<stem>-<16 hex>.so``), so an edited source can never load a stale binary
  and two versions of the project can share one cache;
- `load` looks for that exact file in the folders the caller names (a wheel or
  an FMU that ships a prebuilt copy next to the module), then in the per-user
  cache (`cache_dir`), and only then compiles it there, once;
- nothing is ever written next to the sources (they may sit in a read-only
  ``site-packages``); a build goes to a private temporary name and is renamed
  into place atomically, so parallel processes (Dask workers, several FMU
  instances) that compile at the same time never load a half-written file.

Why C and not numba: a numba cache is keyed by the source path, and an FMU is
unzipped into a fresh folder per instance, so every run would JIT again (seconds)
and numba + llvmlite would become run-time requirements of the FMU. ``cc`` is
already needed to build the FMUs. The cold start is one compiler run (about
0.3-1 s for a kernel of a few hundred lines at ``-O2``), paid once per user and
source version; `compile_library` reports the time taken.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off")
"""Flags of every kernel (every external function is exported: ctypes finds it by name). ``-ffp-contract=off``: no fused multiply-add, so C rounds like numpy's
separate multiply and add and the C kernels can be checked against their Python oracles to 1e-12."""

WARNINGS = ("-Wall", "-Wextra")

CACHE_ENV = "DRC_COSIM_CACHE"
"""Environment variable naming the cache folder (default: the per-user cache, see `cache_dir`)."""

_LOADED: dict[Path, ctypes.CDLL] = {}


class NativeBuildError(RuntimeError):
    """A C library could not be compiled or loaded (no compiler, compile error, bad binary)."""


def library_suffix() -> str:
    """File suffix of a shared library on this platform (``.so``, ``.dylib``, ``.dll``)."""
    if sys.platform == "win32":
        return ".dll"
    if sys.platform == "darwin":
        return ".dylib"
    return ".so"


def cache_dir() -> Path:
    """Per-user folder for compiled kernels: ``$DRC_COSIM_CACHE``, else the platform's user cache.

    Linux ``~/.cache/drc-cosim/native`` (``$XDG_CACHE_HOME`` honoured), macOS
    ``~/Library/Caches/drc-cosim/native``, Windows ``%LOCALAPPDATA%\\drc-cosim\\native``.
    """
    override = os.environ.get(CACHE_ENV)
    if override:
        return Path(override).expanduser()
    try:
        from platformdirs import user_cache_dir
    except ImportError:  # platformdirs is optional: the same rule written out
        if sys.platform == "win32":
            base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
        elif sys.platform == "darwin":
            base = Path.home() / "Library" / "Caches"
        else:
            base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        return base / "drc-cosim" / "native"
    return Path(user_cache_dir("drc-cosim", appauthor=False)) / "native"


def compiler() -> str:
    """The system C compiler: ``$CC``, else cc, gcc or clang (raises NativeBuildError when none)."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    raise NativeBuildError("no C compiler found: set CC, or install one (Debian/Ubuntu: apt-get install gcc)")


def source_hash(sources: Sequence[Path], flags: Sequence[str] = ()) -> str:
    """16 hex digits of SHA-256 over the sources' names and bytes and the compiler flags."""
    digest = hashlib.sha256()
    for flag in (*CFLAGS, *flags):
        digest.update(flag.encode() + b"\0")
    for path in sources:
        path = Path(path)
        digest.update(path.name.encode() + b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


def library_filename(stem: str, sources: Sequence[Path], flags: Sequence[str] = ()) -> str:
    """``<stem>-<source_hash><suffix>``: the file `compile_library` writes and `load` looks for."""
    return f"{stem}-{source_hash(sources, flags)}{library_suffix()}"


def compile_library(stem: str, sources: Sequence[Path], out_dir: Path, flags: Sequence[str] = (),
                    reporter=None) -> Path:
    """Compile `sources` (C files; headers beside them) into ``out_dir/library_filename(...)``.

    Parameters
    ----------
    stem : str
        Library name without hash and suffix, e.g. ``"drc_plant"``.
    sources : sequence of Path
        The ``.c`` files and the headers they include (headers are hashed, not compiled).
    out_dir : Path
        Destination folder, created if needed.
    flags : sequence of str
        Extra compiler flags (``-D...``), part of the hash.
    reporter : callable of str, optional
        Receives one line naming the library and the compile time [s].

    Returns
    -------
    Path
        The library. Already present: returned without compiling.

    Raises
    ------
    NativeBuildError
        No compiler, or the compiler failed (its command and messages are in the text).
    """
    sources = [Path(s) for s in sources]
    out_dir = Path(out_dir)
    target = out_dir / library_filename(stem, sources, flags)
    if target.is_file():
        return target
    cc = compiler()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NativeBuildError(f"cannot create the kernel folder {out_dir}: {exc} "
                               f"(set {CACHE_ENV} to a writable folder)") from exc
    c_files = [str(s) for s in sources if s.suffix == ".c"]
    includes = sorted({f"-I{s.parent}" for s in sources})
    fd, tmp = tempfile.mkstemp(prefix=f".{stem}-", suffix=library_suffix(), dir=out_dir)
    os.close(fd)
    cmd = [cc, *CFLAGS, *WARNINGS, *flags, *includes, *c_files, "-o", tmp, "-lm"]
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise NativeBuildError(f"compiling {stem} failed (exit {proc.returncode}):\n  {' '.join(cmd)}\n"
                                   f"{proc.stderr.strip()}")
        os.replace(tmp, target)  # atomic: a parallel build of the same sources writes the same bytes
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    if reporter is not None:
        reporter(f"compiled {target.name} in {time.perf_counter() - start:.2f} s ({out_dir})")
    return target


def load(stem: str, sources: Sequence[Path], search: Sequence[Path] = (), flags: Sequence[str] = (),
         reporter=None) -> ctypes.CDLL:
    """The library of `sources`: a prebuilt copy in `search`, else the cache, else compiled into the cache.

    Parameters
    ----------
    stem, sources, flags, reporter
        As in `compile_library`.
    search : sequence of Path
        Folders that may hold a prebuilt ``library_filename(stem, sources, flags)``
        (looked up first; only that exact name, so a stale build is never used).

    Returns
    -------
    ctypes.CDLL
        Loaded once per process and file.

    Raises
    ------
    NativeBuildError
        When the library can neither be found nor compiled, or does not load.
    """
    name = library_filename(stem, sources, flags)
    for folder in (*search, cache_dir()):
        path = Path(folder) / name
        if path.is_file():
            break
    else:
        path = compile_library(stem, sources, cache_dir(), flags, reporter)
    path = path.resolve()
    found = _LOADED.get(path)
    if found is None:
        try:
            found = _LOADED[path] = ctypes.CDLL(str(path))
        except OSError as exc:
            raise NativeBuildError(f"cannot load {path}: {exc}") from exc
    return found
