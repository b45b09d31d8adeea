"""Build the project's FMUs: the plant with pythonfmu, the DRC from its C sources.

    python -m drc_fmu.fmi.build                # both FMUs into fmus/
    python -m drc_fmu.fmi.build --only FlexibleFourBar --out /tmp/fmus --force

An `FMUS` entry ``"native"`` is built by `drc_fmu.fmi.native_build.build` (the C DRC FMU). Each
pythonfmu FMU embeds the `drc_fmu` package (its model code) under a name of its own
(`embedded_package_name`), a
``resources/requirements.txt`` naming the numeric packages it imports, and a
``documentation/index.html`` generated from its variable table, and declares
``needsExecutionTool="false"``: it runs in any Python environment that has
those packages, with no trace of this project installed.

The binary in ``binaries/linux64`` is NOT pythonfmu's prebuilt ``libpythonfmu-export.so``: it is
the project's own FMI 2.0 bridge to the model class (``drc_fmu/fmi/export/bridge*.c``, C99), because
the prebuilt one aborts processes at exit (a static ``shared_ptr`` used after its destruction),
segfaults in fmi2Instantiate when an FMU is loaded again from a new unzip folder, cannot be
loaded by a host without Python, and never forwards an error message unless logging is on.
Building therefore needs a C compiler (``cc``, or ``$CC``), the running Python's headers and
FMPy (its FMI 2.0 headers); the compiled library is cached in ``<out>/.build`` (one file per
source, header and flag set).
"""

from __future__ import annotations

import argparse
import html
import importlib.util
import re
import shutil
import sys
import tempfile
from pathlib import Path

from . import export

PACKAGE_DIR = Path(__file__).resolve().parents[1]   # drc_fmu/
MODEL_SCRIPTS = Path(__file__).resolve().parent / "models"
PROJECT_DIR = PACKAGE_DIR.parent
FMU_SOURCES = PROJECT_DIR / "fmus"

# model identifier -> FMU script (module and class names are unique per FMU, since all
# pythonfmu FMUs loaded in one process share one interpreter and one sys.modules)
FMUS = {
    "DelayedReferenceControl": "native",   # the C FMU: drc_fmu.fmi.native_build.build(out, force, quiet)
    "FlexibleFourBar": "flexible_four_bar.py",
}

NATIVE = "native"   # an FMUS entry built by drc_fmu.fmi.native_build (C sources), not by pythonfmu

REQUIREMENTS = ["numpy>=2.0", "scipy>=1.10"]

PAPER = ("R. Caracciolo, D. Richiedei, A. Trevisani, \"Deformation Control in Rest-to-Rest Motion of "
         "Mechanisms with Flexible Links\", Shock and Vibration, 2018.")

BUILD_OPTIONS = dict(
    needsExecutionTool="false",
    canGetAndSetFMUstate="true",
    canSerializeFMUstate="true",
    canHandleVariableCommunicationStepSize="true",
)


def _load_class(script: Path, name: str):
    spec = importlib.util.spec_from_file_location(f"_drc_build_{script.stem}", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, name)


def documentation_html(cls) -> str:
    """An index.html describing the FMU's variables, units, defaults and ranges."""
    rows = []
    for var in cls.VARIABLES:
        start = var.start if var.size is None else f"{var.size} values"
        allowed = var.range_text() if var.causality != "output" else ""
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in (
            var.name + ("" if var.size is None else f"[1..{var.size}]"), var.causality, var.unit or "",
            start, allowed, var.description)) + "</tr>")
    doc = html.escape((cls.__doc__ or "").strip()).replace("\n\n", "</p><p>")
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{cls.__name__}</title>
<style>body{{font-family:sans-serif;max-width:60em}} td,th{{border:1px solid #ccc;padding:2px 6px}}
table{{border-collapse:collapse}}</style></head><body>
<h1>{cls.__name__}</h1><p>{doc}</p>
<p>Part of drc-cosim. Reference: {html.escape(PAPER)}</p>
<h2>Requirements</h2><p>An FMI 2.0 co-simulation importer running in a CPython process (for example FMPy)
with these packages installed: {", ".join(REQUIREMENTS)} (also listed in resources/requirements.txt).
The model code and pythonfmu's Python part travel inside resources/.</p>
<h2>Errors</h2><p>A bad value (NaN, inf, out of range, an unknown choice) given to fmi2Set* is rejected:
the call returns fmi2Error with a message naming the variable, the value and its allowed range
(sent to the importer's logger even with logging off), and every fmi2DoStep returns fmi2Error until
the value is set again validly, the FMU is reset (fmi2Reset) or an earlier state is restored
(fmi2SetFMUstate). Outputs never become NaN. Outputs depend on no input at the same instant
(ModelStructure dependencies=""): they change only in fmi2DoStep.</p>
<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>unit</th><th>start</th><th>allowed</th><th>description</th></tr>
{chr(10).join(rows)}
</table></body></html>
"""


_IMPORT = re.compile(r"^(\s*)(from|import)(\s+)drc_fmu\b", re.MULTILINE)


def embedded_package_name(model: str) -> str:
    """Name under which `drc_fmu` travels inside the FMU `model`.

    Every pythonfmu FMU in a process shares one interpreter and one
    sys.modules: under its own name, an FMU's model code can neither be
    shadowed by a `drc_fmu` the importer already loaded (another version, a
    working tree) nor shadow it, and two FMUs built at different times coexist.
    """
    return f"drc_fmu_{model.lower()}"


# What a pythonfmu FMU embeds of `drc_fmu`, relative to the package: the model's own layers and the
# FMI glue, nothing of the controller, the native FMU's build or the comparison study.
EMBEDDED = {
    "FlexibleFourBar": ("__init__.py", "params.py", "mechanics", "plant",
                        "fmi/__init__.py", "fmi/glue.py", "fmi/variables.py"),
}


def embed(model: str, script: Path, into: Path) -> tuple[Path, Path]:
    """Copy the parts of `drc_fmu` that `model` needs (`EMBEDDED`) and its script into `into`, imports
    renamed; return (package, script)."""
    alias = embedded_package_name(model)
    package = into / alias
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for part in EMBEDDED[model]:
        source, target = PACKAGE_DIR / part, package / part
        target.parent.mkdir(parents=True, exist_ok=True)
        if source.is_dir():
            shutil.copytree(source, target, ignore=ignore)
        else:
            shutil.copy2(source, target)
    for path in [*package.rglob("*.py")]:
        path.write_text(_IMPORT.sub(rf"\1\2\3{alias}", path.read_text(encoding="utf-8")), encoding="utf-8")
    embedded_script = into / script.name
    embedded_script.write_text(_IMPORT.sub(rf"\1\2\3{alias}", script.read_text(encoding="utf-8")), encoding="utf-8")
    return package, embedded_script


def _forget(folder: Path, *modules: str) -> None:
    """Drop what pythonfmu's builder imported from `folder` (deleted next), so a later build starts clean."""
    for key in [k for k in sys.modules if any(k == m or k.startswith(m + ".") for m in modules)]:
        del sys.modules[key]
    sys.path[:] = [p for p in sys.path if not p.startswith(str(folder))]


def embedded_files(model: str) -> list[Path]:
    """The files of `drc_fmu` that the FMU `model` embeds (`EMBEDDED`)."""
    files = []
    for part in EMBEDDED[model]:
        source = PACKAGE_DIR / part
        files += [p for p in source.rglob("*") if p.suffix in (".py", ".json")] if source.is_dir() else [source]
    return files


def is_stale(fmu: Path, script: Path) -> bool:
    """True when `fmu` is missing or older than its script, a file it embeds or the bridge's sources.

    Only what goes into the FMU counts: a change to the controller or the study rebuilds nothing.
    """
    if not fmu.exists():
        return True
    built = fmu.stat().st_mtime
    sources = [script, *embedded_files(fmu.stem), *export.SOURCES]
    return any(p.stat().st_mtime > built for p in sources)


def build_pythonfmu(script: Path | str, dest: Path | str, cache: Path | str | None = None, **options) -> Path:
    """Build the pythonfmu FMU of `script` into the file `dest`, with the project's export library.

    ``pythonfmu.builder.FmuBuilder.build_FMU(script, dest=dest, **options)``, then its Linux binary
    replaced by the project's bridge, `drc_fmu.fmi.export` (cached in `cache`, default ``<dest folder>/.build``).
    Every pythonfmu FMU a test or a user builds should go through here: an FMU with pythonfmu's
    prebuilt binary brings its abort at exit into any process that loads it.
    """
    from pythonfmu.builder import FmuBuilder

    dest = Path(dest)
    FmuBuilder.build_FMU(Path(script), dest=dest, **options)
    export.replace_linux_binary(dest, export.build_export_library(Path(cache) if cache else dest.parent / ".build"))
    return dest


def build(names=None, out: Path | str = FMU_SOURCES, force: bool = False, quiet: bool = False) -> list[Path]:
    """Build the named FMUs (default: all) into `out`; skip up-to-date ones unless `force`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    built = []
    for name in names or FMUS:
        if name not in FMUS:
            raise ValueError(f"unknown FMU {name!r}; choose from {', '.join(FMUS)}")
        if FMUS[name] == NATIVE:
            from .native_build import build as build_native

            built.append(build_native(out, force=force, quiet=quiet))
            continue
        script = MODEL_SCRIPTS / FMUS[name]
        fmu = out / f"{name}.fmu"
        if not force and not is_stale(fmu, script):
            built.append(fmu)
            continue
        cls = _load_class(script, name)
        with tempfile.TemporaryDirectory(prefix="drc_build_") as tmp:
            tmp = Path(tmp)
            docs = tmp / "documentation"
            docs.mkdir()
            (docs / "index.html").write_text(documentation_html(cls), encoding="utf-8")
            requirements = tmp / "requirements.txt"
            requirements.write_text("\n".join(REQUIREMENTS) + "\n", encoding="utf-8")
            source = tmp / "source"
            source.mkdir()
            package, embedded_script = embed(name, script, source)
            try:
                build_pythonfmu(embedded_script, fmu, project_files=[package, requirements],
                                documentation_folder=docs, cache=out / ".build", **BUILD_OPTIONS)
            finally:
                _forget(tmp, package.name, script.stem)
        if not quiet:
            print(f"built {fmu}", file=sys.stderr)
        built.append(fmu)
    return built


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drc_fmu.fmi.build", description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", choices=sorted(FMUS), help="build only this FMU (repeatable)")
    parser.add_argument("--out", default=str(FMU_SOURCES), help="output folder (default: fmus/)")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    args = parser.parse_args(argv)
    for path in build(args.only, args.out, args.force):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
