"""Strain maps: the part of a gauge's reading that is not vibration, as a function of the posture.

A gauge on a flexible link reads the static gravity strain of the posture, the quasi-static strain
of the planned motion (the links bend under their own inertia while the crank accelerates) and the
vibration on top. A controller that damps vibration must not see the first two: fed raw, the gravity
strain drives the DRC's delay like a slow start and the correction's filter sits at its cap for the
whole move. The dynamic strain is

    y_j = eps_j - s_j(x) - sum_i a_ji(x) qdd_i - sum_i b_ji(x) qd_i^2

with the posture x (the first actuator's angle: the reference q_ref, or a measured angle), the
plan's acceleration qdd = d2q_plan/dl2 and speed qd = beta at l.

**Form.** s, a, b are tables on a uniform grid of N postures over [x_low, x_high] (N = 1: constants,
a linear model's maps), evaluated by linear interpolation and held constant outside the grid. Why
linear on a fine grid rather than a spline or a polynomial: the C law evaluates it in a handful of
operations with the same rounding as Python (bit-identical), it never overshoots between points, and
the interpolation error is h^2/8 max|f''|: for the four-bar on 129 points (h = 0.021 rad) it is far
below a microstrain (`four_bar_maps` reports it; docs/drc.md quotes it).

**Where the maps come from.** For the four-bar, from the mechanism model (`FourBar`): with u' = u'' = 0
the elastic equations M_EE u'' + M_ER q'' = f_e(q, q', u) give the quasi-static deflection

    K(q) u = f_g(q) - M_ER(q) qdd - qd^2 y(q),   f_e(q, q', u) = f_g(q) - qd^2 y(q) - K(q) u,

so the gauge strain rows(q) u splits exactly into s (gravity), a (per unit qdd) and b (per unit
qd^2): `four_bar_maps`. For a mechanism given to ``build-drc`` as a modal model (mass-normalized
modes: u'' + 2 zeta w u' + w^2 u = -M_ER q'', eps = S u), a = -S diag(w^-2) M_ER, b = 0, and the
static strain is what the file gives (default 0): `modal_maps`.

For r > 1 the tables depend on the first actuator's angle only, and the speed term keeps the
diagonal qd_i^2 (no cross products): exact for the linear models above, an approximation otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

DEFAULT_POINTS = 201
"""Grid points of a derived table (the four-bar's: 0.026 rad spacing over its range)."""

RANGE_MARGIN = 0.3
"""Margin [rad] kept from the postures where the linkage stops assembling: near the toggle the
quasi-static strain grows without bound (3.7e-3 per unit qd^2 at 0.07 rad from it)."""


@dataclass(frozen=True, eq=False)
class StrainMaps:
    """Tables of the static and quasi-static strain of each gauge over the first actuator's angle.

    Parameters
    ----------
    x_low, x_high : float
        Grid range [rad] (equal when N = 1). Outside it the tables hold their end values, and a
        plan's end points are required inside it (the model is not valid beyond).
    static : array (N, n)
        Static (gravity) strain s_j [1] at each grid posture.
    accel : array (N, n, r)
        Strain per unit planned acceleration a_ji [1 per rad/s^2].
    speed2 : array (N, n, r)
        Strain per unit planned speed squared b_ji [1 per (rad/s)^2].
    source : str
        Where the maps come from (one line, for the FMU's documentation).
    """

    x_low: float
    x_high: float
    static: np.ndarray
    accel: np.ndarray
    speed2: np.ndarray
    source: str = ""
    _flat: tuple = field(init=False, repr=False)

    def __post_init__(self):
        static = np.array(self.static, dtype=float)
        accel = np.array(self.accel, dtype=float)
        speed2 = np.array(self.speed2, dtype=float)
        if static.ndim != 2 or accel.ndim != 3 or speed2.shape != accel.shape or \
                accel.shape[:2] != static.shape:
            raise ValueError(f"strain maps: static must be (N, n), accel and speed2 (N, n, r); got "
                             f"{static.shape}, {accel.shape}, {speed2.shape}")
        for name, a in (("static", static), ("accel", accel), ("speed2", speed2)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"strain maps: {name} has non-finite entries")
        N = static.shape[0]
        lo, hi = float(self.x_low), float(self.x_high)
        if not (math.isfinite(lo) and math.isfinite(hi)) or (N > 1 and not lo < hi) or (N == 1 and lo > hi):
            raise ValueError(f"strain maps: grid range [{lo!r}, {hi!r}] rad must be finite and increasing "
                             f"for N = {N} points")
        for name, a in (("static", static), ("accel", accel), ("speed2", speed2)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "x_low", lo)
        object.__setattr__(self, "x_high", hi)
        # per grid cell and gauge: (s_i, s_i+1 - s_i, ((a_i, a_i+1 - a_i, b_i, b_i+1 - b_i) per
        # actuator)), plain floats for the per-sample path; N = 1: one cell with zero differences
        cells = []
        for i in range(max(N - 1, 1)):
            k = min(i + 1, N - 1)
            cells.append(tuple(
                (float(static[i, j]), float(static[k, j] - static[i, j]),
                 tuple((float(accel[i, j, a]), float(accel[k, j, a] - accel[i, j, a]),
                        float(speed2[i, j, a]), float(speed2[k, j, a] - speed2[i, j, a]))
                       for a in range(accel.shape[2])))
                for j in range(static.shape[1])))
        object.__setattr__(self, "_flat", tuple(cells))

    @property
    def points(self) -> int:
        """N, the number of grid postures."""
        return self.static.shape[0]

    @property
    def n(self) -> int:
        return self.static.shape[1]

    @property
    def r(self) -> int:
        return self.accel.shape[2]

    @property
    def spacing(self) -> float:
        """Grid spacing [rad] (0 for N = 1)."""
        return 0.0 if self.points == 1 else (self.x_high - self.x_low) / (self.points - 1)

    # ------------------------------------------------------------ evaluation
    def cell(self, x: float) -> tuple[int, float]:
        """(i, f): x sits a fraction f of the way from grid point i to i + 1 (clamped to the grid)."""
        N = self.points
        if N == 1:
            return 0, 0.0
        pos = (x - self.x_low) / (self.x_high - self.x_low) * (N - 1)
        if not pos > 0.0:               # also a NaN posture: the first point
            return 0, 0.0
        if pos >= N - 1:
            return N - 2, 1.0
        i = int(pos)
        return i, pos - i

    def quasi_static(self, x: float, qdd, qd) -> list[float]:
        """s_j(x) + sum_i a_ji(x) qdd_i + b_ji(x) qd_i^2 for each gauge j [1] (the per-sample path).

        Linear interpolation v_i + f (v_i+1 - v_i) in cell i; written operation by operation as
        the C law (drc_correction.c) evaluates it.
        """
        i, f = self.cell(x)
        out = []
        for s0, ds, terms in self._flat[i]:
            v = s0 + f * ds
            for (a0, da, b0, db), acc, vel in zip(terms, qdd, qd):
                v += (a0 + f * da) * acc + (b0 + f * db) * (vel * vel)
            out.append(v)
        return out

    def evaluate(self, x, qdd=0.0, qd=0.0) -> np.ndarray:
        """Vectorized `quasi_static` for r = 1: x, qdd, qd broadcast; returns shape x.shape + (n,)."""
        x, qdd, qd = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, qdd, qd)))
        out = np.empty(x.shape + (self.n,))
        for idx in np.ndindex(x.shape):
            out[idx] = self.quasi_static(float(x[idx]), (float(qdd[idx]),) * self.r, (float(qd[idx]),) * self.r)
        return out

    def contains(self, x: float) -> bool:
        """Whether posture x [rad] is inside the grid range (always true for N = 1)."""
        return self.points == 1 or self.x_low <= x <= self.x_high

    def as_dict(self) -> dict:
        """Plain data (JSON): the inverse of :func:`from_dict`."""
        return {"x_low": self.x_low, "x_high": self.x_high, "static": self.static.tolist(),
                "accel": self.accel.tolist(), "speed2": self.speed2.tolist(), "source": self.source}


def from_dict(data: dict, n: int, r: int, where: str = "strain_maps") -> StrainMaps:
    """`StrainMaps` from plain data (a model file's ``strain_maps``), shapes checked against n, r.

    ``accel`` and ``speed2`` may be given as (N, n) for r = 1; ``speed2`` defaults to zeros and
    ``static`` to zeros; ``x_low``/``x_high`` are required when N > 1.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be an object with static, accel, speed2, x_low, x_high")
    unknown = sorted(set(data) - {"x_low", "x_high", "static", "accel", "speed2", "source"})
    if unknown:
        raise ValueError(f"{where}: unknown keys {', '.join(unknown)}; keys are x_low, x_high, static, "
                         "accel, speed2, source")
    if "accel" not in data:
        raise ValueError(f"{where}.accel (N x n x r strain per unit acceleration) is required")
    try:
        accel = np.asarray(data["accel"], dtype=float)
        if accel.ndim == 2 and r == 1:
            accel = accel[:, :, None]
        N = accel.shape[0] if accel.ndim == 3 else -1
        static = np.asarray(data.get("static", np.zeros((max(N, 1), n))), dtype=float)
        speed2 = np.asarray(data.get("speed2", np.zeros(accel.shape)), dtype=float)
        if speed2.ndim == 2 and r == 1:
            speed2 = speed2[:, :, None]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: entries must be numbers ({exc})") from None
    if accel.shape != (N, n, r) or static.shape != (N, n) or speed2.shape != (N, n, r):
        raise ValueError(f"{where}: static must be N x n = N x {n}, accel and speed2 N x n x r = "
                         f"N x {n} x {r}; got {static.shape}, {accel.shape}, {speed2.shape}")
    if N > 1 and ("x_low" not in data or "x_high" not in data):
        raise ValueError(f"{where}: x_low and x_high [rad] (the grid range) are required for N = {N} points")
    lo = data.get("x_low", 0.0)
    hi = data.get("x_high", lo)
    try:
        return StrainMaps(float(lo), float(hi), static, accel, speed2, str(data.get("source", "model file")))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


# ------------------------------------------------------------------ derivations
def modal_maps(M_ER, omega, S, static=None, source="modal model") -> StrainMaps:
    """Constant maps of a modal model u'' + 2 zeta w u' + w^2 u = -M_ER q'', eps = S u.

    Parameters
    ----------
    M_ER : array (e, r)
        Modal participation of each actuator's acceleration (mass-normalized modes).
    omega : array (e,)
        Natural frequencies [rad/s] with the actuators held.
    S : array (n, e)
        Strain per unit modal coordinate.
    static : array (n,), optional
        Static strain [1] at rest (default 0: a gauge tared at rest, or no gravity).
    """
    M = np.asarray(M_ER, dtype=float)
    M = M[:, None] if M.ndim == 1 else M
    w = np.asarray(omega, dtype=float)
    S = np.asarray(S, dtype=float)
    if np.any(w <= 0.0):
        raise ValueError(f"omega = {w.tolist()!r} rad/s: every natural frequency must be > 0")
    accel = -(S / w ** 2) @ M                                 # (n, r)
    s0 = np.zeros(S.shape[0]) if static is None else np.asarray(static, dtype=float)
    return StrainMaps(0.0, 0.0, s0[None, :], accel[None], np.zeros((1,) + accel.shape), source)


def assembly_range(model, q_from: float = 0.0, step: float = 0.01, limit: float = math.pi) -> tuple[float, float]:
    """Crank angles [rad] around `q_from` where `model` (a `FourBar`) assembles, less `RANGE_MARGIN`."""
    from ..mechanics.kinematics import AssemblyError

    ends = []
    count = int(limit / step)
    for sign in (-1.0, 1.0):
        k = 0                            # integer steps: the ends are round numbers
        while k < count:
            try:
                model.kinematics(q_from + sign * (k + 1) * step)
            except AssemblyError:
                break
            k += 1
        end = q_from + sign * k * step
        ends.append(round(end - sign * RANGE_MARGIN if k < count else end, 9))
    return ends[0], ends[1]


def quasi_static_strain(model, q: float, qdd: float = 0.0, qd: float = 0.0, gauges=(0, 1)) -> np.ndarray:
    """The model's own quasi-static strain at the gauges [1]: u from f_e(q, qd, u) = M_ER qdd, u' = u'' = 0.

    The reference the maps are checked against (and derived from): exact for the model's
    elastic equations with u' = u'' = 0 (`FourBar.evaluate`, `FourBar.tangent`). They are linear
    in u without geometric and curvature stiffening (one solve); with either
    (`FourBarParams.geometric_stiffness`, `FourBarParams.curvature_stiffening`) they are cubic in u
    (`quasi_static_deflection`).
    """
    return model.strains(q, quasi_static_deflection(model, q, qdd, qd))[list(gauges)]


def quasi_static_deflection(model, q: float, qdd: float = 0.0, qd: float = 0.0) -> np.ndarray:
    """Elastic deflection u [m, rad] with f_e(q, qd, u) = M_ER(q) qdd and u' = u'' = 0.

    Linear elasticity (neither geometric nor curvature stiffening) is one solve with K(q). Otherwise
    Newton iterations from the linear deflection with the tangent stiffness of each iterate (a fixed matrix does not do: the follower
    root's rotation is soft enough that a per-mille change of the stiffness moves it by tens of
    per cent), to rounding (`QUASI_STATIC_RTOL`).
    """
    e = model.n_elastic
    zero = np.zeros(e)
    m_gen, f = model.evaluate(q, qd, zero, zero)
    load = m_gen[:e, e] * qdd
    _, kt = model.tangent(q, 0.0, zero, zero)
    u = np.linalg.solve(kt[:e, :e], f[:e] - load)
    if not (model.params.geometric_stiffness or model.params.curvature_stiffening):
        return u
    for _ in range(QUASI_STATIC_MAX_ITER):
        _, f = model.evaluate(q, qd, u, zero)
        _, kt = model.tangent(q, 0.0, u, zero)
        du = np.linalg.solve(kt[:e, :e], f[:e] - load)
        u = u + du
        if np.abs(du).max() <= QUASI_STATIC_RTOL * np.abs(u).max():
            return u
    raise RuntimeError(f"quasi-static deflection at q = {q!r} rad did not converge in "
                       f"{QUASI_STATIC_MAX_ITER} Newton iterations (an axial load near the links' buckling load?)")


def _loaded_sensitivities(model, q: float):
    """All gauges' static strain at q and their strain per unit qdd and per unit qd^2 about it [1].

    The two rates are the loaded structure's (tangent stiffness at the static deflection): exact
    without geometric stiffness, where the strain is linear in the loads, and the first-order terms
    with it (the quasi-static strain of the paper move, 8.7 rad/s^2 and 1.75 rad/s at most, is within
    the maps' interpolation error of them: docs/data/strain_maps.json)."""
    e = model.n_elastic
    zero = np.zeros(e)
    u0 = quasi_static_deflection(model, q)
    m_gen, f0 = model.evaluate(q, 0.0, u0, zero)
    _, f1 = model.evaluate(q, 1.0, u0, zero)             # f_e is quadratic in qd at u' = 0
    _, kt = model.tangent(q, 0.0, u0, zero)
    import scipy.linalg  # here, not at the top: the DRC law imports this module and never solves (0.5 s per process)

    du = scipy.linalg.solve(kt[:e, :e], np.column_stack([-m_gen[:e, e], f1[:e] - f0[:e]]))
    rows = model.strain_rows(q)
    return rows @ u0, rows @ du[:, 0], rows @ du[:, 1]


QUASI_STATIC_RTOL = 1e-9
"""`quasi_static_deflection` stops after a Newton correction below this fraction of the largest
deflection component; Newton converges quadratically, so what is left is rounding (~1e-11 of it: the
tangent's condition number is ~1e7, which is why the rule cannot ask for less)."""
QUASI_STATIC_MAX_ITER = 20


def four_bar_maps(params=None, points: int = DEFAULT_POINTS, x_range=None, gauges=(0, 1)) -> StrainMaps:
    """The four-bar's maps from its model (module docstring), on `points` postures.

    Parameters
    ----------
    params : FourBarParams, optional
        The mechanism (default: the paper's nominal plant, the plant's default mesh).
    x_range : (float, float), optional
        Grid range [rad]; default the assembly range less `RANGE_MARGIN`.
    gauges : sequence of int
        Rows of `FourBar.strains` (0 crank, 1 follower, 2 coupler), in the controller's gauge order.
    """
    from ..mechanics.fourbar import FourBar

    model = FourBar(params=params)
    lo, hi = assembly_range(model) if x_range is None else (float(x_range[0]), float(x_range[1]))
    grid = np.linspace(lo, hi, int(points))
    static, accel, speed2 = [], [], []
    for q in grid:
        s0, a0, b0 = _loaded_sensitivities(model, q)
        static.append(s0[list(gauges)])
        accel.append(a0[list(gauges)])
        speed2.append(b0[list(gauges)])
    return StrainMaps(lo, hi, np.array(static), np.array(accel)[:, :, None], np.array(speed2)[:, :, None],
                      f"four-bar model, {int(points)} postures over [{lo:.4g}, {hi:.4g}] rad")


def map_error(maps: StrainMaps, params=None, samples: int = 400, qdd: float = 20.0, qd: float = 2.0,
              gauges=(0, 1)) -> dict:
    """Largest |map - model| [1] of the static and the quasi-static strain between the grid points.

    The model's own quasi-static strain (`quasi_static_strain`) at `samples` postures in the grid
    range, at rest and at an acceleration `qdd` [rad/s^2] and speed `qd` [rad/s] (the paper move
    peaks at 8.7 rad/s^2 and 1.75 rad/s).
    """
    from ..mechanics.fourbar import FourBar

    model = FourBar(params=params)
    xs = np.linspace(maps.x_low, maps.x_high, samples)
    worst_static = worst_motion = 0.0
    for x in xs:
        truth0 = quasi_static_strain(model, x, 0.0, 0.0, gauges)
        truth = quasi_static_strain(model, x, qdd, qd, gauges)
        worst_static = max(worst_static, float(np.max(np.abs(maps.evaluate(x)[...] - truth0))))
        worst_motion = max(worst_motion, float(np.max(np.abs(maps.evaluate(x, qdd, qd) - truth))))
    return {"static": worst_static, "quasi_static": worst_motion, "qdd": qdd, "qd": qd}


def c_header(maps: StrainMaps | None, n: int, r: int) -> str:
    """``drc_maps.h``: the maps baked into the C law (``DRC_MAP_N`` = 0 when there are none).

    The tables are written with ``repr`` (the shortest decimal that reads back as the same double),
    so the C law interpolates exactly the floats the Python one does.
    """
    lines = ["/* Generated by drc_fmu/control/strain_maps.py (c_header): the strain maps of the",
             " * mechanism model, baked into the C law. Do not edit: rebuild the FMU. */",
             "#ifndef DRC_MAPS_H", "#define DRC_MAPS_H", ""]
    if maps is None:
        lines += ["#define DRC_MAP_N 0", "#define DRC_MAP_SOURCE \"none\"", "", "#endif", ""]
        return "\n".join(lines)
    if (maps.n, maps.r) != (n, r):
        raise ValueError(f"maps are for n = {maps.n}, r = {maps.r}; the controller has n = {n}, r = {r}")

    def num(x):
        return repr(float(x))

    lines += [f"#define DRC_MAP_N {maps.points}",
              f"#define DRC_MAP_X_LOW {num(maps.x_low)}",
              f"#define DRC_MAP_X_HIGH {num(maps.x_high)}",
              "#define DRC_MAP_SOURCE " + '"' + maps.source.replace("\\", "\\\\").replace('"', '\\"') + '"', ""]
    lines.append(f"static const double DRC_MAP_STATIC[{maps.points}][{n}] = {{")
    lines += ["    {" + ", ".join(num(x) for x in row) + "}," for row in maps.static]
    lines.append("};")
    for name, table in (("ACCEL", maps.accel), ("SPEED2", maps.speed2)):
        lines.append(f"static const double DRC_MAP_{name}[{maps.points}][{n}][{r}] = {{")
        lines += ["    {" + ", ".join("{" + ", ".join(num(x) for x in g) + "}" for g in cell) + "},"
                  for cell in table]
        lines.append("};")
    lines += ["", "#endif", ""]
    return "\n".join(lines)
