"""One closed-loop run of the study: reference Block + plant Block on `drc_cosim.blocks.interconnect`.

The coupling is the co-simulation master's (Jacobi, 1 ms communication step) with the paper's
wiring (`drc_fmu.closed_loop.CONNECTIONS`, the one home: the scenario's connection table), so a
study run is the paper job's run with another reference generator. The plant is the nonlinear ERLS
plant everywhere: the linear plant is not used by the study (no test shows its metrics within
2 % of the nonlinear plant's on these conditions, so the study does not rely on it).

A condition reaches the loop as data (`drc_fmu.study.conditions.inputs` / `transforms`: pulse,
constant and seeded noise specs), evaluated here exactly as the co-simulation master evaluates a
scenario's ``[inputs]`` and ``[transforms]`` (:func:`signal` / :func:`transform`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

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


def drc_block(params):
    """`DelayedReferenceControl(params)`, a Block (inputs ``strain_<gauge>`` [, ``q_plan``, ``qd_plan``])."""
    from drc_fmu.control.drc import DelayedReferenceControl

    return DelayedReferenceControl(params)


# -- signal specs (plain data) -> functions ----------------------------------------------------------

def _as_list(specs):
    return [specs] if isinstance(specs, Mapping) else list(specs)


def signal(specs, step: float = STEP, start_time: float = 0.0):
    """A function of t [s] summing the signal specs (``pulse``, ``step``, ``constant``, ``noise``).

    Noise: ``default_rng(seed).standard_normal()`` drawn once per communication step index
    k = round((t - start_time) / step), the same number on every master.
    """
    try:
        from drc_cosim.signals import signal_function
    except ImportError:   # the library's evaluator, when present, is the one home of the semantics
        signal_function = None
    if signal_function is not None:
        return signal_function(specs, step=step, start_time=start_time)
    parts = [_one(s, step, start_time) for s in _as_list(specs)]
    return lambda t: sum(p(t) for p in parts)


def _one(spec, step, start_time):
    kind = spec.get("kind")
    if kind == "constant":
        v = float(spec["value"])
        return lambda t: v
    if kind == "pulse":
        a, t0, t1 = float(spec["amplitude"]), float(spec["start"]), float(spec["start"]) + float(spec["duration"])
        return lambda t: a if t0 <= t < t1 - 1e-12 else 0.0
    if kind == "step":
        a, t0 = float(spec["amplitude"]), float(spec["start"])
        return lambda t: a if t >= t0 - 1e-12 else 0.0
    if kind == "noise":
        std, rng, drawn = float(spec["std"]), np.random.default_rng(int(spec["seed"])), []

        def noise(t):
            k = int(round((t - start_time) / step))
            while len(drawn) <= k:
                drawn.append(float(rng.standard_normal()))
            return std * drawn[k]
        return noise
    raise ValueError(f"signal kind = {kind!r} must be one of constant, pulse, step, noise")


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
    exogenous = {k: signal(v) for k, v in (inputs or {}).items()}
    transform = {}
    if feedback:
        for k, specs in (transforms or {}).items():
            extra = signal(specs)
            # a transform sees the connected value; the extra signal is a function of the step's time
            transform[k] = _Added(extra)
    blocks = {CONTROLLER: reference, "plant": plant}
    if planner is not None:
        blocks = {"plan": planner, **blocks}
        connections.update({"plan.q_ref": f"{CONTROLLER}.q_plan", "plan.qd_ref": f"{CONTROLLER}.qd_plan"})
    record = [f"plant.{s}" for s in PLANT_SIGNALS] + [f"{CONTROLLER}.{s}" for s in REFERENCE_SIGNALS]
    extra_outputs = [s for s in ("dq", "strain_dynamic") if s in getattr(reference, "outputs", ())]
    record += [f"{CONTROLLER}.{s}" for s in extra_outputs]
    for f in transform.values():
        f.k = 0
    return interconnect(blocks, connections, step=STEP, stop_time=stop_time,
                        exogenous=exogenous, record=record, transform=transform)


class _Added:
    """value -> value + extra(t_k), t_k the communication point of the k-th call (one call per step)."""

    def __init__(self, extra):
        self.extra, self.k = extra, 0

    def __call__(self, value):
        t = self.k * STEP
        self.k += 1
        return value + self.extra(t)
