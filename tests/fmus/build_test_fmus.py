"""Build the tests' own tiny FMUs with pythonfmu into a folder (about 0.2 s each)."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = {"CosimTestIntegrator": HERE / "cosim_test_integrator.py"}


def build(out: Path | str) -> dict[str, Path]:
    """Build every test FMU into `out`; return model identifier -> .fmu path."""
    from pythonfmu.builder import FmuBuilder

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    built = {}
    for name, script in SCRIPTS.items():
        built[name] = Path(FmuBuilder.build_FMU(script, dest=out))
    return built


if __name__ == "__main__":
    for path in build(sys.argv[1] if len(sys.argv) > 1 else ".").values():
        print(path)
