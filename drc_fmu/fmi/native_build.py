"""Build the native C DRC FMU: a source FMU plus its linux64 binary (docs/drc.md).

    drc-cosim build-drc MODEL_FILE -o X.fmu [--plan input] [--history N]
    drc-cosim build-drc                            # the paper's DelayedReferenceControl.fmu

The FMU's variables, value references, start values and ranges are generated
from the DRC parameter declaration (`drc_fmu.control.parameters`) for the
controller's r, n and names: ``sources/fmu_config.h`` (the table the C core
validates against and the binding of each variable to the law's struct field of
the same name), ``sources/drc_config.h`` (r, n, plan mode) and
``modelDescription.xml`` come from one table (`drc_fmu.fmi.description`), never
from a second hand-written list. The C sources (``drc_fmu/fmi/core/``: the FMI
functions in ``fmi2_core.c``; ``drc_fmu/fmi/drc/model.c``: the DRC backend;
``drc_fmu/control/native/``: the law in ``drc_law.c``, its plan in ``drc_plan.c``)
are compiled with the system C compiler (``cc``, C99, no Python at run time) into
``binaries/linux64/<modelIdentifier>.so``; any other tool can compile ``sources/``
for its platform (``<SourceFiles>`` in the model description, the FMI headers from
the tool).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from ..control import native_files
from ..control.parameters import DRCParameters
from . import description as describe

FMI_DIR = Path(__file__).resolve().parent
LAW_DIR = native_files.NATIVE_DIR                  # the law (the controller's C twin)
SOURCE_PATHS = {                                   # name in sources/ -> file in the package
    "fmi2_core.c": FMI_DIR / "core" / "fmi2_core.c",
    "model.c": FMI_DIR / "drc" / "model.c",
    "model.h": FMI_DIR / "core" / "model.h",
    **native_files.SOURCES,                        # the law's own list of its files
}
SOURCES = tuple(name for name in SOURCE_PATHS if name.endswith(".c"))
HEADERS = tuple(name for name in SOURCE_PATHS if name.endswith(".h"))
DEFAULT_MODEL = "DelayedReferenceControl"
PROJECT_FMUS = Path(__file__).resolve().parents[2] / "fmus"

CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-ffp-contract=off",
          "-Wall", "-Wextra")
"""-ffp-contract=off: no fused multiply-add, so the C law rounds as the Python reference does."""


def fmi_headers() -> Path:
    """The FMI 2.0 headers that FMPy ships (``fmpy/c-code``)."""
    import fmpy

    path = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise FileNotFoundError(f"FMI 2.0 headers not found in {path} (fmpy installation incomplete)")
    return path


def compiler() -> str:
    """The system C compiler: $CC, else cc, gcc or clang."""
    for name in [os.environ.get("CC"), "cc", "gcc", "clang"]:
        if name and shutil.which(name):
            return name
    raise FileNotFoundError("no C compiler found (set CC, or install gcc: apt-get install gcc)")


def paper_parameters() -> DRCParameters:
    """The default FMU: controller "b" of the paper (`drc_fmu.control.design.parameter_set`)."""
    from ..control.design import parameter_set

    return parameter_set("b")


def _identifier(name: str) -> str:
    if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", name):
        raise ValueError(f"model name {name!r} must be a C identifier (letters, digits, '_'): it names "
                         "the binary and prefixes the FMI functions of the source FMU")
    return name


def generate(params: DRCParameters, model: str, folder: Path, description: str | None = None) -> str:
    """Write the unzipped FMU except its binary into `folder`; return its GUID."""
    sources = folder / "sources"
    sources.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256()
    for name, path in SOURCE_PATHS.items():
        text = path.read_bytes()
        (sources / name).write_bytes(text)
        digest.update(text)
    # the GUID names this exact build (table + sources), so rebuilding the same model gives the same FMU
    law_config = describe.drc_config_header(params, model)
    digest.update(law_config.encode())
    for name, text in native_files.generated(params).items():   # the law's generated headers (maps)
        (sources / name).write_text(text)
        digest.update(text.encode())
    digest.update(describe.config_header(describe.drc_spec(params, model, "", description, SOURCES)).encode())
    guid = "{" + str(describe.uuid_of(digest.digest())) + "}"
    spec = describe.drc_spec(params, model, guid, description, SOURCES)
    (sources / "drc_config.h").write_text(law_config)
    (sources / "fmu_config.h").write_text(describe.config_header(spec))
    (folder / "modelDescription.xml").write_bytes(describe.model_description(spec))
    docs = folder / "documentation"
    docs.mkdir(exist_ok=True)
    (docs / "index.html").write_text(describe.documentation_html(spec, describe.DRC_REQUIREMENTS_HTML))
    return guid


def compile_binary(folder: Path, model: str, quiet: bool = True) -> Path:
    """Compile ``folder/sources`` into ``folder/binaries/linux64/<model>.so``."""
    out = folder / "binaries" / "linux64" / f"{model}.so"
    out.parent.mkdir(parents=True, exist_ok=True)
    sources = [str(folder / "sources" / name) for name in SOURCES]
    cmd = [compiler(), *CFLAGS, f"-I{folder / 'sources'}", f"-I{fmi_headers()}", *sources, "-o", str(out), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the DRC FMU failed ({' '.join(cmd)}):\n{proc.stderr}")
    if proc.stderr.strip() and not quiet:
        print(proc.stderr, file=sys.stderr)
    return out


def _zip(folder: Path, fmu: Path) -> None:
    tmp = fmu.with_name(fmu.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(path.relative_to(folder).as_posix(), date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, path.read_bytes())
    tmp.replace(fmu)                     # atomic: a reader never sees half an FMU


def _built_guid(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as z:
            text = z.read("modelDescription.xml").decode()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    match = re.search(r'guid="([^"]+)"', text)
    return match.group(1) if match else None


def build_fmu(params: DRCParameters, fmu: Path, model: str | None = None, force: bool = False,
              quiet: bool = False, description: str | None = None) -> Path:
    """Build the DRC FMU of `params` at the path `fmu`; skip it when the same build is already there.

    Parameters
    ----------
    params : DRCParameters
        The controller (structure and start values), validated first.
    fmu : Path
        Output ``.fmu`` path.
    model : str, optional
        modelIdentifier (default: the file name's stem).
    """
    problems = params.errors()
    if problems:
        raise ValueError("; ".join(problems))
    fmu = Path(fmu)
    model = _identifier(model or fmu.stem)
    with tempfile.TemporaryDirectory(prefix="drc_native_") as tmp:
        folder = Path(tmp) / "fmu"
        guid = generate(params, model, folder, description)
        if not force and fmu.exists() and _built_guid(fmu) == guid:
            return fmu
        compile_binary(folder, model, quiet)
        fmu.parent.mkdir(parents=True, exist_ok=True)
        _zip(folder, fmu)
    if not quiet:
        print(f"built {fmu}", file=sys.stderr)
    return fmu


def build(out: Path | str = PROJECT_FMUS, force: bool = False, quiet: bool = False, model=None) -> Path:
    """Build a DRC FMU; the entry point of ``drc-cosim build`` (`drc_fmu.fmi.build`).

    Parameters
    ----------
    out : Path
        A folder (the FMU is ``<out>/DelayedReferenceControl.fmu``, or
        ``<out>/<model file stem>.fmu``) or an ``.fmu`` path.
    force, quiet : bool
        Rebuild even when up to date; no progress line on stderr.
    model : path, DRCParameters or None
        A model file (`drc_fmu.control.model_file`), ready parameters, or None
        for the paper's controller "b".
    """
    from ..control.model_file import description_of, load_model

    out = Path(out)
    description = None
    if model is None:
        params, name = paper_parameters(), DEFAULT_MODEL
    elif isinstance(model, DRCParameters):
        params, name = model, DEFAULT_MODEL
    else:
        params, name, description = load_model(model), Path(model).stem, description_of(model)
    fmu = out if out.suffix == ".fmu" else out / f"{name}.fmu"
    return build_fmu(params, fmu, model=fmu.stem if out.suffix == ".fmu" else name, force=force, quiet=quiet,
                     description=description)


# --------------------------------------------------------------------- CLI
