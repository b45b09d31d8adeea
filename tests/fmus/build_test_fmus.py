"""Build the tests' own tiny FMUs into a folder (about 0.2 s each once the export library is built).

They are pythonfmu FMUs built with the project's export library (`drc_fmu.fmi.build.build_pythonfmu`),
like the plant FMU, so a process that loads them exits cleanly.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = {"CosimTestIntegrator": HERE / "cosim_test_integrator.py"}


def build(out: Path | str, cache: Path | str | None = None) -> dict[str, Path]:
    """Build every test FMU into `out`; return model identifier -> .fmu path.

    `cache` is the export library's build folder (default ``<out>/.build``; the tests pass the
    session's `export_cache`, so it is compiled once).
    """
    from drc_fmu.fmi.build import build_pythonfmu

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return {name: build_pythonfmu(script, out / f"{name}.fmu", cache=cache) for name, script in SCRIPTS.items()}


if __name__ == "__main__":
    for path in build(sys.argv[1] if len(sys.argv) > 1 else ".").values():
        print(path)
