"""The DRC closed loop in plain Python: the paper's experiment without FMI.

A `drc_fmu.control.drc.DelayedReferenceControl` block and a
`drc_fmu.plant.model.Plant` block coupled by the one coupling loop,
`drc_cosim.blocks.interconnect`, with the connection table of the paper's
scenario (`CONNECTIONS`, read from the ``[connections]`` of
``drc_fmu/paper/scenarios/paper_base.toml``: the wiring has that one home) and the
master's Jacobi rule at a fixed step: at every communication point t_k both
blocks read the other's outputs at t_k, then both advance to t_k + h. So a run
here is the co-simulation of the two FMUs, number for number (tested), and is
what the gain tuning, the comparison study and the tests use.

Data flow: plant.strain_crank, plant.strain_follower -> DRC (tau, l = t - tau)
-> DRC.q_ref -> plant (servo -> motor torque -> the flexible links) -> strains.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from drc_cosim.blocks import interconnect
from drc_cosim.signals import check_chain

from .control.drc import DelayedReferenceControl
from .plant.model import Plant

PAPER_BASE = Path(__file__).resolve().parent / "paper" / "scenarios" / "paper_base.toml"
"""The scenario every paper run extends; its ``[connections]`` is the paper's wiring."""

with open(PAPER_BASE, "rb") as _f:
    CONNECTIONS: dict[str, str | list[str]] = dict(tomllib.load(_f)["connections"])
"""The paper's wiring, "block.output" -> "block.input": the ``[connections]`` of `PAPER_BASE`."""
del _f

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
        As `drc_cosim.blocks.interconnect`: signal data (`drc_cosim.signals`,
        e.g. ``exogenous={"plant.torque_disturbance": {"kind": "pulse", ...}}``,
        as a scenario's ``[inputs]``) or callables.
    transform : mapping, optional
        More input transforms (a gauge bias, noise: data as a scenario's
        ``[transforms]``, or callables); with `tare` the tare is applied first.

    Returns
    -------
    dict of numpy.ndarray
        ``"time"`` and every recorded ``"block.signal"`` (default: all
        outputs of both blocks, e.g. ``"DRC.tau"``, ``"plant.q"``) at each
        communication point: the names and values of the master's CSV.
    """
    plant = Plant() if plant is None else plant
    controller = DelayedReferenceControl(drc_params, t0=start_time)
    transforms: dict = {f"DRC.{gauge}": [{"kind": "tare"}] for gauge in GAUGES} if tare else {}
    for ref, how in (transform or {}).items():
        if ref not in transforms:
            transforms[ref] = how
        elif callable(how):  # the tare as a function of the rest strain, then the user's function
            first = tare_transforms(plant, start_time)[ref]
            transforms[ref] = lambda value, f=how, g=first: f(g(value))
        else:
            transforms[ref] = transforms[ref] + check_chain(how, f"transform {ref}", transform=True)
    return interconnect({"DRC": controller, "plant": plant}, CONNECTIONS, step=h, stop_time=stop_time,
                        start_time=start_time, algorithm=algorithm, exogenous=exogenous, record=record,
                        transform=transforms or None)
