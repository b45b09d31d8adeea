"""Named controller presets: where they are found, how they are read and written.

A preset is a JSON object of `drc_fmu.control.design.parameter_set` arguments::

    {"base": "b", "gain_scale": 1.2, "psi": 0.0045, "I_cut": 0.1, "k_follower": 168.75}

``base`` is the paper controller it starts from ("a", "b", "c": the mechanism's A_dir and C, the
paper's gains and move); every other key is a `DRCParameters` field or a gain by FMU name
(``k_<gauge>``, ``dq_gain_<gauge>``); keys starting with ``_`` are notes. Whatever a preset does
not set is the declaration's default (`drc_fmu.control.parameters`).

Search path, first match wins:

1. the user folder: ``$DRC_COSIM_PRESETS`` if set, else the per-user data folder
   ``<user data dir>/drc-cosim/presets`` (platformdirs; ``~/.local/share/drc-cosim/presets`` on
   Linux). ``drc-cosim tune`` and ``drc-cosim design`` write there unless told otherwise, never
   into the installed package;
2. the presets bundled with the package (``drc_fmu/control/data/presets``).

The paper's "a", "b", "c" are not files: they are the paper (`drc_fmu.control.design`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

BUNDLED_DIR = Path(__file__).with_name("data") / "presets"
"""Presets shipped with the package (read-only once installed)."""

ENV = "DRC_COSIM_PRESETS"
"""Environment variable naming the user's preset folder."""


def user_dir() -> Path:
    """The user's preset folder: ``$DRC_COSIM_PRESETS``, else the per-user data folder (not created)."""
    env = os.environ.get(ENV)
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_data_dir("drc-cosim", appauthor=False)) / "presets"


def search_path() -> list[Path]:
    """Folders searched for ``<name>.json``, first match wins: the user folder, then the bundled one."""
    return [user_dir(), BUNDLED_DIR]


def _paper_names() -> list[str]:
    from .design import PAPER_GAINS

    return sorted(PAPER_GAINS)


def names() -> list[str]:
    """The paper's controllers, then every preset file on the search path (sorted, no duplicates)."""
    files = set()
    for folder in search_path():
        if folder.is_dir():
            files.update(p.stem for p in folder.glob("*.json"))
    paper = _paper_names()
    return paper + sorted(files - set(paper))


def find(name: str) -> Path:
    """The file of preset `name` on the search path; LookupError naming the known presets."""
    for folder in search_path():
        path = folder / f"{name}.json"
        if path.is_file():
            return path
    raise LookupError(f"preset {name!r} not found in {', '.join(str(p) for p in search_path())}; "
                      f"presets are {', '.join(names())}")


def load(name: str) -> dict:
    """The arguments of preset file `name` (notes under ``_`` keys dropped); ValueError if malformed."""
    path = find(name)
    try:
        preset = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    paper = _paper_names()
    if not isinstance(preset, dict) or preset.get("base") not in paper:
        raise ValueError(f"{path}: a preset is a JSON object whose \"base\" is one of {paper}; got {preset!r}")
    return {k: v for k, v in preset.items() if not k.startswith("_")}


def write(name: str, preset: dict, directory: Path | str | None = None, comment: str | None = None) -> Path:
    """Write ``<directory>/<name>.json`` (default: the user folder, created); return its path."""
    if not name or "/" in name or "\\" in name or name.startswith("."):
        raise ValueError(f"preset name = {name!r} must be a plain file name (no folders)")
    if name in _paper_names():
        raise ValueError(f"preset name = {name!r} is one of the paper's controllers; choose another")
    folder = Path(directory) if directory is not None else user_dir()
    folder.mkdir(parents=True, exist_ok=True)
    data = ({"_comment": comment} if comment else {}) | dict(preset)
    path = folder / f"{name}.json"
    tmp = path.with_suffix(".json.part")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
    return path


def start_values(component, name: str) -> dict:
    """FMU start values of the DRC for preset `name` (the ``drc_cosim.presets`` entry point).

    Parameters
    ----------
    component : str or Path
        The component's FMU path or model name (every preset here is a DRC preset).
    name : str
        "a", "b", "c" or a preset file on the search path.

    Raises
    ------
    LookupError
        Unknown preset (the message lists the known ones).
    ValueError
        A preset that sets what the FMU does not have.
    """
    from .design import preset_start_values

    del component
    if name not in _paper_names():
        find(name)                      # LookupError with the search path and the known names
    return preset_start_values(name)
