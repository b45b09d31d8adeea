"""The DRC closed loop in plain Python: the paper's experiment without FMI.

A `drc_fmu.control.drc.DelayedReferenceControl` block and a
`drc_fmu.plant.model.Plant` block coupled by the one coupling function,
`drc_cosim.blocks.interconnect`, with the connection table of the paper's
scenario (`CONNECTIONS`, the ``[connections]`` of
``drc_fmu/paper/scenarios/paper_base.toml``; a test keeps the two equal) and the
master's Jacobi rule at a fixed step: at every communication point t_k both
blocks read the other's outputs at t_k, then both advance to t_k + h. So a run
here is the co-simulation of the two FMUs, number for number (tested), and is
what the gain tuning, the comparison study and the tests use.

Data flow: plant.strain_crank, plant.strain_follower -> DRC (tau, l = t - tau)
-> DRC.q_ref -> plant (servo -> motor torque -> the flexible links) -> strains.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from drc_cosim.blocks import interconnect
from .control.drc import DelayedReferenceControl
from .plant.model import Plant

CONNECTIONS = {
    "DRC.q_ref": "plant.q_ref",
    "plant.strain_crank": "DRC.strain_crank",
    "plant.strain_follower": "DRC.strain_follower",
}
"""The paper's wiring, "block.output" -> "block.input", as in a scenario's ``[connections]``."""

GAUGES = ("strain_crank", "strain_follower")
"""Plant outputs the DRC reads (the paper's two gauges)."""


def tare_transforms(plant: Plant, start_time: float = 0.0) -> dict[str, Callable[[float], float]]:
    """Transforms that zero the DRC's gauges at rest: each strain minus its value at `start_time`.

    A tared gauge no longer carries the static gravity strain of the rest
    posture (it still sees how the gravity strain changes with the crank
    angle). For `interconnect`'s ``transform``; `plant` is reset here to read
    its rest strains.
    """
    plant.reset(start_time)
    rest = plant.output()
    return {f"DRC.{gauge}": (lambda value, zero=rest[gauge]: value - zero) for gauge in GAUGES}


def simulate(drc_params, plant: Plant | None = None, stop_time: float = 4.0, h: float = 1e-3,
             tare: bool = False, *, start_time: float = 0.0, algorithm: str = "jacobi",
             exogenous: Mapping[str, Callable[[float], float]] | None = None,
             transform: Mapping[str, Callable[[float], float]] | None = None,
             record: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """Run the closed loop from `start_time` to `stop_time` [s] at communication step `h` [s].

    Parameters
    ----------
    drc_params : drc_fmu.control.parameters.DRCParameters
        Controller (``drc_enabled = False`` gives the inner loop alone: the
        planned reference passes through untouched).
    plant : Plant, optional
        Default ``Plant()`` (nonlinear ERLS, default servo); reset before the run.
    tare : bool
        Feed the DRC the strains minus their values at rest (`tare_transforms`) instead
        of the raw strains, which carry the static gravity strain.
    algorithm, exogenous, record
        As `drc_cosim.blocks.interconnect` (e.g. ``exogenous=
        {"plant.torque_disturbance": f}``).
    transform : mapping, optional
        More input transforms (a gauge bias, noise); with `tare` the
        tare is applied first.

    Returns
    -------
    dict of numpy.ndarray
        ``"time"`` and every recorded ``"block.signal"`` (default: all
        outputs of both blocks, e.g. ``"DRC.tau"``, ``"plant.q"``) at each
        communication point: the names and values of the master's CSV.
    """
    plant = Plant() if plant is None else plant
    controller = DelayedReferenceControl(drc_params, t0=start_time)
    transforms = tare_transforms(plant, start_time) if tare else {}
    for ref, function in (transform or {}).items():
        first = transforms.get(ref)
        transforms[ref] = function if first is None else (lambda value, f=function, g=first: f(g(value)))
    return interconnect({"DRC": controller, "plant": plant}, CONNECTIONS, step=h, stop_time=stop_time,
                        start_time=start_time, algorithm=algorithm, exogenous=exogenous, record=record,
                        transform=transforms or None)
