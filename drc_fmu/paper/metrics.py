"""Metrics of a rest-to-rest run of the four-bar experiment (docs/design.md §5), on `drc_cosim.metrics`.

Definitions (t [s] increasing; signals sampled on t):

- **dynamic strain** = gauge strain - eps_static(q), the static gravity strain at the
  current crank angle (tabulated from the plant model on a q grid and interpolated), so
  what remains is vibration and inertial bending.
- **peak / RMS dynamic strain** per gauge: max |.| over the whole record; RMS over the
  record from the start of the planned motion (``t >= t_start``) to its end, so the rest
  before the motion does not dilute it.
- **residual vibration**: peak |dynamic strain| from the time the delayed reference
  q_ref* reached its target (stays within ``reach_tol`` of ``q_end``) to the end.
- **rise time**: 10-90 % of the move ``q_start -> q_end``.
- **settling time**: from ``t_start`` until |q - q_end| stays within ``band`` to the end of
  the record (default 1 mrad); NaN when the record ends outside the band.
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

from drc_cosim.metrics import (DEFAULT_BAND, DEFAULT_REACH_TOL, as_arrays, arrival_time, common_window_start,
                               dynamic_strain, peak_abs, residual_peak, rise_time, rms, settle_instant,
                               settling_time, window_metrics)

__all__ = ["run_metrics", "comparison_metrics"]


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
    t, (q, q_ref, tau) = as_arrays(t, q, q_ref, tau)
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
