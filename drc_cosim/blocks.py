"""One interface for every dynamic block, and one function that couples blocks.

A block is a sampled input/output system with named signals, the shape of
python-control's ``NonlinearIOSystem`` for a co-simulation step:

``inputs``, ``outputs`` : tuple of str
    Signal names.
``reset(t0)``
    Back to the initial state at time ``t0`` [s].
``output() -> dict``
    The outputs at the current time, by name. No block of this project has
    direct feed-through: outputs at ``t`` depend on inputs before ``t`` only,
    which is what makes the Jacobi coupling below exact.
``step(t, h, inputs) -> dict``
    Advance from ``t`` by ``h`` [s] with ``inputs`` (a mapping by name, held
    over the step); return the outputs at ``t + h``.
``get_state()`` / ``set_state(state)``
    An opaque snapshot, restored bit-exactly.

:func:`interconnect` couples blocks with the same connection table as a
scenario file (``{"DRC.q_ref": "plant.q_ref", ...}``), the same exogenous
inputs and transforms (`drc_cosim.signals`) and the same loop as the
co-simulation master (`drc_cosim.loop.Loop`), so the plain-Python closed loop,
the tests, the tuning, the comparison study and the FMU runs are one loop. An
FMU is a block too (`drc_cosim.fmu_block.FmuBlock`), so Python blocks and FMUs
can be mixed in one call.

Optional, for speed: ``step_vector(t, h, *u) -> numpy array`` with u every
input in ``inputs`` order and the outputs in ``outputs`` order (the loop then
builds no dicts; an input nothing drives is passed as
``input_defaults[name]``, default 0.0).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .loop import ALGORITHMS, Loop, StepError

__all__ = ["ALGORITHMS", "Block", "interconnect"]


@runtime_checkable
class Block(Protocol):
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    def reset(self, t0: float = 0.0) -> None: ...

    def output(self) -> dict[str, float]: ...

    def step(self, t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]: ...

    def get_state(self) -> Any: ...

    def set_state(self, state: Any) -> None: ...


def interconnect(blocks: Mapping[str, Block], connections: Mapping[str, str | Sequence[str]], *,
                 step: float, stop_time: float, start_time: float = 0.0, algorithm: str = "jacobi",
                 exogenous: Mapping[str, Callable[[float], float] | Mapping | Sequence[Mapping]] | None = None,
                 record: Sequence[str] | None = None,
                 transform: Mapping[str, Callable[[float], float] | Mapping | Sequence[Mapping]] | None = None,
                 ) -> dict[str, np.ndarray]:
    """Simulate coupled blocks at a fixed communication step.

    Parameters
    ----------
    blocks : mapping of name -> Block
        Reset to `start_time` before the run. Order matters for Gauss-Seidel only.
    connections : mapping "block.output" -> "block.input" (or a list of them)
        The scenario's ``[connections]`` table.
    step, stop_time, start_time : float
        Communication step and time window [s]; the window is a whole number of steps.
    algorithm : {"jacobi", "gauss-seidel"}
        Jacobi: every block reads the others' outputs at t_k, then all advance
        (the master's default). Gauss-Seidel: blocks advance in order, each
        reading the newest outputs of the blocks before it.
    exogenous : mapping "block.input" -> signal data or callable of t [s], optional
        Inputs driven by a known signal (a disturbance, a recorded strain): the
        data of a scenario's ``[inputs]`` (`drc_cosim.signals`) or a function
        called once per step at t_k, its value held over the step.
    record : sequence of "block.signal", optional
        Signals to record (default: every output of every block); a driven
        input records what its wiring gives at t_k.
    transform : mapping "block.input" -> signal data or callable of the connected value, optional
        Applied to a connected value before it reaches the input (a gauge
        tare, a sensor bias, noise): a scenario's ``[transforms]`` chain, or a
        function of the value.

    Returns
    -------
    dict of numpy.ndarray
        ``"time"`` and every recorded ``"block.signal"`` at each communication point.

    Raises
    ------
    Exception
        Whatever a block raised, unchanged (the co-simulation master instead turns it into
        a failure report).
    """
    loop = Loop(blocks, connections, step=step, stop_time=stop_time, start_time=start_time,
                algorithm=algorithm, inputs=exogenous, transforms=transform, record=record)
    try:
        data = loop.run()
    except StepError as e:
        raise e.error from None
    result = {"time": data[:, 0]}
    for i, ref in enumerate(loop.columns):
        result[ref] = data[:, i + 1]
    return result
