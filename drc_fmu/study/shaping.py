"""Robust input shapers, the study's strongest open-loop baselines: designed over a band of modes.

`drc_fmu.control.shapers` designs ZV, ZVD and EI on ONE mode (the nominal closed-loop first mode at
the paper's posture, 0.35 rad). A careful engineer who knows the model is uncertain designs over the
band of modes the move can meet instead. This module gives the study those shapers:

- the **band** (:func:`mode_band`): the closed-loop first mode (linearized plant + servo,
  `drc_fmu.control.shapers.closed_loop_first_mode`) at the start, middle and end postures of the
  move, on the nominal model and on the corners of the declared model-error band
  (`MODEL_BAND`: EI x0.8 and x1.2, payload 0.352 kg at C). Every acceleration change of the plan
  excites the mode at the posture where it happens, so the whole path counts, not only 0.35 rad.
  On the paper's move: nominal 43.7-48.9 rad/s; with the model-error band 34.3-52.9 rad/s;
- **ZVD, EI and two-hump EI at the band's centre** (geometric mean of its ends), the classical
  robust shapers (Singer and Seering 1990; Singhose, Seering and Singer 1994). The two-hump EI uses
  the closed form of the undamped design (times 0, T/2, T, 3T/2; Singhose et al. 1997); at zeta
  0.06 its humps move by a few percent of V, which the band's width dwarfs;
- **SI, specified insensitivity** (:func:`specified_insensitivity`, after Singhose, Derezinski and
  Singer 1996): the shortest positive impulse sequence on the 1 ms sample grid whose residual
  vibration V stays <= `V_TOL` over the whole band, and over a +-3 % band around the second mode
  when `second_mode` is given (a multi-mode shaper: the follower gauge's residual is mostly the
  second mode, ~209 rad/s, zeta 0.007). For a fixed duration, minimizing max V over a frequency
  grid is a linear program in the amplitudes (|z| <= s written as 16 half-planes, so V is met within
  2 %); the duration is the smallest on the grid whose optimum meets the tolerance (bisection).

Choice: positive amplitudes only (a shaped reference never overshoots the planned path), impulse
times on the reference's 1 ms grid (what the planner can realise exactly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from drc_fmu.control.shapers import Shaper, residual_vibration, zvd as _zvd, ei as _ei

V_TOL = 0.05
"""Residual vibration tolerance of the robust designs [1] (Singhose's usual 5 %)."""
MODEL_BAND = ({"ei_scale": 0.8}, {"ei_scale": 1.2}, {"payload_mass": 0.352})
"""Corners of the model error a robust design covers (with the nominal model): the study's +-20 %
(`drc_fmu.study.conditions.PAYLOAD_20` is the payload that lowers the mode by 20 %)."""
SECOND_MODE_WIDTH = 0.03
"""Half-width of the band kept around the second mode by the multi-mode SI shaper [1]."""
_DIRECTIONS = 16


@dataclass(frozen=True)
class ModeBand:
    """A band of first-mode frequencies and the damping the design assumes.

    Attributes
    ----------
    omega_lo, omega_hi : float
        Ends of the band [rad/s].
    zeta : float
        Damping ratio used in the design [1] (the nominal mode's at the band centre's posture).
    second : tuple of (omega [rad/s], zeta [1]) or None
        The second closed-loop mode (nominal, end posture), for multi-mode designs.
    """

    omega_lo: float
    omega_hi: float
    zeta: float
    second: tuple | None = None

    @property
    def centre(self) -> float:
        """Geometric mean of the ends [rad/s]: the band is symmetric in log frequency around it."""
        return math.sqrt(self.omega_lo * self.omega_hi)

    @property
    def half_width(self) -> float:
        """Relative half-width (hi - lo) / (hi + lo) [1]."""
        return (self.omega_hi - self.omega_lo) / (self.omega_hi + self.omega_lo)


def _modes(q, corner):
    from dataclasses import replace

    from drc_fmu.control.shapers import closed_loop_first_mode
    from drc_fmu.mechanics.fourbar import FourBarParams

    base = FourBarParams()
    params = replace(base, EI=base.EI * corner.get("ei_scale", 1.0),
                     payload_mass=base.payload_mass + corner.get("payload_mass", 0.0))
    return closed_loop_first_mode(params, None, q)


def second_mode(q: float) -> tuple[float, float]:
    """(omega [rad/s], zeta [1]) of the nominal closed loop's second elastic mode at posture q [rad]."""
    from drc_fmu.mechanics.fourbar import FourBar
    from drc_fmu.plant.servo import ServoGains, closed_loop_eigenvalues

    eig = closed_loop_eigenvalues(FourBar().linearize(q), ServoGains())
    modes = sorted((abs(z), -z.real / abs(z)) for z in eig if z.imag > 1e-9 and -z.real / abs(z) < 0.5)
    if len(modes) < 2:
        raise ValueError("the closed loop has fewer than two lightly damped modes")
    return float(modes[1][0]), float(modes[1][1])


@lru_cache(maxsize=None)
def mode_band(q_start: float, q_end: float, model_error: bool = True) -> ModeBand:
    """The first-mode band over the path [q_start, q_end] [rad] (start, middle, end postures).

    ``model_error=True`` adds the corners of `MODEL_BAND`; False: the nominal model only (the path's
    own mode range). The design damping is the nominal mode's at mid-path; `second` the nominal
    second mode at the end posture.
    """
    postures = (q_start, 0.5 * (q_start + q_end), q_end)
    corners = ({},) + (MODEL_BAND if model_error else ())
    omegas = [_modes(q, c)[0] for q in postures for c in corners]
    zeta = _modes(postures[1], {})[1]
    return ModeBand(float(min(omegas)), float(max(omegas)), float(zeta), second_mode(q_end))


def two_hump_ei(omega: float, zeta: float, v_tol: float = V_TOL) -> Shaper:
    """Two-hump extra-insensitive shaper at omega [rad/s] (closed form of the undamped design).

    Amplitudes A1 = A4 = (3 X^2 + 2 X + 3 V^2) / (16 X), A2 = A3 = 1/2 - A1 with
    X = (V^2 (sqrt(1 - V^2) + 1))^(1/3), at 0, T/2, T, 3T/2 of the damped period T. The damping
    only sets the period here (see the module docstring).
    """
    if not 0.0 < v_tol < 0.25:
        raise ValueError(f"v_tol = {v_tol!r} is outside the allowed range (0, 0.25)")
    if not 0.0 <= zeta < 1.0:
        raise ValueError(f"zeta = {zeta!r} is outside the allowed range [0, 1)")
    x = (v_tol ** 2 * (math.sqrt(1.0 - v_tol ** 2) + 1.0)) ** (1.0 / 3.0)
    a1 = (3.0 * x * x + 2.0 * x + 3.0 * v_tol ** 2) / (16.0 * x)
    period = 2.0 * math.pi / (omega * math.sqrt(1.0 - zeta * zeta))
    return Shaper("ei2", (a1, 0.5 - a1, 0.5 - a1, a1), tuple(k * period / 2.0 for k in range(4)))


def _worst(amplitudes, times, omegas, zetas) -> float:
    t = np.asarray(times)
    a = np.asarray(amplitudes)
    wd = omegas * np.sqrt(1.0 - zetas ** 2)
    growth = np.exp(np.outer(zetas * omegas, t - t[-1]))
    z = (a * growth * np.exp(1j * np.outer(wd, t))).sum(axis=1)
    return float(np.abs(z).max())


def _grid(band: ModeBand, with_second: bool):
    w1 = np.geomspace(band.omega_lo, band.omega_hi, 48)
    omegas, zetas = [w1], [np.full(w1.size, band.zeta)]
    if with_second and band.second is not None:
        w2, z2 = band.second
        w = np.linspace(w2 * (1 - SECOND_MODE_WIDTH), w2 * (1 + SECOND_MODE_WIDTH), 9)
        omegas.append(w)
        zetas.append(np.full(w.size, z2))
    return np.concatenate(omegas), np.concatenate(zetas)


def _minimax(n: int, dt: float, omegas, zetas):
    """Amplitudes on t_j = j dt, j = 0..n, minimizing max V over the grid; (amplitudes, V_max)."""
    from scipy.optimize import linprog

    t = np.arange(n + 1) * dt
    wd = omegas * np.sqrt(1.0 - zetas ** 2)
    growth = np.exp(np.outer(zetas * omegas, t - t[-1]))
    re, im = growth * np.cos(np.outer(wd, t)), growth * np.sin(np.outer(wd, t))
    theta = np.arange(_DIRECTIONS) * (2.0 * math.pi / _DIRECTIONS)
    rows = (np.cos(theta)[:, None, None] * re[None] + np.sin(theta)[:, None, None] * im[None]).reshape(-1, n + 1)
    a_ub = np.hstack([rows, -np.ones((rows.shape[0], 1))])
    cost = np.zeros(n + 2)
    cost[-1] = 1.0
    a_eq = np.zeros((1, n + 2))
    a_eq[0, :-1] = 1.0
    res = linprog(cost, A_ub=a_ub, b_ub=np.zeros(rows.shape[0]), A_eq=a_eq, b_eq=[1.0],
                  bounds=[(0.0, None)] * (n + 1) + [(0.0, None)], method="highs")
    if not res.success:
        raise ValueError(f"SI shaper: the linear program failed ({res.message})")
    a = np.where(res.x[:-1] > 1e-9, res.x[:-1], 0.0)
    a /= a.sum()
    return a, _worst(a, t, omegas, zetas)


@lru_cache(maxsize=None)
def specified_insensitivity(band: ModeBand, v_tol: float = V_TOL, dt: float = 1e-3,
                            with_second: bool = False) -> Shaper:
    """Shortest positive shaper on the `dt` grid with V <= `v_tol` over `band` (module docstring).

    Raises
    ------
    ValueError
        If no duration up to three periods of the band's lowest mode meets the tolerance.
    """
    if not 0.0 < v_tol < 1.0:
        raise ValueError(f"v_tol = {v_tol!r} is outside the allowed range (0, 1)")
    omegas, zetas = _grid(band, with_second)
    hi = int(math.ceil(3.0 * 2.0 * math.pi / band.omega_lo / dt))
    a, v = _minimax(hi, dt, omegas, zetas)
    if v > v_tol:
        raise ValueError(f"SI shaper: V = {v:.3f} > v_tol = {v_tol} over {band} even at {hi * dt:.3f} s")
    lo = 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        a_mid, v_mid = _minimax(mid, dt, omegas, zetas)
        if v_mid <= v_tol:
            hi, a = mid, a_mid
        else:
            lo = mid
    t = np.arange(hi + 1) * dt
    keep = a > 0.0
    return Shaper("si2" if with_second else "si", tuple(float(x) for x in a[keep]),
                  tuple(float(x) for x in t[keep] - t[keep][0]))


def band_vibration(shaper: Shaper, band: ModeBand) -> float:
    """Largest residual vibration V of `shaper` over the band's first-mode grid [1]."""
    w = np.geomspace(band.omega_lo, band.omega_hi, 97)
    return float(np.max(residual_vibration(shaper, w, band.zeta)))


ROBUST = ("zvd-band", "ei-band", "ei2-band", "si-band", "si2-band")
"""The robust shapers of the study, by family name (designed on `mode_band(..., model_error=True)`)."""


def robust_shaper(name: str, q_start: float, q_end: float) -> Shaper:
    """Robust shaper `name` (one of `ROBUST`) for the move q_start -> q_end [rad]."""
    band = mode_band(float(q_start), float(q_end), True)
    if name == "zvd-band":
        return _zvd(band.centre, band.zeta)
    if name == "ei-band":
        return _ei(band.centre, band.zeta)
    if name == "ei2-band":
        return two_hump_ei(band.centre, band.zeta)
    if name == "si-band":
        return specified_insensitivity(band)
    if name == "si2-band":
        return specified_insensitivity(band, with_second=True)
    raise ValueError(f"robust shaper = {name!r} must be one of {', '.join(ROBUST)}")
