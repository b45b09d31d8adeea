"""Reference results and tolerance bands: record a run, compare a later run against it.

A reference is a folder::

    reference.csv     the recorded signals, "time" first (drc_cosim.results format, exact round trip)
    scenario.json     the fully resolved scenario it ran (presets expanded, FMU paths), the master,
                      the signals' FMU units and the band settings
    fmus.json         per component: the FMU's GUID, model name, version, generation tool and
                      time, and the SHA-256 of the .fmu file

The comparison is the FMI Cross-Check's: ``fmpy.cross_check.validate_signal`` builds a band
around each reference signal (resampled on `num` points; widened by `dx` band samples in
time and by `dy` times the signal's range in value, ``dy = 0.1`` = 10 %) and flags every
sample of the new run outside it. The defaults are FMPy's (num 1000, dx 21, dy 0.1); a
reference may record other settings, and a comparison may override them.

For each signal that leaves its band the report says where it first left, where it was
farthest out and by how much (in the signal's display unit, :mod:`drc_cosim.display`), and a
PNG shows the reference, the band, the new signal and the samples outside.

    drc-cosim reference record SCENARIO -o DIR [--set ...] [--master libcosim]
    drc-cosim reference compare SCENARIO DIR [--set ...] [--plots OUT]     # exit 1 when outside

The FMU identities are compared too: a changed GUID is reported (as information; it is
what a reference test is for), not a failure by itself.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .display import quantity
from .errors import CosimError, UnknownNameError, suggest
from .results import CsvWriter, Results, read_csv

__all__ = ["BAND", "Violation", "Comparison", "record", "compare", "load_reference", "fmu_identity"]

REFERENCE_CSV, SCENARIO_JSON, FMUS_JSON = "reference.csv", "scenario.json", "fmus.json"
BAND = {"num": 1000, "dx": 21, "dy": 0.1}
"""``fmpy.cross_check.validate_signal``'s defaults: band samples, time widening [band samples], value widening [range]."""


def fmu_identity(path: Path | str) -> dict:
    """What identifies an FMU build: GUID, model name, version, generation tool and time, file SHA-256."""
    from fmpy import read_model_description

    path = Path(path)
    md = read_model_description(str(path), validate=False)
    return {"file": str(path), "guid": md.guid, "modelName": md.modelName, "version": md.version,
            "generationTool": md.generationTool, "generationDateAndTime": md.generationDateAndTime,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def _signals(res, signals: Iterable[str] | None) -> list[str]:
    names = list(res.columns[1:]) if signals is None else list(signals)
    for name in names:
        if name not in res:
            raise UnknownNameError(f"signal {name!r} was not recorded." + suggest(name, res.columns[1:], "signals"))
    return names


def record(scenario, folder: Path | str, overrides: Mapping | None = None, *, assignments: Iterable[str] = (),
           fmu_dir=None, master: str = "fmpy", signals: Iterable[str] | None = None,
           band: Mapping | None = None) -> Path:
    """Run `scenario` and keep its results as the reference in `folder`; return the folder.

    Parameters
    ----------
    scenario, overrides, assignments, fmu_dir, master
        As for :func:`drc_cosim.api.run`.
    signals : iterable of str, optional
        The signals to keep (default: every recorded one).
    band : mapping, optional
        Band settings stored with the reference (``num``, ``dx``, ``dy``; default :data:`BAND`).

    Raises
    ------
    CosimError
        Bad input, or a run that stopped early (a reference must be complete).
    """
    from .api import run

    res = run(scenario, overrides, assignments=assignments, fmu_dir=fmu_dir, master=master).raise_for_failure()
    names = _signals(res, signals)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with CsvWriter(folder / REFERENCE_CSV, ["time", *names]) as w:
        for row in np.column_stack([res.time, *[res[n] for n in names]]):
            w.write(row)
    settings = {**BAND, **(band or {})}
    _check_band(settings)
    units = res.units
    (folder / SCENARIO_JSON).write_text(json.dumps(
        {"scenario": res.scenario, "master": master, "units": {n: units.get(n, "") for n in names},
         "band": settings}, indent=2, default=str) + "\n", encoding="utf-8")
    (folder / FMUS_JSON).write_text(json.dumps(
        {c.name: fmu_identity(c.fmu) for c in res.experiment.components}, indent=2) + "\n", encoding="utf-8")
    return folder


def _check_band(band: Mapping) -> None:
    unknown = set(band) - set(BAND)
    if unknown:
        raise CosimError(f"band: unknown setting(s) {', '.join(sorted(unknown))} (allowed: {', '.join(BAND)})")
    if not (isinstance(band["num"], int) and band["num"] >= 2):
        raise CosimError(f"band num = {band['num']!r}: must be an integer >= 2 (band samples)")
    if not (isinstance(band["dx"], int) and band["dx"] >= 1):
        raise CosimError(f"band dx = {band['dx']!r}: must be an integer >= 1 (band samples of time widening)")
    if not (isinstance(band["dy"], (int, float)) and band["dy"] >= 0):
        raise CosimError(f"band dy = {band['dy']!r}: must be a number >= 0 (fraction of the signal's range)")


def load_reference(folder: Path | str) -> tuple[Results, dict, dict]:
    """(recorded results, scenario.json contents, fmus.json contents) of a reference folder."""
    folder = Path(folder)
    csv = folder / REFERENCE_CSV
    if not csv.is_file():
        raise CosimError(f"no reference at {folder} ({REFERENCE_CSV} missing); record one with "
                         f"`drc-cosim reference record SCENARIO -o {folder}`")
    meta = json.loads((folder / SCENARIO_JSON).read_text(encoding="utf-8")) if (folder / SCENARIO_JSON).is_file() else {}
    fmus = json.loads((folder / FMUS_JSON).read_text(encoding="utf-8")) if (folder / FMUS_JSON).is_file() else {}
    return read_csv(csv), meta, fmus


@dataclass
class Violation:
    """One signal outside its reference band.

    Times [s]; values in SI (``unit`` is the FMU's); ``excess`` is the largest distance
    outside the band, at ``worst_time`` where the run had ``value`` and the band was
    ``[lower, upper]``.
    """

    signal: str
    unit: str
    first_time: float
    worst_time: float
    value: float
    lower: float
    upper: float
    excess: float
    samples: int
    plot: Path | None = None

    def __str__(self) -> str:
        q = lambda v: quantity(v, self.signal, self.unit)  # noqa: E731
        text = (f"{self.signal} left the reference band at t = {self.first_time:.4g} s; farthest out at "
                f"t = {self.worst_time:.4g} s: {q(self.value)}, {q(self.excess)} outside the band "
                f"[{q(self.lower)}, {q(self.upper)}] ({self.samples} samples outside)")
        return text + (f"; plot: {self.plot}" if self.plot else "")


@dataclass
class Comparison:
    """Outcome of :func:`compare`: ``ok`` when every signal stayed in its band and nothing is missing."""

    reference: Path
    signals: list[str]
    band: dict
    violations: list[Violation] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    fmu_changes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations and not self.problems

    def __str__(self) -> str:
        head = (f"{len(self.signals)} signal(s) against the reference {self.reference} (band: dx = "
                f"{self.band['dx']} of {self.band['num']} samples, dy = {self.band['dy']:g} of the range): ")
        lines = [head + ("all inside" if self.ok else f"{len(self.violations) + len(self.problems)} failed")]
        lines += [f"  {v}" for v in self.violations] + [f"  {p}" for p in self.problems]
        lines += [f"  note: {c}" for c in self.fmu_changes]
        return "\n".join(lines)


def _fmu_changes(res, fmus: Mapping) -> list[str]:
    experiment = getattr(res, "experiment", None)
    if experiment is None:
        return []
    changes = []
    for spec in experiment.components:
        then = fmus.get(spec.name)
        if then is None:
            changes.append(f"component {spec.name!r} is not in the reference")
            continue
        now = fmu_identity(spec.fmu)
        if now["guid"] != then.get("guid"):
            changes.append(f"{spec.name}: FMU GUID {then.get('guid')} -> {now['guid']} ({then.get('file')} -> "
                           f"{now['file']})")
    return changes


def compare(res, folder: Path | str, signals: Iterable[str] | None = None, *, plot_dir: Path | str | None = None,
            **band) -> Comparison:
    """Compare results `res` (a :class:`drc_cosim.api.Run` or :class:`drc_cosim.results.Results`) with the reference in `folder`.

    Parameters
    ----------
    signals : iterable of str, optional
        Signals to compare (default: every signal of the reference).
    plot_dir : path, optional
        Write ``<signal>.png`` here for every signal that leaves its band.
    **band
        ``num``, ``dx``, ``dy`` overriding the reference's band settings.
    """
    from fmpy.cross_check import validate_signal

    ref, meta, fmus = load_reference(folder)
    settings = {**BAND, **meta.get("band", {}), **band}
    _check_band(settings)
    names = _signals(ref, signals)
    units = meta.get("units", {})
    out = Comparison(Path(folder), names, settings, fmu_changes=_fmu_changes(res, fmus))
    t, t_ref = np.asarray(res.time), ref.time
    if len(t) < 2:
        out.problems.append(f"the run has {len(t)} sample(s); nothing to compare")
        return out
    if t[-1] < t_ref[-1] - 1e-9 or t[0] > t_ref[0] + 1e-9:
        out.problems.append(f"the run covers t = {t[0]:g} .. {t[-1]:g} s, the reference {t_ref[0]:g} .. "
                            f"{t_ref[-1]:g} s; compared over the overlap only")
    t_start, t_stop = max(t[0], t_ref[0]), min(t[-1], t_ref[-1])
    for name in names:
        if name not in res:
            out.problems.append(f"{name}: in the reference but not recorded by this run")
            continue
        y, y_ref = np.asarray(res[name], dtype=float), ref[name]
        with warnings.catch_warnings():  # FMPy 0.3.32 imports scipy.ndimage.filters, deprecated in SciPy 1.12
            warnings.simplefilter("ignore", DeprecationWarning)
            t_band, y_min, y_max, i_out = validate_signal(t, y, t_ref, y_ref, t_start, t_stop, **settings)
        if not np.any(i_out):
            continue
        # the band at the run's samples, as validate_signal itself interpolates it
        lo, hi = np.interp(t, t_band, y_min), np.interp(t, t_band, y_max)
        excess = np.where(i_out, np.maximum(lo - y, y - hi), 0.0)
        k = int(np.argmax(excess))
        violation = Violation(name, units.get(name, ""), float(t[np.flatnonzero(i_out)[0]]), float(t[k]), float(y[k]),
                              float(lo[k]), float(hi[k]), float(excess[k]), int(np.count_nonzero(i_out)))
        if plot_dir is not None:
            violation.plot = plot_band(violation, t, y, t_ref, y_ref, t_band, y_min, y_max, i_out, Path(plot_dir))
        out.violations.append(violation)
    return out


def plot_band(v: Violation, t, y, t_ref, y_ref, t_band, y_min, y_max, i_out, folder: Path) -> Path:
    """PNG of the reference, its band, the new signal and the samples outside; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .display import display_unit

    label, scale = display_unit(v.signal, v.unit)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / (v.signal.replace("/", "_") + ".png")
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    ax.fill_between(t_band, y_min * scale, y_max * scale, color="0.85", label="tolerance band", step=None)
    ax.plot(t_ref, np.asarray(y_ref) * scale, color="0.4", lw=1.0, ls="--", label="reference")
    ax.plot(t, np.asarray(y) * scale, color="C0", lw=1.2, label="this run")
    ax.plot(np.asarray(t)[i_out], np.asarray(y)[i_out] * scale, ".", color="C3", ms=3,
            label=f"outside ({v.samples} samples)")
    ax.axvline(v.worst_time, color="C3", lw=0.8, alpha=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{v.signal} [{label}]" if label else v.signal)
    ax.set_title(f"{v.signal}: {quantity(v.excess, v.signal, v.unit)} outside the band at t = {v.worst_time:.4g} s",
                 fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- command line: drc-cosim reference {record,compare} -----------------------------------------
