"""Build ``Empty.fmu``: the do-nothing C FMU that is the baseline of ``bench_drc_native.py``.

Compiled with the system C compiler against FMPy's copy of the FMI 2.0 headers (FMPy is a
pinned dependency, so the headers are not vendored a second time). Run
``python benchmarks/empty_fmu/build.py [OUT_DIR]``; the default output folder is ``build/``
next to this file (not in git).
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).resolve().parent
MODEL_IDENTIFIER = "Empty"


def build(out_dir: Path = HERE / "build", cc: str = "gcc") -> Path:
    """Compile ``empty.c`` and zip it with its modelDescription into ``out_dir/Empty.fmu``.

    Parameters
    ----------
    out_dir : Path
        Folder for the ``.so`` and the ``.fmu`` (created).
    cc : str
        C compiler.

    Returns
    -------
    Path
        The ``.fmu`` file.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    headers = Path(fmpy.__file__).parent / "c-code"
    binary = out_dir / f"{MODEL_IDENTIFIER}.so"
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
                    f"-I{headers}", str(HERE / "empty.c"), "-o", str(binary)], check=True)
    fmu = out_dir / f"{MODEL_IDENTIFIER}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(HERE / "modelDescription.xml", "modelDescription.xml")
        z.write(binary, f"binaries/linux64/{MODEL_IDENTIFIER}.so")
        z.write(HERE / "empty.c", "sources/empty.c")
    return fmu


if __name__ == "__main__":
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE / "build"))
