"""One closed-loop run of the study: reference Block + plant Block on `drc_fmu.blocks.interconnect`.

The coupling is the co-simulation master's (Jacobi, 1 ms communication step), so a study run
is the paper job's run with another reference generator. The plant is the nonlinear ERLS
plant everywhere: the linear plant is not used by the study (no test shows its metrics within
2 % of the nonlinear plant's on these conditions, so the study does not rely on it).
"""

from __future__ import annotations

from collections.abc import Mapping

from drc_fmu.blocks import interconnect

PLANT_SIGNALS = ("q", "strain_crank", "strain_follower", "motor_torque")
REFERENCE_SIGNALS = ("q_ref", "tau")
STEP = 1e-3
"""Communication step [s]: the paper's 1 kHz outer loop."""


class _PlantAsBlock:
    """The plant as a Block, for a `Plant` that predates the Block interface (step(t, h, q_ref, d))."""

    inputs = ("q_ref", "torque_disturbance")

    def __init__(self, plant):
        from drc_fmu.plant.model import OUTPUTS

        self.plant = plant
        self.outputs = OUTPUTS

    def reset(self, t0=0.0):
        self.plant.reset()

    def output(self):
        return dict(self.plant.outputs)

    def step(self, t, h, inputs: Mapping):
        return self.plant.step(t, h, inputs["q_ref"], inputs.get("torque_disturbance", 0.0))

    def get_state(self):
        return self.plant.state()

    def set_state(self, state):
        self.plant.set_state(state)


class _DRCAsBlock:
    """`DelayedReferenceControl` as a Block, for a version that predates the Block interface."""

    inputs = ("strain_crank", "strain_follower")

    def __init__(self, controller):
        self.controller = controller
        self.outputs = tuple(controller.OUTPUTS)

    def reset(self, t0=0.0):
        self.controller.reset(t0)

    def output(self):
        return dict(zip(self.outputs, self.controller.outputs()))

    def step(self, t, h, inputs: Mapping):
        out = self.controller.step(t, h, (inputs["strain_crank"], inputs["strain_follower"]))
        return dict(zip(self.outputs, out))

    def get_state(self):
        return self.controller.get_state()

    def set_state(self, state):
        self.controller.set_state(state)


def _is_block(obj) -> bool:
    return hasattr(obj, "inputs") and hasattr(obj, "output") and callable(getattr(obj, "output"))


def plant_block(params=None, servo=None):
    """The nonlinear plant for `params` (`FourBarParams`) and `servo` (`ServoGains`) as a Block."""
    from drc_fmu.plant.model import Plant

    plant = Plant(params=params, servo=servo)
    return plant if _is_block(plant) else _PlantAsBlock(plant)


def drc_block(params):
    """`DelayedReferenceControl(params)` as a Block."""
    from drc_fmu.control.drc import DelayedReferenceControl

    controller = DelayedReferenceControl(params)
    return controller if _is_block(controller) else _DRCAsBlock(controller)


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
