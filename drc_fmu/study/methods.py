"""The methods compared: what generates the servo's position reference.

A method is a plain dict (it travels to Dask workers and into the results file):

``{"family": F, "t_motion": T, ...}``
    F a key of :data:`FAMILIES`. T [s] is the planned duration of the law; open-loop families are
    swept over it (stretching the move is how they buy vibration with time), feedback families
    over their gains. Shaped families carry their impulse sequence as data,
    ``"shaper": [[A_1, t_1], ...]`` (designed once by the study, `with_shaper`), so a worker never
    re-designs it and the results file says exactly what ran.
Correction keys (families ``corr-*`` and ``drc+corr``): ``dq_gain_<gauge>`` [rad per unit strain],
optionally ``dq_wp``, ``dq_zp``, ``dq_wh`` [rad/s, 1, rad/s] (default: the declared ones); the
correction reads the dynamic strain at the measured crank angle (``map_angle = "measured"``,
``plant.q`` wired to ``q_meas``).
DRC keys: ``gain_scale`` (``drc_fmu.control.design.parameter_set("b", gain_scale=...)``: k_i = sign_i x
gain_scale x 125; the paper presets use 0.48), ``psi``, ``I_cut`` [rad/s] (default: the declared one),
``gauge_ratio`` (k_follower / k_crank in magnitude; 1 in the paper), or ``preset``.

A family (:class:`Family`) is a planned law (``profile``), an optional input shaper and an optional
feedback law. Shapers: ``zv``, ``zvd``, ``ei`` designed on the NOMINAL closed-loop first mode at the
paper's posture (the engineer does not know the error), and the robust ones of
`drc_fmu.study.shaping` (designed over the path's mode band and the model-error band). Names:
``<law>``, ``<shaper>`` (on the trapezoid), ``<law>+<shaper>`` (on a smooth law), ``drc``,
``drc-<law>``, ``drc-<shaper>`` (the paper's DRC in planner-input mode on a shaped trapezoid),
``corr-<law>``, ``corr-<shaper>`` (the correction on that plan, the delay off; shaped plans are the
controller's built-in ones, designed on the same nominal mode) and ``drc+corr`` (the paper's DRC
with the correction, on the trapezoid).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from drc_fmu.control.shapers import SHAPERS as NOMINAL_SHAPERS

from .shaping import ROBUST


@dataclass(frozen=True)
class Family:
    """How a family makes its reference: law, shaper (or None), feedback ("drc" or None)."""

    name: str
    profile: str
    shaper: str | None = None
    feedback: str | None = None

    @property
    def open_loop(self) -> bool:
        return self.feedback is None


def _families() -> dict[str, Family]:
    laws = {"trapezoid": "trapezoidal", "poly345": "poly345", "cycloidal": "cycloidal"}
    out = {name: Family(name, profile) for name, profile in laws.items()}
    for s in NOMINAL_SHAPERS + ROBUST:
        out[s] = Family(s, "trapezoidal", s)
    for law in ("poly345", "cycloidal"):
        for s in ("zvd", "ei", "si-band", "si2-band"):
            out[f"{law}+{s}"] = Family(f"{law}+{s}", laws[law], s)
    # the reference correction dq (drc_fmu.control.correction): on the plain laws, on a shaped
    # trapezoid (the controller's built-in ZV/ZVD plan), and with the paper's delay beside it
    for name, profile in laws.items():
        out[f"corr-{name}"] = Family(f"corr-{name}", profile, None, "corr")
    for s in ("zv", "zvd"):
        out[f"corr-{s}"] = Family(f"corr-{s}", "trapezoidal", s, "corr")
    out["drc+corr"] = Family("drc+corr", "trapezoidal", None, "drc+corr")
    out["drc"] = Family("drc", "trapezoidal", None, "drc")
    for law in ("poly345", "cycloidal"):
        out[f"drc-{law}"] = Family(f"drc-{law}", laws[law], None, "drc")
    for s in ("zv", "zvd"):
        out[f"drc-{s}"] = Family(f"drc-{s}", "trapezoidal", s, "drc")
    return out


FAMILIES = _families()
"""Every family the study knows, by name."""
OPEN_LOOP = tuple(n for n, f in FAMILIES.items() if f.open_loop)
FEEDBACK = tuple(n for n, f in FAMILIES.items() if not f.open_loop)
SHAPED = tuple(n for n, f in FAMILIES.items() if f.shaper)


def family(method: dict) -> Family:
    """The `Family` of a method dict (ValueError naming the known ones when unknown)."""
    name = method.get("family")
    if name not in FAMILIES:
        raise ValueError(f"method family = {name!r} must be one of {', '.join(FAMILIES)}")
    return FAMILIES[name]


def paper_move():
    """The paper's maneuver (`drc_fmu.control.motion.PAPER_MOVE`)."""
    from drc_fmu.control.motion import PAPER_MOVE

    return PAPER_MOVE


@lru_cache(maxsize=None)
def nominal_mode() -> tuple[float, float]:
    """(omega [rad/s], zeta) of the nominal closed-loop first mode at 0.35 rad, the nominal shapers' design point."""
    from drc_fmu.control.shapers import closed_loop_first_mode

    w, z = closed_loop_first_mode()
    return float(w), float(z)


def first_mode_period() -> float:
    """Damped period of the nominal first mode [s] (the residual window's offset after a pulse)."""
    import math

    w, z = nominal_mode()
    return 2.0 * math.pi / (w * math.sqrt(1.0 - z * z))


def design_shaper(name: str, move=None):
    """The `Shaper` of shaper family `name` for `move` (default the paper's)."""
    from drc_fmu.control import shapers

    from .shaping import robust_shaper

    move = paper_move() if move is None else move
    if name in NOMINAL_SHAPERS:
        return shapers.design(name, *nominal_mode())
    return robust_shaper(name, move.q_start, move.q_end)


def with_shaper(method: dict, move=None) -> dict:
    """`method` with its family's impulse sequence as data (``"shaper": [[A, t], ...]``), if shaped
    by a planner (the correction families use the controller's built-in shaped plan instead)."""
    fam = family(method)
    if not fam.shaper or "shaper" in method or fam.feedback in ("corr", "drc+corr"):
        return method
    s = design_shaper(fam.shaper, move)
    return {**method, "shaper": [[float(a), float(t)] for a, t in zip(s.amplitudes, s.times)]}


def label(method: dict) -> str:
    """Short readable name of a method, e.g. "zvd T=0.70", "drc tuned" or "drc g=0.96 psi=0.001 I=0.15"."""
    f = method["family"]
    if f not in FAMILIES:
        return f"{f} (unknown family)"
    if FAMILIES[f].open_loop:
        return f"{f} T={method['t_motion']:.2f}"
    stretch = "" if abs(method["t_motion"] - paper_move().t_motion) < 1e-12 else f" T={method['t_motion']:.2f}"
    if method.get("preset"):
        return f"{f} {method['preset']}{stretch}"
    corr = " ".join(f"{k[len('dq_gain_'):] if k.startswith('dq_gain_') else k[3:]}={method[k]:g}"
                    for k in sorted(method) if k.startswith("dq_"))
    if FAMILIES[f].feedback == "corr":
        return f"{f} T={method['t_motion']:.2f} {corr}"
    if FAMILIES[f].feedback == "drc+corr":
        corr = " " + corr
    extra = f" r={method['gauge_ratio']:g}" if method.get("gauge_ratio", 1.0) != 1.0 else ""
    i_cut = f" I={method['I_cut']:g}" if "I_cut" in method else ""
    return f"{f} g={method['gain_scale']:g} psi={method['psi']:.2g}{i_cut}{extra}{stretch}{corr}"


def _shaper_of(method: dict):
    from drc_fmu.control.shapers import Shaper

    fam = family(method)
    if "shaper" not in method:
        return design_shaper(fam.shaper)
    pulses = method["shaper"]
    return Shaper(fam.shaper, tuple(float(a) for a, _ in pulses), tuple(float(t) for _, t in pulses))


def law_of(method: dict, move=None):
    """The planned `MotionLaw` of a method: the move (default the paper's) with its profile and duration."""
    from dataclasses import replace

    move = paper_move() if move is None else move
    return replace(move, profile=family(method).profile, t_motion=float(method["t_motion"]))


def drc_parameters(method: dict, move=None):
    """`DRCParameters` of a DRC method (paper preset "a"/"b"/"c", a tuned preset, or explicit gains)."""
    from dataclasses import replace

    from drc_fmu.control import design

    law = law_of(method, move)
    fam = family(method)
    overrides = {k: getattr(law, k) for k in ("q_start", "q_end", "t_start", "t_motion", "profile")}
    if fam.feedback in ("corr", "drc+corr"):
        overrides.update(dq_enabled=True, map_angle="measured", drc_enabled=fam.feedback == "drc+corr",
                         **{k: float(v) for k, v in method.items() if k.startswith("dq_")})
        if fam.shaper:
            w, z = nominal_mode()
            overrides.update(shaper=fam.shaper, shaper_omega=w, shaper_zeta=z)
        if fam.feedback == "corr":
            return design.parameter_set("b", **overrides)
    elif fam.shaper:
        overrides["plan"] = "input"
    if method.get("preset"):
        return replace(design.parameter_set(method["preset"]), **overrides)
    scale = float(method["gain_scale"])
    k_follower = follower_gain(design.parameter_set("b", gain_scale=scale)) * float(method.get("gauge_ratio", 1.0))
    extra = {"I_cut": float(method["I_cut"])} if "I_cut" in method else {}
    return design.parameter_set("b", gain_scale=scale, psi=float(method["psi"]), k_follower=k_follower,
                                **extra, **overrides)


def follower_gain(params) -> float:
    """k_follower of a `DRCParameters` (vector ``gains`` or scalar field, whichever it has)."""
    return float(params.gains[1]) if hasattr(params, "gains") else float(params.k_follower)


def reference_block(method: dict, sample_period: float = 1e-3, move=None):
    """(reference Block, reads the gauges?, planner Block feeding the DRC's plan inputs or None)."""
    from drc_fmu.control import planners

    fam = family(method)
    law = law_of(method, move)
    if fam.feedback in ("corr", "drc+corr"):
        from .loop import drc_block

        return drc_block(drc_parameters(method, move)), True, None
    plan = (planners.ShapedReference(law, _shaper_of(method), sample_period) if fam.shaper
            else planners.PlannedReference(law, sample_period))
    if fam.feedback:
        from .loop import drc_block

        planner = plan if fam.shaper and fam.feedback == "drc" else None   # the DRC's planner-input mode
        return drc_block(drc_parameters(method, move)), True, planner
    return plan, False, None


def planned_end(move=None) -> float:
    """Planned end of the move [s] (start + the paper's duration), the origin of the added time.

    For every method the paper's planned end (t_start + 0.6 s) is the origin: a stretched or
    shaped move pays for its extra duration in added time, like the DRC pays for its delay.
    """
    move = paper_move() if move is None else move
    return move.t_start + paper_move().t_motion
