"""Metrics of a rest-to-rest run (docs/design.md §5), pure functions on sampled signals.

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

Honest comparison metrics (:func:`comparison_metrics`, docs/comparison.md)
-------------------------------------------------------------------------
The per-run residual above starts at *that run's own* arrival of q_ref*, so a
run that arrives later is judged over a later, quieter window: it flatters
slow runs (on the paper's move DRC "b" measured from its own arrival cuts the
crank residual by 51 %, over the common window by 27 %; "a" goes from -58 %
to +29 %, docs/reproduction.md). For a comparison:

- **arrival**: the instant from which |q - q_end| <= ``band`` (1 mrad) to the
  end of the record (the crank, not the reference, so every method, open-loop
  or feedback, is timed alike) [s].
- **added time** = arrival - planned end ``t_start + t_motion`` [s]: what the
  method costs in motion time over the plan, including the servo lag that the
  inner loop alone already has.
- **common residual** (``residual_common_<gauge>``, ``residual_rms_common_<gauge>``):
  peak and RMS |dynamic strain| over ONE window for every run compared, from
  ``window_start`` to the end of the shortest record. Default window start:
  the latest arrival among the runs compared, i.e. the earliest instant at
  which every run is at rest in the band, so no run's window contains
  another run's motion and no run is judged over a quieter, later stretch.
  A sweep that compares hundreds of runs passes a fixed ``window_start`` =
  planned end + the largest added time it admits (the same rule: every run
  that counts has arrived by then).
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
    t, (dyn,) = _arrays(t, dyn)
    keep = (t >= window_start) & (t <= window_end + 1e-12)
    if np.count_nonzero(keep) < 2:
        return float("nan"), float("nan")
    return peak_abs(dyn[keep]), rms(t[keep], dyn[keep])


def comparison_metrics(runs, *, q_start: float, q_end: float, t_start: float, t_motion: float,
                       band: float = DEFAULT_BAND, reach_tol: float = DEFAULT_REACH_TOL,
                       window_start: float | None = None) -> list[dict]:
    """Metrics of every run of a comparison, with the residual over ONE common window.

    Parameters
    ----------
    runs : sequence of mapping
        Per run the arguments of :func:`run_metrics`: ``t``, ``q``, ``q_ref``, ``tau``,
        ``gauges`` (name -> (strain, q_grid, eps_static_grid)) and optionally ``torque``.
        Other keys are ignored.
    q_start, q_end : float
        The planned move [rad].
    t_start, t_motion : float
        Planned start and duration [s]; the planned end is their sum.
    band : float
        Arrival band on the crank angle [rad].
    window_start : float, optional
        Start of the common residual window [s]; default :func:`common_window_start` of
        the runs' arrivals. The window ends at the end of the shortest record.

    Returns
    -------
    list of dict
        Per run, :func:`run_metrics` (the per-run definitions, kept for the record) plus
        ``arrival`` [s], ``added_time`` [s], ``window_start``, ``window_end`` [s] and per
        gauge ``residual_common_<g>`` and ``residual_rms_common_<g>`` [1].
    """
    t_end = t_start + t_motion
    rows, dyns = [], []
    for run in runs:
        row = run_metrics(run["t"], run["q"], run["q_ref"], run["tau"], run["gauges"], q_start=q_start,
                          q_end=q_end, t_start=t_start, torque=run.get("torque"), band=band,
                          reach_tol=reach_tol)
        row["arrival"] = arrival_time(run["t"], run["q"], q_end, band)
        row["added_time"] = row["arrival"] - t_end
        rows.append(row)
        dyns.append({g: dynamic_strain(s, run["q"], qg, eg) for g, (s, qg, eg) in run["gauges"].items()})
    start = common_window_start(r["arrival"] for r in rows) if window_start is None else float(window_start)
    end = min(float(np.asarray(run["t"], dtype=float)[-1]) for run in runs)
    if not start < end:
        raise ValueError(f"common residual window [{start}, {end}] s is empty: "
                         "the runs must be recorded past the window start")
    for run, row, dyn in zip(runs, rows, dyns):
        row["window_start"], row["window_end"] = start, end
        for g, x in dyn.items():
            row[f"residual_common_{g}"], row[f"residual_rms_common_{g}"] = window_metrics(run["t"], x, start, end)
    return rows
