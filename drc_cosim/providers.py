"""What an installed application lends the library: bundled scenarios and named presets.

``drc_cosim`` knows no application. An application package registers, in its
``pyproject.toml``::

    [project.entry-points."drc_cosim.scenarios"]
    myapp = "myapp.scenarios:folders"          # () -> list of folders holding <name>.toml

    [project.entry-points."drc_cosim.presets"]
    myapp = "myapp.presets:start_values"       # (fmu, name) -> dict of start values

so that ``drc_cosim.run("paper_b")`` finds ``paper_b.toml`` in a provider's folder, and
``preset = "b"`` in a scenario's component table becomes that component's start values.
A preset provider is called with the component's FMU path (a str) and the preset name; it
returns a mapping of start values, or raises ``LookupError`` (``KeyError`` included) with a
message when it has no such preset for that FMU, so the next provider is asked. Providers
are asked in the order of their entry-point names.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib.metadata import entry_points
from pathlib import Path

from .errors import CosimError, UnknownNameError

__all__ = ["SCENARIOS", "PRESETS", "scenario_folders", "preset_values"]

SCENARIOS = "drc_cosim.scenarios"
"""Entry-point group of scenario folder providers."""
PRESETS = "drc_cosim.presets"
"""Entry-point group of preset providers."""


def _providers(group: str) -> list[tuple[str, object]]:
    found = []
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        try:
            found.append((ep.name, ep.load()))
        except Exception as e:  # noqa: BLE001 - a broken provider is named, not hidden
            raise CosimError(f"the {group} provider {ep.name!r} ({ep.value}) cannot be loaded: "
                             f"{type(e).__name__}: {e}") from None
    return found


def scenario_folders() -> list[Path]:
    """Every folder the installed scenario providers name, in provider order."""
    folders: list[Path] = []
    for name, provide in _providers(SCENARIOS):
        try:
            folders += [Path(f) for f in provide()]
        except Exception as e:  # noqa: BLE001
            raise CosimError(f"the {SCENARIOS} provider {name!r} failed: {type(e).__name__}: {e}") from None
    return folders


def preset_values(fmu: Path | str, preset: str) -> dict:
    """Start values of preset `preset` for the component whose FMU is `fmu`, from the first provider that has it.

    Raises
    ------
    UnknownNameError
        No provider has it (each provider's reason is in the message), or none is installed.
    CosimError
        A provider returned something else than a mapping.
    """
    providers = _providers(PRESETS)
    if not providers:
        raise UnknownNameError(f"preset {preset!r}: no preset provider is installed (entry-point group "
                               f"{PRESETS!r}); give the component's start values instead")
    reasons = []
    for name, provide in providers:
        try:
            values = provide(str(fmu), preset)
        except LookupError as e:
            reasons.append(str(e.args[0]) if e.args else type(e).__name__)
            continue
        if not isinstance(values, Mapping):
            raise CosimError(f"the {PRESETS} provider {name!r} returned {type(values).__name__} for preset "
                             f"{preset!r}, not a mapping of start values")
        return dict(values)
    raise UnknownNameError(f"unknown preset {preset!r}: {'; '.join(reasons)}")
