"""The C law's files: the sources an FMU (or the Python fast path) compiles, and what is generated.

One list, so that whoever builds the law (``drc_fmu.fmi.native_build`` for the FMU,
`drc_fmu.control.native_law` for Python) compiles the same files:

- ``SOURCES``: ``{file name: path}`` of the law's C files (``control/native/``);
- :func:`generated`: the headers made from one controller's declaration beside them
  (``drc_maps.h``: the strain maps baked in; ``drc_config.h`` is the FMI description's).
"""

from __future__ import annotations

from pathlib import Path

NATIVE_DIR = Path(__file__).resolve().with_name("native")

SOURCES = {name: NATIVE_DIR / name for name in (
    "drc_law.c", "drc_plan.c", "drc_correction.c", "drc_law.h", "drc_plan.h", "drc_correction.h")}
"""The law's C sources and headers (C99, libm only), by the file name they keep in an FMU."""


def generated(params) -> dict[str, str]:
    """``{file name: text}`` generated for `params` (a `DRCParameters`) beside the sources."""
    from .strain_maps import c_header

    return {"drc_maps.h": c_header(params.maps, params.n, params.r)}
