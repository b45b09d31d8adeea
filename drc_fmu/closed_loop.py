"""The DRC closed loop in plain Python: `drc.DelayedReferenceControl` + `plant.Plant`.

The same coupling as the co-simulation master's Jacobi order at a fixed step:
at every communication point t_k both parts read the other's outputs at t_k,
then both advance to t_k + h. Used to tune the gains (`gain_scale_scan`), by
the tests that check the FMPy master against it, and by anyone who wants the
experiment without FMI.
"""

from __future__ import annotations

import numpy as np

from .control.drc import DelayedReferenceControl
from .plant.model import Plant

RECORDED = ("q", "qd", "strain_crank", "strain_follower", "strain_coupler", "motor_torque")


def simulate(drc_params, plant: Plant | None = None, stop_time: float = 4.0, h: float = 1e-3,
             tare: bool = False) -> dict:
    """Run the closed loop from t = 0 to `stop_time` [s] at communication step `h` [s].

    Parameters
    ----------
    drc_params : drc_fmu.control.drc.DRCParameters
        Controller (``drc_enabled = False`` gives the inner loop alone).
    plant : Plant, optional
        Default ``Plant()`` (nonlinear ERLS, default servo), reset before the run.
    tare : bool
        Feed the DRC the strains minus their values at t = 0 (gauges zeroed at
        rest) instead of the raw strains, which carry the static gravity strain.

    Returns
    -------
    dict of numpy.ndarray
        ``t`` and, at each t_k, the plant outputs of `RECORDED` and the DRC
        outputs ``q_ref``, ``qd_ref``, ``tau``, ``l``, ``beta``.
    """
    plant = Plant() if plant is None else plant
    plant.reset()
    controller = DelayedReferenceControl(drc_params)
    n = int(round(stop_time / h))
    drc_out = controller.outputs()
    plant_out = plant.output()
    offset = (plant_out["strain_crank"], plant_out["strain_follower"]) if tare else (0.0, 0.0)
    rows = np.empty((n + 1, len(RECORDED) + len(drc_out)))
    for k in range(n + 1):
        rows[k, :len(RECORDED)] = [plant_out[name] for name in RECORDED]
        rows[k, len(RECORDED):] = drc_out
        if k == n:
            break
        t = k * h
        strains = (plant_out["strain_crank"] - offset[0], plant_out["strain_follower"] - offset[1])
        q_ref = drc_out[0]
        drc_out = controller.step(t, h, strains)
        plant_out = plant.step(t, h, {"q_ref": q_ref})
    result = {"t": np.arange(n + 1) * h}
    for i, name in enumerate(RECORDED + DelayedReferenceControl.OUTPUTS):
        result[name] = rows[:, i]
    return result
