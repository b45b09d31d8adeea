"""The methods compared: what generates the servo's position reference.

A method is a plain dict (it travels to Dask workers and into the results file):

``{"family": F, "t_motion": T, ...}``
    F in :data:`OPEN_LOOP` (a planned law, or the planned trapezoid through an input
    shaper) or :data:`FEEDBACK` (DRC on a planned law). T [s] is the planned duration of the
    law; the open-loop families are swept over it (stretching the move is how they buy
    vibration with time), the DRC families over their gains (the delay buys it).
DRC keys: ``gain_scale`` (``drc_fmu.control.design.parameter_set("b", gain_scale=...)``: k_i = sign_i x
gain_scale x 125; the paper presets use 0.48), ``psi``,
``I_cut`` [rad/s], ``gauge_ratio`` (k_follower / k_crank in magnitude; 1 in the paper).

Every reference generator is a Block (`drc_fmu.control.planners`, `DelayedReferenceControl`)
sampled at 1 ms; the shapers are designed on the NOMINAL closed-loop first mode whatever the
condition (the engineer does not know the error).
"""

from __future__ import annotations

from functools import lru_cache

OPEN_LOOP = ("trapezoid", "poly345", "cycloidal", "zv", "zvd", "ei")
FEEDBACK = ("drc", "drc-poly345", "drc-cycloidal", "drc-zv", "drc-zvd")
SHAPED_DRC = {"drc-zv": "zv", "drc-zvd": "zvd"}
"""DRC in planner-input mode fed by a shaped trapezoid: the shaper and the delay together."""
PROFILE = {"trapezoid": "trapezoidal", "poly345": "poly345", "cycloidal": "cycloidal",
           "zv": "trapezoidal", "zvd": "trapezoidal", "ei": "trapezoidal",
           "drc": "trapezoidal", "drc-poly345": "poly345", "drc-cycloidal": "cycloidal",
           "drc-zv": "trapezoidal", "drc-zvd": "trapezoidal"}


def paper_move():
    """The paper's maneuver (`drc_fmu.control.motion.PAPER_MOVE` when it exists)."""
    from drc_fmu.control import motion

    move = getattr(motion, "PAPER_MOVE", None)
    return move if move is not None else motion.MotionLaw()


@lru_cache(maxsize=None)
def nominal_mode() -> tuple[float, float]:
    """(omega [rad/s], zeta) of the nominal closed-loop first mode, the shapers' design point."""
    from drc_fmu.control.shapers import closed_loop_first_mode

    w, z = closed_loop_first_mode()
    return float(w), float(z)


def label(method: dict) -> str:
    """Short readable name of a method, e.g. "zvd T=0.70", "drc tuned" or "drc g=0.96 psi=0.001"."""
    f = method["family"]
    if f in OPEN_LOOP:
        return f"{f} T={method['t_motion']:.2f}"
    if f not in FEEDBACK:
        return f"{f} (unknown family)"
    stretch = "" if abs(method["t_motion"] - paper_move().t_motion) < 1e-12 else f" T={method['t_motion']:.2f}"
    if method.get("preset"):
        return f"{f} {method['preset']}{stretch}"
    extra = f" r={method['gauge_ratio']:g}" if method.get("gauge_ratio", 1.0) != 1.0 else ""
    return f"{f} g={method['gain_scale']:g} psi={method['psi']:.2g} I={method['I_cut']:g}{extra}{stretch}"


def drc_parameters(method: dict):
    """`DRCParameters` of a feedback method (paper preset "a"/"b"/"c" or explicit gains)."""
    from dataclasses import replace

    from drc_fmu.control import design

    overrides = dict(profile=PROFILE[method["family"]], t_motion=float(method["t_motion"]))
    if method["family"] in SHAPED_DRC:
        overrides["plan"] = "input"
    if method.get("preset"):
        return replace(design.parameter_set(method["preset"]), **overrides)
    scale = float(method["gain_scale"])
    k_follower = follower_gain(design.parameter_set("b", gain_scale=scale)) * float(method.get("gauge_ratio", 1.0))
    return design.parameter_set("b", gain_scale=scale, psi=float(method["psi"]), I_cut=float(method["I_cut"]),
                                k_follower=k_follower, **overrides)


def follower_gain(params) -> float:
    """k_follower of a `DRCParameters` (vector ``gains`` or scalar field, whichever it has)."""
    return float(params.gains[1]) if hasattr(params, "gains") else float(params.k_follower)


def reference_block(method: dict, sample_period: float = 1e-3):
    """(reference Block, reads the gauges?, planner Block feeding the DRC's plan inputs or None)."""
    from dataclasses import replace

    from drc_fmu.control import planners, shapers

    family = method["family"]
    if family not in OPEN_LOOP + FEEDBACK:
        raise ValueError(f"method family = {family!r} must be one of {', '.join(OPEN_LOOP + FEEDBACK)}")
    law = replace(paper_move(), profile=PROFILE[family], t_motion=float(method["t_motion"]))
    shaper_name = SHAPED_DRC.get(family, family)
    plan = None
    if shaper_name in shapers.SHAPERS:
        plan = planners.ShapedReference(law, shapers.design(shaper_name, *nominal_mode()), sample_period)
    elif family in OPEN_LOOP:
        plan = planners.PlannedReference(law, sample_period)
    if family in FEEDBACK:
        from .loop import drc_block

        return drc_block(drc_parameters(method)), True, plan if family in SHAPED_DRC else None
    return plan, False, None


def planned_end(method: dict) -> float:
    """Planned end of the move [s] (start + duration), the origin of the added time.

    For every family the paper's planned end (t_start + 0.6 s) is the origin: a stretched or
    shaped move pays for its extra duration in added time, like the DRC pays for its delay.
    """
    move = paper_move()
    return move.t_start + move.t_motion
