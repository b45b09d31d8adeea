"""Residual vibration over a window: RMS, peak and decay rate (log decrement).

The study judges the vibration a method leaves by the dynamic strain (gauge strain minus the static
gravity strain at the measured angle, `drc_cosim.metrics.dynamic_strain`) over ONE window per
condition for every method (`drc_fmu.study.runner`):

- **RMS** (time-weighted, trapezoidal rule) and **peak** |dynamic strain| over the window. The RMS
  is the goal's figure: a peak picks one sample of a decaying oscillation and is noisy in T;
- **decay rate** sigma [1/s]: the window is cut into blocks one first-mode period long, the RMS of
  each block is taken, and sigma is minus the least-squares slope of ln(RMS) against the block
  centres. A linear mode decays as exp(-sigma t) with sigma = zeta omega, so the **log decrement**
  delta = sigma x period (per period of the first mode) and delta / (2 pi) is the equivalent
  damping ratio. Block RMS (not peak picking) makes it insensitive to a second mode riding on the
  first; where two modes decay at different rates it is their energy-weighted mix, and it is NaN
  when fewer than `MIN_BLOCKS` blocks carry signal above `FLOOR`.
"""

from __future__ import annotations

import math

import numpy as np

MIN_BLOCKS = 3
"""Fewest period blocks a decay-rate fit uses."""
FLOOR = 1e-10
"""RMS [1] below which a block is numerical silence and left out of the decay fit."""


def window(t, x, start: float, end: float | None = None):
    """(t, x) restricted to start <= t <= end (end default: the record's end)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    keep = t >= start - 1e-12
    if end is not None:
        keep &= t <= end + 1e-12
    return t[keep], x[keep]


def rms(t, x) -> float:
    """Time-weighted RMS [units of x] (trapezoidal rule); NaN for fewer than two samples."""
    if t.size < 2:
        return float("nan")
    return float(math.sqrt(np.trapezoid(x * x, t) / (t[-1] - t[0])))


def decay_rate(t, x, period: float) -> float:
    """sigma [1/s] of exp(-sigma t) fitted to the per-period RMS of x (module docstring); NaN if too short."""
    if not period > 0:
        raise ValueError(f"period = {period!r} s must be > 0")
    if t.size < 2:
        return float("nan")
    n = int((t[-1] - t[0]) / period)
    centres, levels = [], []
    for k in range(n):
        a = t[0] + k * period
        tb, xb = window(t, x, a, a + period)
        r = rms(tb, xb)
        if math.isfinite(r) and r > FLOOR:
            centres.append(a + 0.5 * period)
            levels.append(math.log(r))
    if len(centres) < MIN_BLOCKS:
        return float("nan")
    slope = np.polyfit(np.asarray(centres), np.asarray(levels), 1)[0]
    return float(-slope)


def residual_metrics(t, dyn, start: float, period: float, end: float | None = None) -> dict:
    """``{"rms", "peak", "decay", "logdec"}`` of dynamic strain `dyn` over [start, end] (module docstring)."""
    tw, xw = window(t, dyn, start, end)
    if tw.size < 2:
        nan = float("nan")
        return {"rms": nan, "peak": nan, "decay": nan, "logdec": nan}
    sigma = decay_rate(tw, xw, period)
    return {"rms": rms(tw, xw), "peak": float(np.max(np.abs(xw))), "decay": sigma, "logdec": sigma * period}
