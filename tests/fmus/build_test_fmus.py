"""Build the tests' own tiny FMUs into a folder: ``python tests/fmus/build_test_fmus.py OUT``.

They are Python FMUs of the project's builder (`drc_fmu.fmi.build.build_python_fmu`: the C core
with its Python backend), like the plant FMU.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = {"CosimTestIntegrator": HERE / "cosim_test_integrator.py"}


def build(out: Path | str, cache: Path | str | None = None) -> dict[str, Path]:
    """Build every test FMU into `out`; return model identifier -> .fmu path.

    `cache` is the folder of compiled binaries (default ``<out>/.build``; the tests pass the
    session's `export_cache`, so each binary is compiled once).
    """
    from drc_fmu.fmi.build import build_pythonfmu

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return {name: build_pythonfmu(script, out / f"{name}.fmu", cache=cache) for name, script in SCRIPTS.items()}


if __name__ == "__main__":
    for path in build(sys.argv[1] if len(sys.argv) > 1 else ".").values():
        print(path)
