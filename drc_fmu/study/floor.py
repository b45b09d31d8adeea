"""The quasi-static peak floor: the dynamic strain an infinitely well damped arm would still see.

A controller can remove vibration, not the bending that the move's own inertia loads cause. With
every elastic mode critically over-damped the links follow the planned rigid motion q(t)
quasi-statically: the elastic equations of the ERLS model (`drc_fmu.mechanics.fourbar.FourBar`,
M_gen x'' = f(x, x') + b torque, x = [u; q]) with u' = u'' = 0 give

    K_ff(q) u = f_u(q, q', u = 0) - M_uq(q) q'',

gravity, the centrifugal and Coriolis loads of q' and the inertial load of q'' on the links; the
gauge strain of that u minus the static (gravity) strain at q is the quasi-static dynamic strain.
Its peak over the planned move (:func:`quasi_static_peak`) is the floor of the study's peak metric
for that law and duration: no reference generator that follows the plan can go below it, and one
that arrives later can only use a longer plan. :func:`floor_curve` gives it against added time
(a law of duration T arrives T - 0.6 s after the paper's planned end, servo lag aside), and the
Pareto figures draw the lowest floor of the study's laws at each added time.

The crank is taken to follow the plan exactly (the servo's few-ms lag is neglected), on the
nominal plant or the condition's (`params`). The elastic equations are solved linearly, with the
unloaded stiffness K_ff: the links' geometric stiffness (`FourBarParams.geometric_stiffness`) moves
the quasi-static strain by a few per mille (`drc_fmu.control.strain_maps.quasi_static_deflection`
solves it exactly) at four times the cost, and the floor is a reference line on the figures.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np

LAWS = ("trapezoidal", "poly345", "cycloidal")
SAMPLES = 121
"""Points per move at which the quasi-static strain is evaluated (every 5 ms of a 0.6 s move; the
peak moves by < 0.5 % against 481 points on the paper's laws, tests/test_study_floor.py)."""


def quasi_static_strain(law, params=None, samples: int = SAMPLES):
    """(t [s], quasi-static dynamic strain (samples, 3) [1]) of the gauges (crank, follower, coupler).

    `law` is a `MotionLaw` (positions, speeds and accelerations in its time); `params` a
    `FourBarParams` (default nominal).

    The samples are at the same fractions i / (samples - 1) of every move, so the crank angles are the
    law's, whatever its duration: what depends on the angle alone (the stiffness K_ff, the static
    deflection, the gauge rows) is computed once per law shape and end points (`_at_angles`) at the
    angles of the unit-duration law, and a duration costs one evaluation of the loads and one solve per
    sample. (The angles of a law of another duration differ from those by rounding, < 1e-13 relative.)
    """
    t = np.linspace(law.t_start, law.t_end, samples)
    _, qd, qdd = law.evaluate(t)
    model, q, k_ff, u_static, rows = _at_angles(replace(law, t_start=0.0, t_motion=1.0), params, samples)
    e = model.n_elastic
    zero = np.zeros(e)
    out = np.empty((samples, 3))
    for i in range(samples):
        m_gen, f = model.evaluate(q[i], qd[i], zero, zero)
        u = np.linalg.solve(k_ff[i], f[:e] - m_gen[:e, e] * qdd[i])
        out[i] = rows[i] @ (u - u_static[i])
    return t, out


@lru_cache(maxsize=32)
def _at_angles(unit, params, samples: int):
    """(model, crank angles [rad], K_ff, static deflection, gauge rows) at the `samples` angles of the
    move `unit` (a `MotionLaw` from t = 0 over 1 s)."""
    from drc_fmu.mechanics.fourbar_params import FourBarParams
    from drc_fmu.plant import prepared

    q = unit.evaluate(np.linspace(0.0, 1.0, samples))[0]
    # the plants' own (shared, read-only) model of these parameters, not another copy of it
    model = prepared.four_bar(prepared.validated(params or FourBarParams()))
    e = model.n_elastic
    zero = np.zeros(e)
    k_ff, u_static, rows = [], [], []
    for qi in q:
        _, kt = model.tangent(qi, 0.0, zero, zero)
        k_ff.append(kt[:e, :e])
        u_static.append(np.linalg.solve(k_ff[-1], model.evaluate(qi, 0.0, zero, zero)[1][:e]))
        rows.append(model.strain_rows(qi))
    return model, q, k_ff, u_static, rows


@lru_cache(maxsize=None)
def quasi_static_peak(profile: str, t_motion: float, q_start: float = 0.0, q_end: float = 0.7,
                      params=None) -> tuple[float, float]:
    """Peak |quasi-static dynamic strain| (crank, follower) [1] of a law of `profile` over `t_motion` [s]."""
    from drc_fmu.control.motion import PAPER_MOVE

    law = replace(PAPER_MOVE, profile=profile, t_motion=float(t_motion), q_start=q_start, q_end=q_end)
    _, eps = quasi_static_strain(law, params)
    peak = np.max(np.abs(eps), axis=0)
    return float(peak[0]), float(peak[1])


def floor_curve(added, q_start: float = 0.0, q_end: float = 0.7, params=None, t_planned: float = 0.6):
    """Per added time [s] in `added`: the lowest quasi-static peak (crank, follower) [1] over `LAWS`.

    A move of duration T = `t_planned` + added is the longest plan arriving within that added time.
    """
    out = []
    for a in added:
        t = t_planned + float(a)
        if t <= 0:
            out.append((float("nan"), float("nan")))
            continue
        peaks = [quasi_static_peak(p, round(t, 6), q_start, q_end, params) for p in LAWS]
        out.append((min(p[0] for p in peaks), min(p[1] for p in peaks)))
    return np.asarray(out)


def record(path) -> dict:
    """Write the floor of each law at 0.6, 0.7 and 0.8 s (crank, follower [1]) as JSON to `path`."""
    import json
    from pathlib import Path

    out = {"command": f"python -m drc_fmu.study.floor {path}"}
    for law in LAWS:
        for t in (0.6, 0.7, 0.8):
            c, f = quasi_static_peak(law, t)
            out[f"{law}_{round(t * 1000)}ms"] = {"crank": c, "follower": f}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return out


if __name__ == "__main__":
    import sys

    if len(sys.argv) != 2:
        raise SystemExit("usage: python -m drc_fmu.study.floor OUT.json")
    record(sys.argv[1])
