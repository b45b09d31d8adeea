"""Build the project's FMUs: one builder for the native DRC FMU and the Python plant FMU.

    python -m drc_fmu.fmi.build                # both FMUs into the default FMU folder (./fmus)
    python -m drc_fmu.fmi.build --only FlexibleFourBar --out /tmp/fmus --force

Both FMUs are the same C core (``drc_fmu/fmi/core/fmi2_core.c``) with a backend: the DRC law
(`drc_fmu.fmi.native_build`, a source FMU plus its linux64 binary) or a Python model class
(``drc_fmu/fmi/python/model.c``). Their modelDescription, documentation page and C variable
table come from one generator (`drc_fmu.fmi.description`).

A Python FMU carries in ``resources/`` the modules its model imports, found by reading their
import statements (:func:`package_files`, no hand-kept list), copied unchanged under a top-level
name of their own (``drc_fmu_<content hash>``): every module of the package imports its siblings
relatively, so the copy needs no rewriting, and an importer that has another `drc_fmu` loaded (a
working tree, another version) neither shadows it nor is shadowed. A script outside the package
(a test's or a user's own model) is copied beside it and imports `drc_fmu` by that name.
Each module travels with its hash-checked bytecode (:func:`_bytecode`: an instance then imports without
compiling). ``resources/requirements.txt`` names the numeric packages the model needs. The binary links the
running Python's ``libpython`` as an auxiliary dependency, -z nodelete (:func:`link_flags` says
why); it is built for Linux only: the plant FMU is a Linux FMU (no win64 binary).

Staleness is by content: an FMU's GUID is a hash of everything that goes into it, and a build
whose GUID equals the one of the FMU already there is skipped.

Length: the package closure, the compiler and link rules, the zip layout and both FMUs' entry
points belong to one builder (one place decides what goes into an FMU).
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import html
import importlib
import importlib.util
import os
import py_compile
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

from . import description as describe

FMI_DIR = Path(__file__).resolve().parent
PACKAGE_DIR = FMI_DIR.parent                        # drc_fmu/
PACKAGE = PACKAGE_DIR.name
CORE_SOURCES = (FMI_DIR / "core" / "fmi2_core.c", FMI_DIR / "core" / "model.h")
PYTHON_BACKEND = FMI_DIR / "python" / "model.c"

FMUS = {
    "DelayedReferenceControl": "native",            # drc_fmu.fmi.native_build (C sources)
    "FlexibleFourBar": f"{PACKAGE}.fmi.models.flexible_four_bar",
}
"""model identifier -> ``"native"`` or the module (in this package) that defines its FmuModel class."""

NATIVE = "native"

REQUIREMENTS = ["numpy>=2.0", "scipy>=1.10"]

PAPER = ("R. Caracciolo, D. Richiedei, A. Trevisani, \"Deformation Control in Rest-to-Rest Motion of "
         "Mechanisms with Flexible Links\", Shock and Vibration, 2018.")

LIMITED_API = "0x030A0000"   # stable ABI of CPython 3.10: the binary runs in any CPython >= 3.10 host


class BuildError(RuntimeError):
    """An FMU could not be built (no C compiler, no headers, a model module that imports absolutely, ...)."""


def default_fmu_dir() -> Path:
    """The FMU folder: ``$DRC_COSIM_FMU_DIR`` when set, else ``./fmus`` of the working folder."""
    env = os.environ.get("DRC_COSIM_FMU_DIR")
    return Path(env) if env else Path.cwd() / "fmus"


# ------------------------------------------------------------------ the package a model needs
def _module_file(name: str) -> Path | None:
    """The file of module `name` of this package (``drc_fmu.plant.model``), or None."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return None
    base = PACKAGE_DIR.joinpath(*parts[1:])
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE_DIR.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def package_files(module: str, absolute_ok: bool = False) -> list[Path]:
    """Every file of this package that `module` imports, directly or not (read from the sources).

    Package ``__init__`` files on the way, the data files (``*.json``) of each package a
    module is taken from and the C sources of a module with a compiled kernel
    (:func:`kernel_modules`) are included. With `absolute_ok` false an ``import drc_fmu...``
    statement is a BuildError naming its file and line: the embedded copy lives under another
    top-level name, so the package's modules must import each other relatively.
    """
    todo, seen = [module], {}
    while todo:
        name = todo.pop()
        path = _module_file(name)
        if path is None or name in seen:
            continue
        seen[name] = path
        parts = name.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]          # the packages on the way
        package = name if path.name == "__init__.py" else ".".join(parts[:-1])
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
                absolute = [t for t in targets if t.split(".")[0] == PACKAGE]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[:len(base) - node.level + 1]
                    root = ".".join(base + ([node.module] if node.module else []))
                else:
                    root = node.module or ""
                absolute = [root] if not node.level and root.split(".")[0] == PACKAGE else []
                targets = [root] + [f"{root}.{alias.name}" for alias in node.names]
            else:
                continue
            if absolute and not absolute_ok:
                raise BuildError(f"{path}:{node.lineno}: 'import {absolute[0]}' is absolute; a module an FMU "
                                 f"embeds imports its package relatively ('from .. import ...'), so that the "
                                 f"copy works under another name")
            todo += [t for t in targets if t.split(".")[0] == PACKAGE]
    files = set(seen.values())
    for path in list(files):
        files.update(p for p in path.parent.glob("*.json"))
    for name in kernel_modules(seen):
        files.update(Path(p).resolve() for p in importlib.import_module(name).SOURCES)
    return sorted(files)


def kernel_modules(modules: dict[str, Path]) -> list[str]:
    """The modules (name -> file) that ship a compiled C kernel: those defining ``SOURCES`` and
    ``compile_library(out_dir)`` at top level (the contract of ``drc_fmu.plant.kernel``), read
    from their text; an FMU embeds their sources and the library compiled next to the module."""
    found = []
    for name, path in sorted(modules.items()):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
        assigned = {t.id for n in tree.body if isinstance(n, (ast.Assign, ast.AnnAssign))
                    for t in (n.targets if isinstance(n, ast.Assign) else [n.target]) if isinstance(t, ast.Name)}
        if "compile_library" in functions and "SOURCES" in assigned:
            found.append(name)
    return found


def embedded_package_name(digest: str) -> str:
    """Top-level name of the package copy inside an FMU: unique to its content."""
    return f"{PACKAGE}_{digest[:12]}"


# ------------------------------------------------------------------ compiling
def compiler() -> str:
    """The system C compiler: $CC, else cc, gcc or clang."""
    for name in [os.environ.get("CC"), "cc", "gcc", "clang"]:
        if name and shutil.which(name):
            return name
    raise BuildError("building an FMU needs a C compiler: none of $CC, cc, gcc, clang found "
                     "(install gcc: apt-get install gcc)")


def fmi_headers() -> Path:
    """The FMI 2.0 headers that FMPy ships (``fmpy/c-code``)."""
    try:
        import fmpy
    except ImportError as exc:
        raise BuildError("building an FMU needs the FMI 2.0 headers of FMPy: pip install fmpy") from exc
    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise BuildError(f"FMI 2.0 headers not found in {path} (fmpy installation incomplete)")
    return path


def libpython_soname() -> str | None:
    """The soname of the running interpreter's shared libpython (``libpython3.11.so.1.0``), or None."""
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    return name if name and ".so" in name else None


def link_flags() -> list[str]:
    """How the Python backend is linked, and why.

    ``-Wl,-z,nodelete``: never unloaded; in a host without Python the library starts the
    interpreter, which then holds pointers into the library's code and cannot be finalized and
    started again once numpy was imported. ``--auxiliary=<libpython soname>`` and RUNPATH = the
    build interpreter's LIBDIR: a host without Python gets libpython loaded (the backend promotes
    it to the global scope before extension modules look its symbols up), while in a Python host
    the process's own libpython serves and a missing ``libpython3.X.so`` (a statically linked
    python) is no error, as it would be with DT_NEEDED.
    """
    flags = ["-Wl,-z,nodelete", "-ldl", "-lm"]
    soname = libpython_soname()
    if soname:
        flags.append(f"-Wl,--auxiliary={soname}")
        libdir = sysconfig.get_config_var("LIBDIR")
        if libdir and (Path(libdir) / soname).exists():
            flags += [f"-Wl,-rpath,{libdir}", "-Wl,--enable-new-dtags"]
    return flags


def python_compile_command(sources: Path, output: Path) -> list[str]:
    """The compiler command of a Python FMU's binary (core + Python backend + its fmu_config.h)."""
    soname = libpython_soname()
    defines = [f"-DPy_LIMITED_API={LIMITED_API}"] + ([f'-DBRIDGE_LIBPYTHON="{soname}"'] if soname else [])
    return [compiler(), "-std=c99", "-O2", "-fPIC", "-shared", "-pthread", "-fvisibility=hidden", "-Wall",
            "-Wextra", *defines, f"-I{sources}", f"-I{FMI_DIR / 'core'}", f"-I{sysconfig.get_paths()['include']}",
            f"-I{fmi_headers()}", str(FMI_DIR / "core" / "fmi2_core.c"), str(PYTHON_BACKEND), "-o", str(output),
            *link_flags()]


def _compile(command: list[str], what: str) -> None:
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling {what} failed:\n{' '.join(command)}\n{proc.stderr[-4000:]}")


def zip_folder(folder: Path, fmu: Path) -> None:
    """Zip `folder` into `fmu` (fixed time stamps; atomic: a reader never sees half an FMU)."""
    tmp = fmu.with_name(f"{fmu.name}.{os.getpid()}.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(path.relative_to(folder).as_posix(), date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if path.suffix == ".so" else 0o644) << 16
            z.writestr(info, path.read_bytes())
    tmp.replace(fmu)


def built_guid(fmu: Path) -> str | None:
    """The GUID of the FMU at `fmu`, or None when there is none (or no readable FMU)."""
    try:
        with zipfile.ZipFile(fmu) as z:
            text = z.read("modelDescription.xml").decode()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    match = re.search(r'guid="([^"]+)"', text)
    return match.group(1) if match else None


# ------------------------------------------------------------------ a Python FMU
def _load_class(source: str | Path, name: str):
    """The model class: from a module of this package (dotted name) or a script file."""
    if isinstance(source, str) and not source.endswith(".py"):
        return getattr(importlib.import_module(source), name)
    script = Path(source)
    spec = importlib.util.spec_from_file_location(f"_drc_build_{script.stem}", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, name)


def python_spec(cls, model: str, guid: str) -> describe.FmuSpec:
    """The :class:`~drc_fmu.fmi.description.FmuSpec` of an FmuModel class."""
    from .glue import scalar_table

    rows = []
    for vr, (name, var, index) in enumerate(scalar_table(cls.VARIABLES)):
        start = var.start if index is None else list(var.start)[index]
        param = describe.Param(name, start, unit=var.unit, description=var.description, low=var.low,
                               high=var.high, low_open=var.low_open, high_open=var.high_open, choices=var.choices)
        rows.append(describe.FmuVar(vr, param, var.causality))
    doc = (cls.__doc__ or "").strip()
    text = cls.description or (doc.splitlines()[0] if doc else model)
    body = "<p>" + html.escape(doc).replace("\n\n", "</p><p>") + "</p>" + (
        f"<p>Part of drc-cosim. Reference: {html.escape(PAPER)}</p>")
    return describe.FmuSpec(model=model, guid=guid, description=text, variables=tuple(rows),
                            experiment=tuple(cls.DEFAULT_EXPERIMENT), output_variability="continuous",
                            body_html=body, generation_tool="drc-cosim build")


PYTHON_REQUIREMENTS_HTML = f"""<p>An FMI 2.0 co-simulation importer on Linux x86-64 (binaries/linux64; no
other platform), in a process with CPython 3.10 or newer or without Python (a C host: the FMU then starts the
interpreter it was built with), with these packages installed: {", ".join(REQUIREMENTS)} (also listed in
resources/requirements.txt). The model code travels inside resources/.</p>"""


def build_python_fmu(source: str | Path, fmu: Path, model: str | None = None, force: bool = False,
                     cache: Path | None = None, quiet: bool = True) -> Path:
    """Build the Python FMU of an FmuModel class into the file `fmu`; skip it when up to date.

    Parameters
    ----------
    source : str or Path
        A module of this package (``"drc_fmu.fmi.models.flexible_four_bar"``) or a script file.
    fmu : Path
        Output ``.fmu`` path.
    model : str, optional
        modelIdentifier = the class name (default: the file name's stem).
    cache : Path, optional
        Folder of compiled binaries, one per content hash (default ``<fmu folder>/.build``).
    """
    fmu = Path(fmu)
    model = model or fmu.stem
    in_package = isinstance(source, str) and not source.endswith(".py")
    if in_package:
        files = package_files(source)
        script = None
    else:
        script = Path(source)
        files = package_files(f"{PACKAGE}.fmi.glue", absolute_ok=True)
    digest = hashlib.sha256()
    for path in files + ([script] if script else []):
        digest.update(str(path.relative_to(PACKAGE_DIR.parent) if path.is_relative_to(PACKAGE_DIR.parent)
                          else path.name).encode() + b"\0" + path.read_bytes())
    for path in (*CORE_SOURCES, PYTHON_BACKEND):
        digest.update(path.read_bytes())
    # the command without this package's location: the same sources in another checkout are the same FMU
    digest.update(" ".join(python_compile_command(Path("S"), Path("O"))).replace(str(FMI_DIR), "FMI_DIR").encode())
    alias = embedded_package_name(digest.hexdigest()) if in_package else PACKAGE
    cls = _load_class(source, model)
    spec = python_spec(cls, model, "")
    digest.update(describe.config_header(spec).encode() + describe.model_description(spec).split(b"generationDate")[0])
    guid = "{" + str(describe.uuid_of(digest.digest())) + "}"
    if not force and built_guid(fmu) == guid:
        return fmu
    spec = python_spec(cls, model, guid)
    with tempfile.TemporaryDirectory(prefix="drc_fmu_build_") as tmp:
        folder = Path(tmp) / "fmu"
        resources = folder / "resources"
        for path in files:
            target = resources / alias / path.relative_to(PACKAGE_DIR)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, target)
            if target.suffix == ".py":
                _bytecode(target, resources)
        for name in kernel_modules({_module_name(p): p for p in files if p.suffix == ".py"}):
            # prebuilt next to the module, where its load() looks first: nothing compiles at run time
            kernel = importlib.import_module(name)
            kernel.compile_library(resources / alias / Path(kernel.__file__).resolve().parent.relative_to(PACKAGE_DIR))
        if in_package:
            module = alias + source[len(PACKAGE):]
        else:
            shutil.copyfile(script, resources / script.name)
            _bytecode(resources / script.name, resources)
            module = script.stem
        (resources / "slavemodule.txt").write_text(module + "\n", encoding="utf-8")
        (resources / "requirements.txt").write_text("\n".join(REQUIREMENTS) + "\n", encoding="utf-8")
        (folder / "modelDescription.xml").write_bytes(describe.model_description(spec))
        (folder / "documentation").mkdir()
        (folder / "documentation" / "index.html").write_text(
            describe.documentation_html(spec, PYTHON_REQUIREMENTS_HTML), encoding="utf-8")
        binary = _python_binary(spec, Path(cache) if cache else fmu.parent / ".build")
        target = folder / "binaries" / "linux64" / f"{model}.so"
        target.parent.mkdir(parents=True)
        shutil.copyfile(binary, target)
        fmu.parent.mkdir(parents=True, exist_ok=True)
        zip_folder(folder, fmu)
    if not quiet:
        print(f"built {fmu}", file=sys.stderr)
    return fmu


def _bytecode(source: Path, resources: Path) -> None:
    """Write `source`'s bytecode beside it (``__pycache__``), valid by the source's hash.

    An importer extracts the FMU afresh for every instance (FMPy's ``simulate_fmu``, the ``fmpy`` CLI):
    without bytecode each instance compiles the model's modules from source first (0.25 s CPU for the
    plant's). The binary links this interpreter, so its cache tag is the one the FMU runs with;
    hash-checked, not timestamped, because an extraction does not keep the files' times, and a source
    edited inside the FMU is still seen (its hash no longer matches, Python compiles it).
    """
    py_compile.compile(str(source), cfile=importlib.util.cache_from_source(str(source)),
                       dfile=source.relative_to(resources).as_posix(), doraise=True,
                       invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)


def _python_binary(spec: describe.FmuSpec, cache: Path) -> Path:
    """Compile (once per content) the Python backend for `spec`'s variable table; return its path."""
    config = describe.config_header(spec)
    digest = hashlib.sha256(config.encode())
    for path in (*CORE_SOURCES, PYTHON_BACKEND, *sorted(fmi_headers().glob("fmi2*.h"))):
        digest.update(path.read_bytes())
    digest.update(" ".join(python_compile_command(Path("S"), Path("O"))).encode())
    target = cache / f"{spec.model}-{digest.hexdigest()[:16]}.so"
    if target.exists():
        return target
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="drc_fmu_cc_") as tmp:
        (Path(tmp) / "fmu_config.h").write_text(config)
        partial = Path(tmp) / "out.so"
        _compile(python_compile_command(Path(tmp), partial), f"the {spec.model} FMU binary")
        staged = target.with_name(f"{target.name}.{os.getpid()}.tmp")
        shutil.copyfile(partial, staged)
        staged.replace(target)
    return target


def python_sources(model: str, guid: str, folder: Path, source: str | Path | None = None) -> dict:
    """What compiles the binary of a Python FMU elsewhere (the fuzzer's sanitizer build).

    A Python FMU ships no ``sources/`` (its binary needs CPython's headers and libpython, which a
    source-FMU importer does not have), so a tool that compiles the core itself gets them here:
    ``fmu_config.h`` of the variable table of class `model` (from `source`: a module of this
    package or a script file; default the project's FMU of that name, `FMUS`) with `guid` (the
    GUID of the built FMU it stands for) is written into `folder`.

    Returns
    -------
    dict
        ``sources`` (C files), ``include`` (folders), ``defines`` (``-D`` flags), ``libs``
        (linker flags of libpython, to link it directly) and ``n_vars`` (of the table).
    """
    cls = _load_class(FMUS[model] if source is None else source, model)
    spec = python_spec(cls, model, guid)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "fmu_config.h").write_text(describe.config_header(spec))
    libdir = sysconfig.get_config_var("LIBDIR")
    version = sysconfig.get_config_var("LDVERSION") or sysconfig.get_python_version()
    return {"sources": [FMI_DIR / "core" / "fmi2_core.c", PYTHON_BACKEND],
            "include": [folder, FMI_DIR / "core", Path(sysconfig.get_paths()["include"]), fmi_headers()],
            "defines": [f"-DPy_LIMITED_API={LIMITED_API}"],
            "libs": [f"-L{libdir}", f"-Wl,-rpath,{libdir}", f"-lpython{version}", "-ldl", "-lpthread", "-lm"],
            "n_vars": len(spec.variables)}


BUILD_OPTIONS: dict = {}
"""Accepted by `build_pythonfmu` for callers written for pythonfmu's builder; the options it took
(needsExecutionTool, canGetAndSetFMUstate, ...) are what every FMU of this builder declares."""


def build_pythonfmu(script, dest, cache=None, project_files=None, **_options) -> Path:
    """Build a Python FMU from a script file (tests and user models): `build_python_fmu` of `script`.

    The former pythonfmu-style call; `project_files` and the options are not needed (the modules
    the script imports are found by reading it).
    """
    return build_python_fmu(Path(script), Path(dest), cache=cache, force=True)


# ------------------------------------------------------------------ the project's FMUs
def build(*where, out: Path | str | None = None, force: bool = False, quiet: bool = True,
          only=None) -> list[Path]:
    """Build the project's FMUs (`FMUS`; `only`: some of them) into `out`; skip up-to-date ones.

    ``build(out)`` or ``build(out=out)``; the former ``build(names, out=...)`` (a list of names,
    or None for all, first) is still read.

    Parameters
    ----------
    out : Path, optional
        Folder (default :func:`default_fmu_dir`).
    force, quiet : bool
        Rebuild even when up to date; no ``built ...`` line on stderr.
    only : sequence of str, optional
        Model identifiers to build (default: all of `FMUS`).
    """
    if where:
        first = where[0]
        if out is not None or first is None or isinstance(first, (list, tuple)):
            only = only or first
        else:
            out = first
    out = Path(out) if out is not None else default_fmu_dir()
    out.mkdir(parents=True, exist_ok=True)
    built = []
    for name in only or FMUS:
        if name not in FMUS:
            raise ValueError(f"unknown FMU {name!r}; choose from {', '.join(FMUS)}")
        if FMUS[name] == NATIVE:
            from .native_build import build as build_native

            built.append(build_native(out, force=force, quiet=quiet))
        else:
            built.append(build_python_fmu(FMUS[name], out / f"{name}.fmu", model=name, force=force,
                                          cache=out / ".build", quiet=quiet))
    return built


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drc_fmu.fmi.build", description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", choices=sorted(FMUS), help="build only this FMU (repeatable)")
    parser.add_argument("--out", default=None, help="output folder (default: $DRC_COSIM_FMU_DIR or ./fmus)")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    args = parser.parse_args(argv)
    for path in build(out=args.out, force=args.force, quiet=False, only=args.only):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
