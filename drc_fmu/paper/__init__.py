"""The paper job (section 4 of the paper): its scenarios, metrics, figures, tables and eigenvalue report.

`scenario_folders` is this application's scenario provider for `drc_cosim`
(entry-point group ``drc_cosim.scenarios``): ``drc_cosim.run("paper_b")`` finds
``scenarios/paper_b.toml`` through it.
"""

from __future__ import annotations

from pathlib import Path

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
"""The bundled scenarios of the paper job."""


def scenario_folders() -> list[Path]:
    """The folders of bundled scenarios (the ``drc_cosim.scenarios`` entry point)."""
    return [SCENARIO_DIR]
