"""One closed-loop run of the study: reference Block + plant Block on `drc_cosim.blocks.interconnect`.

The coupling is the co-simulation master's (Jacobi, 1 ms communication step) with the paper's
wiring (`drc_fmu.closed_loop.CONNECTIONS`, the one home: the scenario's connection table), so a
study run is the paper job's run with another reference generator. The plant is the nonlinear ERLS
plant everywhere: the linear plant is not used by the study (no test shows its metrics within
2 % of the nonlinear plant's on these conditions, so the study does not rely on it).

A condition reaches the loop as data (`drc_fmu.study.conditions.inputs` / `transforms`: pulse,
constant and seeded noise specs of `drc_cosim.signals`), which `interconnect` evaluates exactly as the
co-simulation master evaluates a scenario's ``[inputs]`` and ``[transforms]``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

from drc_cosim.blocks import interconnect

from .conditions import CONTROLLER

PLANT_SIGNALS = ("q", "strain_crank", "strain_follower", "motor_torque")
REFERENCE_SIGNALS = ("q_ref", "tau")
STEP = 1e-3
"""Communication step [s]: the paper's 1 kHz outer loop."""


def plant_block(params=None, servo=None):
    """The nonlinear plant (`drc_fmu.plant.model.Plant`, a Block) for `params` and `servo`."""
    from drc_fmu.plant.model import Plant

    return Plant(params=params, servo=servo)


_NATIVE_UNAVAILABLE: list[str] = []


def drc_block(params):
    """The DRC controller for `params`, a Block (inputs ``strain_<gauge>`` [, ``q_plan``, ``qd_plan``]).

    The C law through ctypes (`drc_fmu.control.native_law.NativeControl`, the FMU's law): the same
    numbers as the Python `DelayedReferenceControl` bit for bit (tests/test_native_xval.py; a study's
    records with either are identical, tests/test_study.py) at a third of a DRC run's CPU time. Where the
    C law cannot be compiled (no C compiler) the Python law runs, with one warning per process, as the
    plant falls back to its Python model.
    """
    from drc_fmu.control.drc import DelayedReferenceControl

    if not _NATIVE_UNAVAILABLE:
        from drc_fmu.control.native_law import NativeControl
        from drc_fmu.native import NativeBuildError

        try:
            return NativeControl(params)
        except NativeBuildError as exc:
            _NATIVE_UNAVAILABLE.append(str(exc))
            warnings.warn(f"the C control law is unavailable ({exc}); the study runs the Python law",
                          RuntimeWarning, stacklevel=2)
    return DelayedReferenceControl(params)


def run_loop(reference, plant, feedback: bool, stop_time: float, *, inputs: Mapping | None = None,
             transforms: Mapping | None = None, planner=None) -> dict:
    """Couple `reference` (block "DRC") and `plant` (block "plant"); return the recorded signals.

    Parameters
    ----------
    reference, plant : Block
        The reference generator (DRC or open-loop planner) and the plant.
    feedback : bool
        True: the plant's gauges drive the reference block's strain inputs (the paper's wiring).
    stop_time : float
        End of the run [s] (start 0).
    inputs : mapping "block.input" -> signal specs, optional
        Exogenous inputs (`drc_fmu.study.conditions.inputs`), e.g. torque pulses.
    transforms : mapping "block.input" -> signal specs, optional
        Added to a connected value before it reaches the input (`conditions.transforms`: gauge
        bias and noise); only the controller sees them, the metrics use the plant's true strains.
    planner : Block, optional
        A planner (block "plan") whose ``q_ref``/``qd_ref`` feed the DRC's ``q_plan``/``qd_plan``
        inputs (the DRC in planner-input mode).

    Returns
    -------
    dict of numpy.ndarray
        ``time`` and ``plant.<signal>``, ``DRC.<signal>`` for `PLANT_SIGNALS`, `REFERENCE_SIGNALS`.
    """
    from drc_fmu.closed_loop import CONNECTIONS

    connections = {}
    for src, dst in CONNECTIONS.items():
        block, _, name = dst.partition(".")
        if block == CONTROLLER and (not feedback or name not in reference.inputs):
            continue
        connections[src] = dst
    if feedback and "q_meas" in reference.inputs:
        # the correction's strain maps at the measured angle: the encoder, beside the paper's wiring
        connections["plant.q"] = f"{CONTROLLER}.q_meas"
    exogenous = dict(inputs or {})
    transform = dict(transforms or {}) if feedback else {}
    blocks = {CONTROLLER: reference, "plant": plant}
    if planner is not None:
        blocks = {"plan": planner, **blocks}
        connections.update({"plan.q_ref": f"{CONTROLLER}.q_plan", "plan.qd_ref": f"{CONTROLLER}.qd_plan"})
    record = [f"plant.{s}" for s in PLANT_SIGNALS] + [f"{CONTROLLER}.{s}" for s in REFERENCE_SIGNALS]
    extra_outputs = [s for s in getattr(reference, "outputs", ()) if s == "dq" or s.startswith("strain_dyn_")]
    record += [f"{CONTROLLER}.{s}" for s in extra_outputs]
    return interconnect(blocks, connections, step=STEP, stop_time=stop_time,
                        exogenous=exogenous, record=record, transform=transform)

