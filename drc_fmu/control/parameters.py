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
- scalars ``tau`` and ``l`` are shared by all actuators (one delay).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

import numpy as np

from ..params import Param, declared, spec
from .motion import PAPER_MOVE, MotionLaw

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

OUTPUT_SIGNALS = (
    Param("q_ref", 0.0, unit="rad", description="delayed position reference q_plan(l)"),
    Param("qd_ref", 0.0, unit="rad/s", description="its time derivative beta dl/dt"),
    Param("tau", 0.0, unit="s", description="time delay"),
    Param("l", 0.0, unit="s", description="action reference parameter t - tau"),
    Param("beta", 0.0, unit="rad/s", description="planned velocity dq_plan/dl at l"),
)
"""Declarations of the outputs (q_ref, qd_ref, beta: one per actuator)."""

_MOTION = {p.name: p for p in declared(MotionLaw)}


def _motion(name):
    """A field declared as MotionLaw's, with the paper's move as the default (one home)."""
    p = _MOTION[name]
    return spec(getattr(PAPER_MOVE, name), unit=p.unit, description=p.description, low=p.low,
                high=p.high, low_open=p.low_open, high_open=p.high_open, choices=p.choices)


_IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

VECTOR_FIELDS = ("gains", "A_dir", "C", "q_start", "q_end")
"""Fields whose size follows r and n (the declaration's `size` is resolved per controller)."""

BUILTIN_ONLY = ("q_end", "t_start", "t_motion", "profile", "accel_fraction")
"""Parameters of the built-in plan (absent from a planner-input FMU)."""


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

    gauges: tuple = ("crank", "follower")
    actuators: tuple = ("crank",)
    plan: str = "builtin"
    history: int = DEFAULT_HISTORY
    gains: np.ndarray = spec((1.0, 1.0), description="gain k of each gauge, G0 = G_dir diag(k) "
                             "[s per unit strain per unit of A_dir]")
    A_dir: np.ndarray = spec((1.0, 1.0), description="M_ER^T Omega G_dir: coupling of each "
                             "gauge's gain direction with each rigid DOF")
    C: np.ndarray = spec((1.0,), description="M_ER^T Omega M_ER: weighted inertial coupling "
                         "(symmetric, positive semi-definite)")
    I_cut: float = spec(0.15, unit="rad/s", low=0.0, description="high-pass cut-off of the strain "
                        "filter (leak of the delay integrator)")
    psi: float = spec(1e-4, low=0.0, description="regularization of beta^T C beta (psi >= 0)")
    drc_enabled: bool = spec(True, description="false: tau = 0, the planned reference untouched")
    q_start: float = _motion("q_start")
    q_end: float = _motion("q_end")
    t_start: float = _motion("t_start")
    t_motion: float = _motion("t_motion")
    profile: str = _motion("profile")
    accel_fraction: float = _motion("accel_fraction")
    # [1 us, 1 s]: a digital controller's rates; the lower bound keeps every sample count of a
    # run exact in floating point (t / sample_period < 2^53 for 285 years of run time)
    sample_period: float = spec(1e-3, unit="s", low=1e-6, high=1.0,
                                description="controller sample period (RK4 step); any "
                                            "communication step works")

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
                "q_start": (self.r,), "q_end": (self.r,)}[name]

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
        for name, p, value in scalar_parameters(self):
            # each scalar checked under its FMU name, so Python and the FMU log say the same
            why = dataclasses.replace(p, name=name, size=None, default=value).problem(value)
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


def input_names(params: DRCParameters) -> tuple[str, ...]:
    """Block / FMU inputs: the strains, then (planner mode) q_plan and qd_plan."""
    names = [f"strain_{g}" for g in params.gauges]
    if params.plan == "input":
        names += per_actuator(params, "q_plan") + per_actuator(params, "qd_plan")
    return tuple(names)


def output_names(params: DRCParameters) -> tuple[str, ...]:
    """Block / FMU outputs: q_ref, qd_ref (per actuator), tau, l, beta (per actuator)."""
    return tuple(per_actuator(params, "q_ref") + per_actuator(params, "qd_ref") + ["tau", "l"]
                 + per_actuator(params, "beta"))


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
