"""Assertions for co-simulation tests, with messages an engineer can act on.

Each helper raises ``AssertionError`` whose message names the signal, the value and the
limit in the signal's display unit (strains in µε, :mod:`drc_cosim.display`), the time it
happened, and the path of a plot of the signal against the limit or the reference band::

    plant.strain_follower peak 12.3 µε > limit 10 µε at t = 1.07 s; plot: .../plant.strain_follower-peak.png

Limits are given in `unit` (default: the FMU's SI unit), e.g.
``assert_peak_below(run, "plant.strain_follower", 10, unit="µε")``. Plots go to the folder
set by :func:`set_artifact_dir` (the pytest plugin sets it to ``--cosim-artifacts``), else
to a fresh temporary folder.

The helpers take any results with ``time``, ``[name]`` and optionally ``units`` (a
:class:`drc_cosim.api.Run`, or :class:`drc_cosim.results.Results` read from a CSV).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from . import metrics
from .display import display_unit, parse_unit, quantity

__all__ = ["assert_completed", "assert_peak_below", "assert_settles", "assert_within_reference",
           "set_artifact_dir", "artifact_dir"]

_ARTIFACTS: list[Path] = []


def set_artifact_dir(folder: Path | str | None) -> None:
    """Where the helpers write their plots (None: a temporary folder made on first use)."""
    _ARTIFACTS[:] = [] if folder is None else [Path(folder)]


def artifact_dir() -> Path:
    """The folder plots are written to (created)."""
    if not _ARTIFACTS:
        _ARTIFACTS.append(Path(tempfile.mkdtemp(prefix="cosim-artifacts-")))
    _ARTIFACTS[0].mkdir(parents=True, exist_ok=True)
    return _ARTIFACTS[0]


def _name(res) -> str:
    return getattr(res, "name", None) or "run"


def _unit(res, signal: str) -> str:
    return (getattr(res, "units", None) or {}).get(signal, "")


def _si(value: float, unit: str | None) -> float:
    return float(value) if unit is None else float(value) * parse_unit(unit)


def _window(res, signal: str, t_from, t_to):
    t, x = np.asarray(res.time, dtype=float), np.asarray(res[signal], dtype=float)
    keep = np.ones_like(t, dtype=bool)
    if t_from is not None:
        keep &= t >= t_from
    if t_to is not None:
        keep &= t <= t_to
    if not np.any(keep):
        raise AssertionError(f"{signal}: no samples in t = {t_from} .. {t_to} s (the run covers "
                             f"{t[0]:g} .. {t[-1]:g} s)")
    return t, x, keep


def _plot(res, signal: str, tag: str, draw, ylabel: str | None = None) -> Path:
    """A PNG of `signal` drawn by ``draw(ax, scale) -> title``; its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label, scale = display_unit(signal, _unit(res, signal))
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    title = draw(ax, scale)
    ax.set_xlabel("t [s]")
    ylabel = ylabel or signal
    ax.set_ylabel(f"{ylabel} [{label}]" if label else ylabel)
    ax.set_title(f"{_name(res)}: {title}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = artifact_dir() / f"{_name(res)}-{signal}-{tag}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def assert_completed(res) -> None:
    """The run reached its stop time (else: where and why it stopped)."""
    __tracebackhide__ = True  # pytest shows the test's line, not this helper's
    if not getattr(res, "completed", True):
        raise AssertionError(f"{_name(res)} did not complete: {res.failure}")


def assert_peak_below(res, signal: str, limit: float, unit: str | None = None, *, t_from: float | None = None,
                      t_to: float | None = None, plot: bool = True) -> float:
    """``max |signal|`` over ``t_from <= t <= t_to`` stays at or below `limit`; returns the peak [SI].

    Parameters
    ----------
    limit : float
        In `unit` ("µε", "mrad", "s", ...; default: the signal's SI unit).
    plot : bool
        Write the plot of a failure (its path ends the message); False for none.
    """
    __tracebackhide__ = True
    assert_completed(res)
    t, x, keep = _window(res, signal, t_from, t_to)
    fmu_unit, bound = _unit(res, signal), _si(limit, unit)
    k = np.flatnonzero(keep)[int(np.argmax(np.abs(x[keep])))]
    peak = float(metrics.peak_abs(x[keep]))
    if peak <= bound:
        return peak
    q = lambda v: quantity(v, signal, fmu_unit)  # noqa: E731
    over = np.flatnonzero(keep & (np.abs(x) > bound))
    span = "" if t_from is None and t_to is None else f" (window t = {t_from or t[0]:g} .. {t_to or t[-1]:g} s)"

    def draw(ax, scale):
        ax.plot(t, x * scale, color="C0", lw=1.2, label=signal)
        ax.axhline(bound * scale, color="C3", lw=0.9, ls="--", label=f"limit ±{q(bound)}")
        ax.axhline(-bound * scale, color="C3", lw=0.9, ls="--")
        ax.plot(t[over], x[over] * scale, ".", color="C3", ms=3, label=f"over the limit ({over.size} samples)")
        ax.plot([t[k]], [x[k] * scale], "o", mfc="none", color="C3")
        return f"peak {q(peak)} > limit {q(bound)} at t = {t[k]:.4g} s"

    where = f"; plot: {_plot(res, signal, 'peak', draw)}" if plot else ""
    raise AssertionError(f"{signal} peak {q(peak)} > limit {q(bound)} at t = {t[k]:.4g} s{span}; over the limit "
                         f"from t = {t[over[0]]:.4g} s to {t[over[-1]]:.4g} s ({over.size} samples){where}")


def assert_settles(res, signal: str, target: float, band: float, within: float, *, t_from: float = 0.0,
                   unit: str | None = None, plot: bool = True) -> float:
    """`signal` enters ``target ± band`` for good no later than `within` seconds after `t_from`.

    `target` and `band` are in `unit` (default: the signal's SI unit), `within` and
    `t_from` in s; `plot` as for :func:`assert_peak_below`. Returns the settling time
    after `t_from` [s].
    """
    __tracebackhide__ = True
    assert_completed(res)
    t, x = np.asarray(res.time, dtype=float), np.asarray(res[signal], dtype=float)
    fmu_unit, goal, width = _unit(res, signal), _si(target, unit), _si(band, unit)
    settle = metrics.settle_instant(t, x, goal, width)
    elapsed = settle - t_from
    if elapsed <= within:
        return elapsed
    q = lambda v: quantity(v, signal, fmu_unit)  # noqa: E731
    err = np.abs(x - goal)
    outside = np.flatnonzero(err > width)
    last = outside[-1]
    band_text = f"{q(goal)} ± {q(width)}"
    if np.isnan(settle):
        what = (f"{signal} never settles in {band_text}: still {q(err[-1])} off at the end (t = {t[-1]:.4g} s), "
                f"limit {within:g} s after t = {t_from:g} s")
    else:
        what = (f"{signal} settles in {band_text} {elapsed:.4g} s after t = {t_from:g} s > limit {within:g} s; "
                f"last outside at t = {t[last]:.4g} s ({q(err[last])} off)")

    def draw(ax, scale):  # the error against the target, zoomed on the band: where it leaves it shows
        ax.plot(t, (x - goal) * scale, color="C0", lw=1.2, label=f"{signal} - {q(goal)}")
        ax.axhspan(-width * scale, width * scale, color="C2", alpha=0.25, label=f"band ± {q(width)}")
        ax.axvline(t_from + within, color="C3", lw=0.9, ls="--", label=f"limit t = {t_from + within:g} s")
        ax.axvline(t[last], color="0.4", lw=0.8, ls=":", label=f"last outside, t = {t[last]:.4g} s")
        ax.set_xlim(t_from, t[-1])
        ax.set_ylim(-6 * width * scale, 6 * width * scale)
        return what.split(";")[0]

    raise AssertionError(what + (f"; plot: {_plot(res, signal, 'settling', draw, f'{signal} - target')}"
                                 if plot else ""))


def assert_within_reference(res, folder: Path | str, signals: Iterable[str] | None = None, *, plot: bool = True,
                            **band) -> None:
    """Every signal of the reference in `folder` (or `signals`) stays in its tolerance band.

    The band is FMPy's cross-check band (:mod:`drc_cosim.reference`); ``num``, ``dx``, ``dy``
    override the reference's settings. The message lists each signal that left the band
    with where and how far, and the plot of each.
    """
    from .reference import compare

    __tracebackhide__ = True
    assert_completed(res)
    plots = artifact_dir() / f"{_name(res)}-vs-reference" if plot else None
    result = compare(res, folder, signals, plot_dir=plots, **band)
    if not result.ok:
        raise AssertionError(str(result))
