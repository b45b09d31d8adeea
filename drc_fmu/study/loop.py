"""One closed-loop run of the study: reference Block + plant Block on `drc_cosim.blocks.interconnect`.

The coupling is the co-simulation master's (Jacobi, 1 ms communication step), so a study run
is the paper job's run with another reference generator. The plant is the nonlinear ERLS
plant everywhere: the linear plant is not used by the study (no test shows its metrics within
2 % of the nonlinear plant's on these conditions, so the study does not rely on it).
"""

from __future__ import annotations

from collections.abc import Mapping

from drc_cosim.blocks import interconnect

PLANT_SIGNALS = ("q", "strain_crank", "strain_follower", "motor_torque")
REFERENCE_SIGNALS = ("q_ref", "tau")
STEP = 1e-3
"""Communication step [s]: the paper's 1 kHz outer loop."""


def plant_block(params=None, servo=None):
    """The nonlinear plant (`drc_fmu.plant.model.Plant`, a Block) for `params` and `servo`."""
    from drc_fmu.plant.model import Plant

    return Plant(params=params, servo=servo)


def drc_block(params):
    """`DelayedReferenceControl(params)`, a Block (inputs ``strain_<gauge>`` [, ``q_plan``, ``qd_plan``])."""
    from drc_fmu.control.drc import DelayedReferenceControl

    return DelayedReferenceControl(params)


def run_loop(reference, plant, feedback: bool, stop_time: float, *, disturbance=None,
             gauge_transform: Mapping | None = None, planner=None) -> dict:
    """Couple `reference` (block "DRC") and `plant` (block "plant"); return the recorded signals.

    Parameters
    ----------
    reference, plant : Block
        The reference generator (DRC or open-loop planner) and the plant.
    feedback : bool
        True: the plant's gauges drive the reference block's strain inputs.
    stop_time : float
        End of the run [s] (start 0).
    disturbance : callable of t, optional
        Torque disturbance at the crank [N.m].
    gauge_transform : mapping input name -> f(true strain), optional
        What the DRC measures (bias, noise); the metrics use the plant's true strains.
    planner : Block, optional
        A planner (block "plan") whose ``q_ref``/``qd_ref`` feed the DRC's ``q_plan``/``qd_plan``
        inputs (the DRC in planner-input mode).

    Returns
    -------
    dict of numpy.ndarray
        ``time`` and ``plant.<signal>``, ``DRC.<signal>`` for `PLANT_SIGNALS`, `REFERENCE_SIGNALS`.
    """
    connections = {"DRC.q_ref": "plant.q_ref"}
    if feedback:
        connections.update({"plant.strain_crank": "DRC.strain_crank", "plant.strain_follower": "DRC.strain_follower"})
    exogenous = {"plant.torque_disturbance": disturbance} if disturbance is not None else {}
    transform = {f"DRC.{k}": f for k, f in (gauge_transform or {}).items()} if feedback else {}
    blocks = {"DRC": reference, "plant": plant}
    if planner is not None:
        blocks = {"plan": planner, **blocks}
        connections.update({"plan.q_ref": "DRC.q_plan", "plan.qd_ref": "DRC.qd_plan"})
    record = [f"plant.{s}" for s in PLANT_SIGNALS] + [f"DRC.{s}" for s in REFERENCE_SIGNALS]
    return interconnect(blocks, connections, step=STEP, stop_time=stop_time,
                        exogenous=exogenous, record=record, transform=transform)
