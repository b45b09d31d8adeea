"""Write fmus/examples/strains.csv: gauge strains to replay through the DRC FMU.

A synthetic record, not a measurement: what the two gauges of the linearized
four-bar (q_e = 0.35 rad, default parameters) read when the crank follows the
paper's planned maneuver exactly with no DRC (0 -> 0.7 rad in 0.6 s from
t = 0.5 s, trapezoidal speed): the static gravity strain plus the response of
the first elastic mode to the crank acceleration,

    eta'' + 2 zeta omega_1 eta' + omega_1^2 eta = -(phi_1^T M_ER) q''(t),
    eps = strain_static + C phi_1 eta,

with zeta from the Rayleigh damping of docs/design.md §2 (eta = 1 1/s, lambda = 4.5e-5 s).
Also writes fmus/examples/planner_inputs.csv, the same record plus the plan as a user's planner
would write it for a planner-input DRC FMU (columns time, strain_crank, strain_follower, q_plan,
qd_plan: the paper's move sampled at the same instants).
Run: python fmus/examples/make_strains.py
"""

from pathlib import Path

import numpy as np
from scipy.signal import lsim

from drc_fmu.control.design import model_data
from drc_fmu.control.motion import PAPER_MOVE
from drc_fmu.mechanics.fourbar import FourBar
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS, PAPER_Q_E, FourBarParams

RAYLEIGH = (1.0, 4.5e-5)          # eta [1/s], lambda [s]
T_END, DT = 3.0, 1e-3


def main(path=Path(__file__).with_name("strains.csv")):
    lin = FourBar(FourBarParams(elements=PAPER_ELEMENTS)).linearize(PAPER_Q_E)
    data = model_data(lin)
    w = data["omega_1"]
    zeta = RAYLEIGH[0] / (2 * w) + RAYLEIGH[1] * w / 2
    # fine time grid for the ODE, then sampled at DT (the jumps of q'' are resolved)
    t = np.linspace(0.0, T_END, int(round(T_END / DT)) * 20 + 1)
    qdd = PAPER_MOVE.acceleration(t)
    system = ([-data["phi1_M_ER"]], [1.0, 2 * zeta * w, w * w])
    _, eta, _ = lsim(system, qdd, t)
    eps = np.asarray(lin.strain_static[:2])[None, :] + np.outer(eta, data["C_phi1"])
    every = slice(None, None, 20)
    table = np.column_stack([t[every], eps[every]])
    np.savetxt(path, table, delimiter=",", fmt=("%.4f", "%.9e", "%.9e"),
               header="time,strain_crank,strain_follower", comments="")
    print(f"wrote {path}: {len(table)} rows, zeta_1 = {zeta:.4f}, omega_1 = {w:.2f} rad/s, "
          f"peak dynamic crank strain {np.max(np.abs(eps[:, 0] - lin.strain_static[0])):.3g}")
    plan = np.array([PAPER_MOVE.at(x) for x in t[every]])
    planner = path.with_name("planner_inputs.csv")
    np.savetxt(planner, np.column_stack([table, plan]), delimiter=",", fmt=("%.4f", "%.9e", "%.9e", "%.17g", "%.17g"),
               header="time,strain_crank,strain_follower,q_plan,qd_plan", comments="")
    print(f"wrote {planner}: the same strains and the planned move")


if __name__ == "__main__":
    main()
