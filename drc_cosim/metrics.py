"""Metrics of sampled signals, pure functions of numpy arrays (t [s] increasing; signals on t).

- **quasi-static part**: :func:`static_strain` interpolates a tabulated function of a
  coordinate (a gauge's static gravity strain against the crank angle, from the plant model);
  :func:`dynamic_strain` is a signal minus it, so what remains is vibration and inertial bending.
- **peak** |x| and **RMS** over ``t >= t_from``; **residual peak** after an instant.
- **rise time**: 10-90 % of a move ``q_start -> q_end``, first crossings, linearly
  interpolated between samples; :func:`crossing_time` for one level.
- **settle instant**: the instant from which |x - target| stays within ``band`` to the end of
  the record; **settling time** from a start instant; NaN when the record ends outside the
  band. Default band 1e-3 (1 mrad on a crank angle: 0.14 % of a 0.7 rad move, about 13
  counts of an 80000-count encoder).
- **arrival** (:func:`arrival_time`) of a coordinate in the band and the **added time** over
  a planned end; for a comparison of several runs, :func:`common_window_start` (the latest
  arrival: the earliest instant at which every run is at rest) and :func:`window_metrics`
  (peak and RMS over ONE window for every run, so no run is judged over a later, quieter
  stretch than another).

A run summary for a particular experiment (which signals, which windows) is built on these
by the application that knows the experiment.
"""

from __future__ import annotations

import numpy as np

DEFAULT_BAND = 1e-3
"""Settling band on the crank angle [rad]."""

DEFAULT_REACH_TOL = 1e-6
"""|q_ref* - q_end| below which the delayed reference counts as arrived [rad]."""


def as_arrays(t, *signals):
    """``(t, [signals...])`` as float arrays: t non-empty, 1-D, strictly increasing; each signal of its shape."""
    t = np.asarray(t, dtype=float)
    out = [np.asarray(s, dtype=float) for s in signals]
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t must be a non-empty 1-D array, got shape {t.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    for s in out:
        if s.shape != t.shape:
            raise ValueError(f"signals must have the shape of t {t.shape}, got {s.shape}")
    return t, out


def static_strain(q, q_grid, eps_grid) -> np.ndarray:
    """eps_static(q) [1] by linear interpolation of a table on an increasing q grid [rad].

    Outside the grid the end values are held; keep the grid a little wider than the motion.
    """
    q_grid = np.asarray(q_grid, dtype=float)
    if q_grid.ndim != 1 or q_grid.size < 2 or np.any(np.diff(q_grid) <= 0):
        raise ValueError("q_grid must be a strictly increasing 1-D array of >= 2 angles [rad]")
    return np.interp(np.asarray(q, dtype=float), q_grid, np.asarray(eps_grid, dtype=float))


def dynamic_strain(strain, q, q_grid, eps_grid) -> np.ndarray:
    """Gauge strain minus the static gravity strain at the current crank angle [1]."""
    return np.asarray(strain, dtype=float) - static_strain(q, q_grid, eps_grid)


def peak_abs(x) -> float:
    """max |x|."""
    return float(np.max(np.abs(np.asarray(x, dtype=float))))


def rms(t, x, t_from: float = -np.inf) -> float:
    """Time-weighted RMS of x over ``t >= t_from`` (trapezoidal rule; plain RMS if one sample)."""
    t, (x,) = as_arrays(t, x)
    keep = t >= t_from
    t, x = t[keep], x[keep]
    if t.size < 2:
        return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")
    return float(np.sqrt(np.trapezoid(x ** 2, t) / (t[-1] - t[0])))


def crossing_time(t, x, level: float, rising: bool = True) -> float:
    """First time x crosses `level` (upward if `rising`), linearly interpolated; NaN if never."""
    t, (x,) = as_arrays(t, x)
    d = x - level if rising else level - x
    if d[0] >= 0:
        return float(t[0])
    idx = np.flatnonzero(d >= 0)
    if idx.size == 0:
        return float("nan")
    i = idx[0]
    frac = -d[i - 1] / (d[i] - d[i - 1])
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def rise_time(t, q, q_start: float, q_end: float, low: float = 0.1, high: float = 0.9) -> float:
    """Time from `low` to `high` fraction of the move q_start -> q_end [s]; NaN if not reached."""
    if q_end == q_start:
        raise ValueError("q_end must differ from q_start for a rise time")
    if not 0.0 <= low < high <= 1.0:
        raise ValueError(f"need 0 <= low < high <= 1, got low = {low}, high = {high}")
    rising = q_end > q_start
    t_lo = crossing_time(t, q, q_start + low * (q_end - q_start), rising)
    t_hi = crossing_time(t, q, q_start + high * (q_end - q_start), rising)
    return t_hi - t_lo


def settle_instant(t, x, target: float, band: float) -> float:
    """Earliest time after which |x - target| <= band to the end of the record; NaN if it ends outside.

    Between the last sample outside and the next one inside, the instant is interpolated
    linearly on |x - target| = band.
    """
    if not band > 0:
        raise ValueError(f"band must be > 0, got {band!r}")
    t, (x,) = as_arrays(t, x)
    err = np.abs(x - target)
    outside = np.flatnonzero(err > band)
    if outside.size == 0:
        return float(t[0])
    i = outside[-1]
    if i == t.size - 1:
        return float("nan")
    frac = (err[i] - band) / (err[i] - err[i + 1])
    return float(t[i] + frac * (t[i + 1] - t[i]))


def settling_time(t, q, q_end: float, t_start: float, band: float = DEFAULT_BAND) -> float:
    """Time from the motion start `t_start` until q stays within `band` of q_end [s]."""
    return settle_instant(t, q, q_end, band) - t_start


def residual_peak(t, x, t_from: float) -> float:
    """Peak |x| over ``t >= t_from``; NaN when t_from is NaN or after the record."""
    t, (x,) = as_arrays(t, x)
    keep = t >= t_from
    return float(np.max(np.abs(x[keep]))) if np.any(keep) else float("nan")


# -- honest comparison metrics ---------------------------------------------------------------

def arrival_time(t, q, q_end: float, band: float = DEFAULT_BAND) -> float:
    """Instant from which |q - q_end| <= `band` to the end of the record [s]; NaN if it ends outside."""
    return settle_instant(t, q, q_end, band)


def added_time(t, q, q_end: float, t_end: float, band: float = DEFAULT_BAND) -> float:
    """Arrival of the crank in the `band` [rad] minus the planned end of the motion `t_end` [s]."""
    return arrival_time(t, q, q_end, band) - t_end


def common_window_start(arrivals) -> float:
    """Start of the common residual window: the latest of the runs' arrivals [s].

    Raises
    ------
    ValueError
        If a run never arrived (NaN): no common window exists.
    """
    arrivals = np.asarray(list(arrivals), dtype=float)
    if arrivals.size == 0:
        raise ValueError("no runs to compare")
    if np.any(np.isnan(arrivals)):
        bad = np.flatnonzero(np.isnan(arrivals)).tolist()
        raise ValueError(f"runs {bad} never settle in the band, so no common residual window exists; "
                         "pass window_start explicitly or run longer")
    return float(arrivals.max())


def window_metrics(t, dyn, window_start: float, window_end: float) -> tuple[float, float]:
    """(peak |dyn|, RMS dyn) over window_start <= t <= window_end; NaN if the window is empty."""
    t, (dyn,) = as_arrays(t, dyn)
    keep = (t >= window_start) & (t <= window_end + 1e-12)
    if np.count_nonzero(keep) < 2:
        return float("nan"), float("nan")
    return peak_abs(dyn[keep]), rms(t[keep], dyn[keep])
