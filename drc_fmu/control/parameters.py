"""The DRC's parameters, declared once, and the names of its signals and FMU scalars.

A controller is built for one mechanism: n strain gauges, r actuated rigid
DOFs (r and n are fixed per controller, as they are per FMU build). Its
parameters are the *reduced* quantities of eq. (16) (docs/drc.md):

    A = A_dir diag(k)        (r x n),  A_dir = M_ER^T Omega G_dir
    C = M_ER^T Omega M_ER    (r x r)

computed offline from any linearized model (:meth:`DRCParameters.from_model`),
so neither the controller nor its FMU depends on the number e of elastic
coordinates. The per-gauge gains ``k`` (FMU names ``k_<gauge>``) are the knobs a
user tunes; ``A_dir`` and ``C`` describe the mechanism.

Names (one rule, used by the Python block, the FMU and the presets):

- gauge ``g``: input ``strain_<g>``, gain ``k_<g>``;
- actuator ``a``: outputs ``q_ref``, ``qd_ref``, ``beta``, parameters
  ``q_start``, ``q_end`` and planner inputs ``q_plan``, ``qd_plan``, each with
  the suffix ``_<a>`` when r > 1 (no suffix for r = 1, the paper's names);
- matrices: ``A_dir[i,j]``, ``C[i,j]`` (FMI array notation, 1-based);
- scalars ``tau`` and ``l`` are shared by all actuators (one delay);
- the reference correction: gains ``dq_gain_<gauge>`` (``dq_gain_<actuator>_<gauge>`` when
  r > 1), outputs ``dq`` (per actuator) and ``strain_dyn_<gauge>``, inputs ``q_meas`` (per
  actuator) and ``dq_gate``.

Why one file of ~500 lines: it is the controller's whole declaration (every parameter, signal
and cross-parameter rule, once) and the naming rule built on it; split, each half would restate
the other's field list.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

import numpy as np

from ..params import Param, declared, spec
from .motion import PAPER_MOVE, MotionLaw
from .strain_maps import StrainMaps

PAPER_GAUGES = ("crank", "follower")
"""The paper's two gauges (crank, follower) in the controller's order: the declaration's default
``gauges`` and the one home of that list (the plant names its outputs ``strain_<gauge>``)."""

MAX_SAMPLES_PER_STEP = 10 ** 8
"""Largest number of sample instants one communication step may span (1e5 s at 1 ms): a longer
step is refused (it would take minutes, and beyond 2^53 samples the grid is no longer exact)."""

PLANS = ("builtin", "input")
"""``builtin``: the plan is the declared motion law; ``input``: the user's planner writes it."""

DEFAULT_HISTORY = 4096
"""Plan samples kept in planner-input mode (one per communication point): 4.1 s at 1 ms steps."""

STRAIN_LIMIT = 0.01
"""Largest accepted |gauge strain| [1]: steel yields near 0.2 %, so anything beyond is a sensor
fault, which the law would otherwise turn into a delay of ~1e28 s (finite and useless)."""

STRAIN = Param("strain", 0.0, unit="1", low=-STRAIN_LIMIT, high=STRAIN_LIMIT,
               description="gauge strain")
"""Declaration of every strain input (name completed per gauge)."""

PLAN_INPUTS = (Param("q_plan", 0.0, unit="rad", description="planned position written by the planner"),
               Param("qd_plan", 0.0, unit="rad/s", description="planned velocity dq_plan/dt"))
"""Declarations of the planner inputs (planner-input mode only; finite values)."""

Q_MEAS = Param("q_meas", 0.0, unit="rad", description="measured actuator angle: the posture of the strain "
               "maps when map_angle = 'measured'")
"""Declaration of the measured-angle input (one per actuator; finite)."""

DQ_GATE = Param("dq_gate", 1.0, low=0.0, high=1.0, description="correction switch: 1 on, 0 off; its "
                "authority follows at 1/dq_fade per second (fade in and out)")
"""Declaration of the correction's gate input (unconnected: 1, on)."""

STRAIN_DYN = Param("strain_dyn", 0.0, unit="1", description="dynamic strain used: gauge minus the static "
                   "and quasi-static strain of the maps")
"""Declaration of the dynamic-strain outputs (name completed per gauge)."""

OUTPUT_SIGNALS = (
    Param("q_ref", 0.0, unit="rad", description="delayed position reference q_plan(l)"),
    Param("qd_ref", 0.0, unit="rad/s", description="its time derivative beta dl/dt"),
    Param("tau", 0.0, unit="s", description="time delay"),
    Param("l", 0.0, unit="s", description="action reference parameter t - tau"),
    Param("beta", 0.0, unit="rad/s", description="planned velocity dq_plan/dl at l"),
    Param("dq", 0.0, unit="rad", description="additive reference correction (q_ref = q_plan(l) + dq)"),
)
"""Declarations of the outputs (q_ref, qd_ref, beta, dq: one per actuator; then strain_dyn per gauge)."""

SHAPERS = ("none", "zv", "zvd", "ei")
"""Input shapers of the built-in plan (`drc_fmu.control.shapers`); ``none``: the plain law."""

_MOTION = {p.name: p for p in declared(MotionLaw)}


def _motion(name):
    """A field declared as MotionLaw's, with the paper's move as the default (one home)."""
    p = _MOTION[name]
    return spec(getattr(PAPER_MOVE, name), unit=p.unit, description=p.description, low=p.low,
                high=p.high, low_open=p.low_open, high_open=p.high_open, choices=p.choices)


_IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

VECTOR_FIELDS = ("gains", "A_dir", "C", "q_start", "q_end", "dq_gain")
"""Fields whose size follows r and n (the declaration's `size` is resolved per controller)."""

BUILTIN_ONLY = ("q_end", "t_start", "t_motion", "profile", "accel_fraction", "shaper", "shaper_omega",
                "shaper_zeta", "shaper_v_tol")
"""Parameters of the built-in plan (absent from a planner-input FMU)."""

NYQUIST_FACTOR = math.pi
"""A filter frequency must be below pi / sample_period [rad/s] (the Nyquist frequency)."""


@dataclass
class DRCParameters:
    """Every parameter of one DRC, named as in its FMU (docs/drc.md).

    Structure (fixed per controller; not FMU parameters):

    gauges : tuple of str
        Gauge names (n of them); inputs ``strain_<gauge>``.
    actuators : tuple of str
        Actuated rigid DOFs (r of them).
    plan : {"builtin", "input"}
        Where q_plan comes from (`PLANS`).
    history : int
        Planner-input mode: plan samples kept (a bounded buffer).

    The declared fields below carry unit, range and description (`drc_fmu.params`).
    """

    gauges: tuple = PAPER_GAUGES
    actuators: tuple = ("crank",)
    plan: str = "builtin"
    history: int = DEFAULT_HISTORY
    maps: StrainMaps | None = None
    gains: np.ndarray = spec((1.0, 1.0), description="gain k of each gauge, G0 = G_dir diag(k) "
                             "[s per unit strain per unit of A_dir]")
    A_dir: np.ndarray = spec((1.0, 1.0), description="M_ER^T Omega G_dir: coupling of each "
                             "gauge's gain direction with each rigid DOF")
    C: np.ndarray = spec((1.0,), description="M_ER^T Omega M_ER: weighted inertial coupling "
                         "(symmetric, positive semi-definite)")
    I_cut: float = spec(0.15, unit="rad/s", low=0.0, description="high-pass cut-off of the strain "
                        "filter (leak of the delay integrator)")
    # psi = 0 is refused: K(beta) = a / (beta C) is then unbounded where the plan starts and stops
    # (beta -> 0), and the delay stalls the move (l stops advancing)
    psi: float = spec(1e-4, low=0.0, low_open=True, description="regularization of beta^T C beta "
                      "(psi > 0 bounds the gain where beta -> 0)")
    drc_enabled: bool = spec(True, description="false: tau = 0, the planned reference untouched")
    drc_strain: str = spec("raw", choices=("raw", "dynamic"), description="strain the delay law reads: "
                           "the raw gauges (the paper) or the dynamic strain (maps subtracted)")
    q_start: float = _motion("q_start")
    q_end: float = _motion("q_end")
    t_start: float = _motion("t_start")
    t_motion: float = _motion("t_motion")
    profile: str = _motion("profile")
    accel_fraction: float = _motion("accel_fraction")
    shaper: str = spec("none", choices=SHAPERS, description="input shaper of the built-in plan (none, "
                       "ZV, ZVD, EI) for the mode shaper_omega, shaper_zeta")
    shaper_omega: float = spec(46.2, unit="rad/s", low=0.0, low_open=True, description="natural "
                               "frequency of the shaped mode (default: the paper loop's first mode)")
    shaper_zeta: float = spec(0.058, low=0.0, high=1.0, high_open=True, description="damping ratio of "
                              "the shaped mode")
    shaper_v_tol: float = spec(0.05, low=0.0, low_open=True, high=0.25, high_open=True,
                               description="EI: residual vibration allowed at the design mode")
    map_angle: str = spec("reference", choices=("reference", "measured"), description="posture at which "
                          "the strain maps are evaluated: the reference q_ref or the input q_meas")
    dq_enabled: bool = spec(False, description="the additive reference correction dq (strain feedback "
                            "that keeps acting at rest)")
    dq_gain: np.ndarray = spec((0.0, 0.0), unit="rad", description="correction gain of each gauge's "
                               "dynamic strain, at the filter's peak [rad per unit strain]")
    dq_wp: float = spec(35.0, unit="rad/s", low=0.0, low_open=True, description="corner of the "
                        "correction's second-order filter (near the first mode)")
    dq_zp: float = spec(0.7, low=0.0, low_open=True, description="damping ratio of the correction's "
                        "second-order filter")
    dq_wh: float = spec(10.0, unit="rad/s", low=0.0, low_open=True, description="corner of the "
                        "correction's double high-pass (zero mean: no static dq)")
    dq_max: float = spec(5e-4, unit="rad", low=0.0, low_open=True, high=0.1, description="cap on the magnitude of dq")
    dq_rate_max: float = spec(0.05, unit="rad/s", low=0.0, low_open=True, description="cap on the rate of change of dq")
    dq_fade: float = spec(0.05, unit="s", low=0.0, description="time the correction's authority takes to "
                          "go from 0 to 1 (at the start and when dq_gate switches)")
    # [1 us, 1 s]: a digital controller's rates; the lower bound keeps every sample count of a
    # run exact in floating point (t / sample_period < 2^53 for 285 years of run time)
    sample_period: float = spec(1e-3, unit="s", low=1e-6, high=1.0,
                                description="controller sample period (RK4 step); any "
                                            "communication step works")

    def __post_init__(self):
        # zero correction gains mean "no correction" whatever the shape: the declared default
        # (r = 1, n = 2) becomes zeros of this controller's (r, n)
        gains = np.asarray(self.dq_gain, dtype=float) if np.size(self.dq_gain) else np.zeros(0)
        if not np.any(gains) and gains.size != len(self.actuators) * len(self.gauges):
            self.dq_gain = np.zeros((len(self.actuators), len(self.gauges)))

    # ------------------------------------------------------------ structure
    @property
    def r(self) -> int:
        """Number of actuated rigid DOFs."""
        return len(self.actuators)

    @property
    def n(self) -> int:
        """Number of strain gauges."""
        return len(self.gauges)

    def shape(self, name: str) -> tuple[int, ...]:
        """Shape of a vector field for this controller's r and n."""
        return {"gains": (self.n,), "A_dir": (self.r, self.n), "C": (self.r, self.r),
                "q_start": (self.r,), "q_end": (self.r,), "dq_gain": (self.r, self.n)}[name]

    def array(self, name: str) -> np.ndarray:
        """A vector field as a float array of its shape (r = 1 joints accept plain floats)."""
        return np.asarray(getattr(self, name), dtype=float).reshape(self.shape(name))

    def declaration(self) -> tuple[Param, ...]:
        """The declared parameters with sizes resolved for r, n and this instance's values as defaults."""
        out = []
        for p in declared(type(self)):
            value = getattr(self, p.name)
            if p.name in VECTOR_FIELDS:
                try:
                    flat = [float(x) for x in np.asarray(value, dtype=float).ravel()]
                except (TypeError, ValueError):
                    flat = [value]
                out.append(dataclasses.replace(p, default=flat, size=len(flat)))
            else:
                out.append(dataclasses.replace(p, default=value))
        return tuple(out)

    # ------------------------------------------------------------ validation
    def errors(self) -> list[str]:
        """Every problem, each naming the parameter, its value and the allowed range."""
        problems = []
        for label, names in (("gauges", self.gauges), ("actuators", self.actuators)):
            if not names or len(set(names)) != len(names) or not all(
                    isinstance(x, str) and _IDENT.match(x) for x in names):
                problems.append(f"{label} = {tuple(names)!r} must be distinct names "
                                "(letters, digits, '_'), at least one")
        if self.plan not in PLANS:
            problems.append(f"plan = {self.plan!r} must be one of {', '.join(map(repr, PLANS))}")
        if not isinstance(self.history, int) or self.history < 2:
            problems.append(f"history = {self.history!r} plan samples must be an integer >= 2")
        if problems:
            return problems
        for name in VECTOR_FIELDS:
            value = getattr(self, name)
            size, dims = np.size(value), np.ndim(value)
            # a flat vector of the right size is read row-major; an array must have the shape itself
            if size != int(np.prod(self.shape(name))) or (dims > 1 and np.shape(value) != self.shape(name)):
                problems.append(f"{name} must have shape {self.shape(name)} for r = {self.r}, "
                                f"n = {self.n}; got {np.shape(getattr(self, name))}")
        if problems:
            return problems
        kinds = {p.name: (p.default[0] if isinstance(p.default, list) else p.default) for p in declared(DRCParameters)}
        for name, p, value in scalar_parameters(self):
            # each scalar checked under its FMU name, so Python and the FMU log say the same; the
            # declared default sets the kind (a string given for a number is refused as such)
            why = dataclasses.replace(p, name=name, size=None, default=kinds[p.name]).problem(value)
            if why:
                problems.append(why)
        if problems:
            return problems
        C = self.array("C")
        if not np.array_equal(C, C.T) or not _semidefinite(C):
            problems.append(f"C = {C.tolist()!r} must be symmetric positive semi-definite "
                            "(it is M_ER^T Omega M_ER)")
        if self.plan == "builtin" and self.drc_enabled and np.array_equal(self.array("q_end"),
                                                                           self.array("q_start")):
            problems.append(f"q_end = q_start = {self.array('q_end').tolist()!r} rad with drc_enabled: "
                            "the planned velocity beta is 0 everywhere, so the DRC cannot act; "
                            "choose q_end != q_start or drc_enabled = false")
        nyquist = NYQUIST_FACTOR / self.sample_period
        for name in ("dq_wp", "dq_wh"):
            value = getattr(self, name)
            if not value < nyquist:
                problems.append(f"{name} = {value!r} rad/s rejected: must be below the Nyquist frequency "
                                f"pi / sample_period = {nyquist:.6g} rad/s")
        problems += self._map_errors()
        return problems

    def _map_errors(self) -> list[str]:
        """The strain maps fit this controller, and the plan stays where they (the model) are valid."""
        maps = self.maps
        if maps is None:
            return []
        if not isinstance(maps, StrainMaps):
            return [f"maps = {type(maps).__name__} must be a StrainMaps (drc_fmu.control.strain_maps)"]
        if (maps.n, maps.r) != (self.n, self.r):
            return [f"maps are for n = {maps.n} gauges and r = {maps.r} actuators; this controller has "
                    f"n = {self.n}, r = {self.r}"]
        problems = []
        names = ("q_start", "q_end") if self.plan == "builtin" else ("q_start",)
        for name in names:
            value = float(self.array(name)[0])
            if not maps.contains(value):
                label = per_actuator(self, name)[0]
                problems.append(f"{label} = {value!r} rad rejected: must be in [{maps.x_low:g}, "
                                f"{maps.x_high:g}], the posture range of the mechanism model "
                                f"({maps.source})")
        return problems

    # ------------------------------------------------------------ the plan
    def motion_laws(self) -> tuple[MotionLaw, ...]:
        """The built-in plan, one law per actuator on one normalized shape (path-preserving)."""
        return tuple(MotionLaw(q_start=float(a), q_end=float(b), t_start=float(self.t_start),
                               t_motion=float(self.t_motion), profile=self.profile,
                               accel_fraction=float(self.accel_fraction))
                     for a, b in zip(self.array("q_start"), self.array("q_end")))

    def motion_law(self) -> MotionLaw:
        """The built-in plan of a one-actuator controller."""
        if self.r != 1:
            raise ValueError(f"motion_law() is for r = 1; this controller has r = {self.r}: "
                             "use motion_laws()")
        return self.motion_laws()[0]

    # ------------------------------------------------------------ gains
    def gain_of(self, gauge: str) -> float:
        """The gain k of one gauge."""
        return float(self.array("gains")[self.gauges.index(gauge)])

    def with_gains(self, **k) -> "DRCParameters":
        """A copy with some gains replaced, by FMU name: ``with_gains(k_crank=-60.0)``."""
        gains = self.array("gains").copy()
        for name, value in k.items():
            gauge = name[2:] if name.startswith("k_") else None
            if gauge not in self.gauges:
                raise KeyError(f"{name!r} is not a gain; gains are "
                               + ", ".join(f"k_{g}" for g in self.gauges))
            gains[self.gauges.index(gauge)] = value
        return dataclasses.replace(self, gains=gains)

    # ------------------------------------------------------------ model
    @classmethod
    def from_model(cls, M_ER, gains, *, Omega=None, G_dir=None, g=None, **fields):
        """The reduced parameters of a linearized model (offline part of eq. (16)).

        Parameters
        ----------
        M_ER : array (e,) or (e, r)
            Elastic-rigid inertial coupling of eq. (2) at the linearization point.
        gains : sequence of float (n,)
            Per-gauge gains k.
        Omega : array (e,), optional
            Diagonal of the weighting matrix (default identity).
        G_dir : array (e, n), optional
            Gain direction of each gauge in elastic coordinates.
        g : array (e,), optional
            One direction shared by every gauge (the paper's rank-one G0 = g k^T);
            default ``M_ER / |M_ER|`` for r = 1 when neither is given.
        **fields
            Any other field (gauges, actuators, motion, ...).
        """
        M = np.asarray(M_ER, dtype=float)
        M = M[:, None] if M.ndim == 1 else M
        e, r = M.shape
        n = len(gains)
        Omega = np.ones(e) if Omega is None else np.asarray(Omega, dtype=float)
        if G_dir is None:
            if g is None:
                if r != 1:
                    raise ValueError(f"M_ER has r = {r} columns: give G_dir (e x n) or g (e,)")
                g = M[:, 0] / np.linalg.norm(M[:, 0])
            G_dir = np.repeat(np.asarray(g, dtype=float)[:, None], n, axis=1)
        G_dir = np.asarray(G_dir, dtype=float)
        if Omega.shape != (e,) or G_dir.shape != (e, n):
            raise ValueError(f"Omega must have shape ({e},) and G_dir ({e}, {n}); got "
                             f"{Omega.shape} and {G_dir.shape}")
        # One 1-D dot product per entry (not a matrix product): for r = 1 this is exactly the
        # float arithmetic of the paper's scalar design, so the paper's numbers stay bit-identical.
        col = [np.ascontiguousarray(M[:, i]) for i in range(r)]
        A_dir = np.array([[float(col[i] @ (Omega * np.ascontiguousarray(G_dir[:, j]))) for j in range(n)]
                          for i in range(r)])
        C = np.array([[float(col[i] @ (Omega * col[j])) for j in range(r)] for i in range(r)])
        return cls(gains=np.asarray(gains, dtype=float), A_dir=A_dir, C=C, **fields)

    def as_dict(self) -> dict:
        """Plain ``{field: value}`` copy (arrays as nested lists)."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, StrainMaps):
                value = value.as_dict()
            out[f.name] = np.asarray(value, dtype=float).tolist() if isinstance(value, np.ndarray) else value
        return out


def _semidefinite(C) -> bool:
    """C + tol I admits a Cholesky factor, tol = 1e-12 max(1, max|C_ij|) (the C FMU's test too)."""
    tol = 1e-12 * max(1.0, float(np.abs(C).max()))
    try:
        np.linalg.cholesky(C + tol * np.eye(len(C)))
    except np.linalg.LinAlgError:
        return False
    return True


# ---------------------------------------------------------------- names
def per_actuator(params: DRCParameters, base: str) -> list[str]:
    """``[base]`` for r = 1, else ``[base_<actuator>, ...]``."""
    return [base] if params.r == 1 else [f"{base}_{a}" for a in params.actuators]


def correction_gain_names(params: DRCParameters) -> list[str]:
    """``dq_gain_<gauge>`` (r = 1) or ``dq_gain_<actuator>_<gauge>``, row-major (actuator, gauge)."""
    if params.r == 1:
        return [f"dq_gain_{g}" for g in params.gauges]
    return [f"dq_gain_{a}_{g}" for a in params.actuators for g in params.gauges]


def input_names(params: DRCParameters) -> tuple[str, ...]:
    """Block / FMU inputs: the strains, (planner mode) q_plan and qd_plan, q_meas, dq_gate.

    ``q_meas`` (per actuator) and ``dq_gate`` are optional: a Block step that leaves them out
    means the reference angle (``q_meas`` is read only when ``map_angle = "measured"``) and
    the gate on (1), as an unconnected FMU input keeps its start value.
    """
    names = [f"strain_{g}" for g in params.gauges]
    if params.plan == "input":
        names += per_actuator(params, "q_plan") + per_actuator(params, "qd_plan")
    return tuple(names + per_actuator(params, "q_meas") + ["dq_gate"])


def output_names(params: DRCParameters) -> tuple[str, ...]:
    """Block / FMU outputs: q_ref, qd_ref, tau, l, beta, dq (per actuator), strain_dyn_<gauge>."""
    return tuple(per_actuator(params, "q_ref") + per_actuator(params, "qd_ref") + ["tau", "l"]
                 + per_actuator(params, "beta") + per_actuator(params, "dq")
                 + [f"strain_dyn_{g}" for g in params.gauges])


def signals(params: DRCParameters) -> list[tuple[Param, str, str, tuple[int, ...]]]:
    """Every input and output scalar: (declaration under its FMI name, causality, base name, shape).

    The base name is the C field of ``DrcInputs`` / ``DrcOutputs`` (``strain_crank`` -> ``strain[0]``,
    ``dq_shoulder`` -> ``dq[0]``); the shape is that field's, so the k-th scalar of a base is its
    k-th entry (row-major). In the order of `input_names` and `output_names`.
    """
    r, n = (params.r,), (params.n,)
    outputs = {p.name: p for p in OUTPUT_SIGNALS}
    rows = []

    def named(decl, name, description):
        return dataclasses.replace(decl, name=name, description=description, size=None)

    for g in params.gauges:
        rows.append((named(STRAIN, f"strain_{g}", f"{g} gauge strain"), "input", "strain", n))
    per_joint_inputs = list(PLAN_INPUTS) if params.plan == "input" else []
    for decl in per_joint_inputs + [Q_MEAS]:
        for name, a in zip(per_actuator(params, decl.name), params.actuators):
            rows.append((named(decl, name, f"{decl.description} ({a})"), "input", decl.name, r))
    rows.append((DQ_GATE, "input", "dq_gate", ()))
    for base in ("q_ref", "qd_ref", "tau", "l", "beta", "dq"):
        decl = outputs[base]
        if base in ("tau", "l"):
            rows.append((decl, "output", base, ()))
            continue
        for name, a in zip(per_actuator(params, base), params.actuators):
            rows.append((named(decl, name, f"{decl.description} ({a})"), "output", base, r))
    for g in params.gauges:
        rows.append((named(STRAIN_DYN, f"strain_dyn_{g}", f"{STRAIN_DYN.description} ({g} gauge)"),
                     "output", "strain_dyn", n))
    return rows


def scalar_parameters(params: DRCParameters) -> list[tuple[str, Param, object]]:
    """Every FMU parameter scalar: (FMI name, its declaration, value), in declaration order.

    Planner-input controllers omit the built-in plan's parameters (`BUILTIN_ONLY`).
    """
    out = []
    for p in params.declaration():
        if params.plan == "input" and p.name in BUILTIN_ONLY:
            continue
        if p.name == "gains":
            names = [f"k_{g}" for g in params.gauges]
        elif p.name in ("A_dir", "C"):
            rows, cols = params.shape(p.name)
            names = [f"{p.name}[{i + 1},{j + 1}]" for i in range(rows) for j in range(cols)]
        elif p.name in ("q_start", "q_end"):
            names = per_actuator(params, p.name)
        elif p.name == "dq_gain":
            names = correction_gain_names(params)
        else:
            out.append((p.name, p, p.default))
            continue
        out += [(name, p, value) for name, value in zip(names, p.default)]
    return out


def start_values(params: DRCParameters) -> dict:
    """``{FMI scalar name: value}`` of every parameter, for ``fmpy.simulate_fmu(start_values=...)``."""
    return {name: value for name, _, value in scalar_parameters(params)}


def from_start_values(template: DRCParameters, values: dict) -> DRCParameters:
    """The parameters whose FMU start values are `values` (the inverse of :func:`start_values`).

    `template` gives the structure (gauges, actuators, plan) and every value
    that `values` does not name. Unknown names raise KeyError naming the known ones.
    """
    table = scalar_parameters(template)
    known = {name: p.name for name, p, _ in table}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise KeyError(f"not parameters of this DRC: {', '.join(unknown)}; parameters are "
                       + ", ".join(known))
    fields = {}
    for name, p, value in table:
        fields.setdefault(p.name, []).append(values.get(name, value))
    changes = {}
    for field_name, entries in fields.items():
        if field_name in VECTOR_FIELDS:
            shape = template.shape(field_name)
            changes[field_name] = np.array(entries, dtype=float).reshape(shape)
            if field_name in ("q_start", "q_end") and template.r == 1:
                changes[field_name] = float(entries[0])
        else:
            changes[field_name] = entries[0]
    return dataclasses.replace(template, **changes)


def markdown_table(params: DRCParameters | None = None) -> str:
    """The parameter table of docs/drc.md, generated from the declaration (a test compares the two).

    One row per declared field: FMU name pattern, unit, default (the paper controller's FMU start
    for the mechanism fields), allowed range, description.
    """
    params = DRCParameters() if params is None else params
    names = {"gains": "`k_<gauge>`", "A_dir": "`A_dir[i,j]`", "C": "`C[i,j]`",
             "q_start": "`q_start` (`_<actuator>` if r > 1)", "q_end": "`q_end` (`_<actuator>` if r > 1)",
             "dq_gain": "`dq_gain_<gauge>` (`dq_gain_<actuator>_<gauge>` if r > 1)"}
    rows = ["| FMU name | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    for p in declared(type(params)):
        default = p.default
        if isinstance(default, list):
            default = "per mechanism" if p.name in ("gains", "A_dir", "C") else (
                "0" if not any(default) else ", ".join(f"{x:g}" for x in default))
        elif isinstance(default, bool):
            default = str(default).lower()
        elif isinstance(default, float):
            default = f"{default:g}"
        rows.append(f"| {names.get(p.name, f'`{p.name}`')} | {p.unit if p.unit and p.unit != '1' else ''} | "
                    f"{default} | {p.range_text()} | {p.description} |")
    return "\n".join(rows)
