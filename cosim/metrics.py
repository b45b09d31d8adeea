"""Metrics of a rest-to-rest run (DESIGN.md section 5), pure functions on sampled signals.

Definitions (t [s] increasing; signals sampled on t):

- **dynamic strain** = gauge strain - eps_static(q), the static gravity strain at the
  current crank angle (tabulated from the plant model on a q grid and interpolated), so
  what remains is vibration and inertial bending.
- **peak / RMS dynamic strain** per gauge: max |.| over the whole record; RMS over the
  record from the start of the planned motion (``t >= t_start``) to its end, so the rest
  before the motion does not dilute it.
- **residual vibration**: peak |dynamic strain| from the time the delayed reference
  q_ref* reached its target (stays within ``reach_tol`` of ``q_end``) to the end.
- **rise time**: 10-90 % of the move ``q_start -> q_end``, first crossings, linearly
  interpolated between samples.
- **settling time**: from ``t_start`` until |q - q_end| stays within ``band`` to the end of
  the record; default band 1e-3 rad (0.14 % of the paper's 0.7 rad move, about 13 counts
  of the 80000-count encoder). NaN when the record ends outside the band.
- **final position error**: q - q_end at the last sample [rad].
- **peak tau**: max |tau| [s].
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

DEFAULT_BAND = 1e-3
"""Settling band on the crank angle [rad]."""

DEFAULT_REACH_TOL = 1e-6
"""|q_ref* - q_end| below which the delayed reference counts as arrived [rad]."""


def _arrays(t, *signals):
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
    t, (x,) = _arrays(t, x)
    keep = t >= t_from
    t, x = t[keep], x[keep]
    if t.size < 2:
        return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")
    return float(np.sqrt(np.trapezoid(x ** 2, t) / (t[-1] - t[0])))


def crossing_time(t, x, level: float, rising: bool = True) -> float:
    """First time x crosses `level` (upward if `rising`), linearly interpolated; NaN if never."""
    t, (x,) = _arrays(t, x)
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
    t, (x,) = _arrays(t, x)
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
    t, (x,) = _arrays(t, x)
    keep = t >= t_from
    return float(np.max(np.abs(x[keep]))) if np.any(keep) else float("nan")


def run_metrics(t, q, q_ref, tau, gauges: Mapping[str, tuple], *, q_start: float, q_end: float,
                t_start: float, torque=None, band: float = DEFAULT_BAND,
                reach_tol: float = DEFAULT_REACH_TOL) -> dict:
    """Every metric of one run as a flat dict.

    Parameters
    ----------
    t, q, q_ref, tau : arrays
        Time [s], crank angle [rad], delayed reference q_ref* [rad], delay tau [s].
    gauges : mapping name -> (strain, q_grid, eps_static_grid)
        Measured strain [1] and the static strain table of that gauge.
    q_start, q_end, t_start : float
        The planned move [rad] and its start [s].
    torque : array, optional
        Motor torque [N m]; adds its peak.
    """
    t, (q, q_ref, tau) = _arrays(t, q, q_ref, tau)
    t_arrived = settle_instant(t, q_ref, q_end, reach_tol)
    out = {"rise_time": rise_time(t, q, q_start, q_end),
           "settling_time": settling_time(t, q, q_end, t_start, band),
           "final_error": float(q[-1] - q_end),
           "peak_tau": peak_abs(tau),
           "reference_arrival": t_arrived}
    if torque is not None:
        out["peak_torque"] = peak_abs(torque)
    for name, (strain, q_grid, eps_grid) in gauges.items():
        dyn = dynamic_strain(strain, q, q_grid, eps_grid)
        out[f"peak_{name}"] = peak_abs(dyn)
        out[f"rms_{name}"] = rms(t, dyn, t_start)
        out[f"residual_{name}"] = residual_peak(t, dyn, t_arrived)
    return out
