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
scenario file (``{"DRC.q_ref": "plant.q_ref", ...}``) and the same stepping
rule as the co-simulation master (`drc_cosim.master`), so the plain-Python closed
loop, the tests, the tuning and the comparison study all run one loop.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

ALGORITHMS = ("jacobi", "gauss-seidel")


@runtime_checkable
class Block(Protocol):
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    def reset(self, t0: float = 0.0) -> None: ...

    def output(self) -> dict[str, float]: ...

    def step(self, t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]: ...

    def get_state(self) -> Any: ...

    def set_state(self, state: Any) -> None: ...


def split_name(ref: str) -> tuple[str, str]:
    """``"plant.q_ref"`` -> ``("plant", "q_ref")``."""
    block, dot, signal = ref.partition(".")
    if not dot or not block or not signal:
        raise ValueError(f"signal {ref!r} must be written 'block.signal'")
    return block, signal


def _wiring(blocks: Mapping[str, Block], connections: Mapping[str, str | Sequence[str]],
            exogenous: Mapping[str, Callable[[float], float]]):
    """Per block: list of (input name, source) with source ("block", "signal") or a callable of t."""
    sources: dict[str, dict[str, Any]] = {name: {} for name in blocks}

    def target(ref: str, what: str):
        name, signal = split_name(ref)
        if name not in blocks:
            raise KeyError(f"{what} {ref!r}: no block {name!r}; blocks are {', '.join(blocks)}")
        if signal not in blocks[name].inputs:
            raise KeyError(f"{what} {ref!r}: {name} has no input {signal!r}; "
                           f"its inputs are {', '.join(blocks[name].inputs)}")
        if signal in sources[name]:
            raise ValueError(f"{ref} is driven twice")
        return name, signal

    for src, dsts in connections.items():
        name, signal = split_name(src)
        if name not in blocks or signal not in blocks[name].outputs:
            outs = ", ".join(f"{b}.{o}" for b, blk in blocks.items() for o in blk.outputs)
            raise KeyError(f"connection source {src!r} is not a block output; outputs are {outs}")
        for dst in [dsts] if isinstance(dsts, str) else dsts:
            b, s = target(dst, "connection target")
            sources[b][s] = (name, signal)
    for dst, function in exogenous.items():
        b, s = target(dst, "exogenous input")
        sources[b][s] = function
    return {name: tuple(wires.items()) for name, wires in sources.items()}


def interconnect(blocks: Mapping[str, Block], connections: Mapping[str, str | Sequence[str]], *,
                 step: float, stop_time: float, start_time: float = 0.0, algorithm: str = "jacobi",
                 exogenous: Mapping[str, Callable[[float], float]] | None = None,
                 record: Sequence[str] | None = None,
                 transform: Mapping[str, Callable[[float], float]] | None = None) -> dict[str, np.ndarray]:
    """Simulate coupled blocks at a fixed communication step.

    Parameters
    ----------
    blocks : mapping of name -> Block
        Reset to `start_time` before the run. Order matters for Gauss-Seidel only.
    connections : mapping "block.output" -> "block.input" (or a list of them)
        The scenario's ``[connections]`` table.
    step, stop_time, start_time : float
        Communication step and time window [s]; ``round((stop - start) / step)`` steps.
    algorithm : {"jacobi", "gauss-seidel"}
        Jacobi: every block reads the others' outputs at t_k, then all advance
        (the master's default). Gauss-Seidel: blocks advance in order, each
        reading the newest outputs of the blocks before it.
    exogenous : mapping "block.input" -> callable of t [s], optional
        Inputs driven by a known signal (a disturbance, a recorded strain).
    record : sequence of "block.signal", optional
        Outputs to record (default: every output of every block).
    transform : mapping "block.input" -> callable of the connected value, optional
        Applied to a connected value before it reaches the input (a gauge
        tare, a sensor bias, noise): the coupling stays one loop.

    Returns
    -------
    dict of numpy.ndarray
        ``"time"`` and every recorded ``"block.signal"`` at each communication point.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm = {algorithm!r}: must be one of {', '.join(ALGORITHMS)}")
    if not step > 0.0:
        raise ValueError(f"step = {step!r} s must be > 0")
    wiring = _wiring(blocks, connections, exogenous or {})
    transform = dict(transform or {})
    for ref in transform:
        b, s = split_name(ref)
        if b not in blocks or s not in blocks[b].inputs:
            raise KeyError(f"transform target {ref!r} is not a block input")
    record = list(record) if record is not None else [f"{b}.{o}" for b, blk in blocks.items() for o in blk.outputs]
    columns = [split_name(ref) for ref in record]
    for b, s in columns:
        if b not in blocks or s not in blocks[b].outputs:
            raise KeyError(f"cannot record {b}.{s}: not a block output")

    n = int(round((stop_time - start_time) / step))
    for blk in blocks.values():
        blk.reset(start_time)
    latest = {name: dict(blk.output()) for name, blk in blocks.items()}
    data = np.empty((n + 1, len(columns)))
    names = list(blocks)
    funcs = {(b, s): transform[f"{b}.{s}"] for b in names for s in blocks[b].inputs if f"{b}.{s}" in transform}

    def gather(name, t, view):
        values = {}
        for signal, source in wiring[name]:
            value = source(t) if callable(source) else view[source[0]][source[1]]
            f = funcs.get((name, signal))
            values[signal] = f(value) if f is not None else value
        return values

    for k in range(n + 1):
        data[k] = [latest[b][s] for b, s in columns]
        if k == n:
            break
        t = start_time + k * step
        if algorithm == "jacobi":
            frozen = {name: latest[name] for name in names}
            new = {name: blocks[name].step(t, step, gather(name, t, frozen)) for name in names}
            latest = new
        else:
            for name in names:
                latest[name] = blocks[name].step(t, step, gather(name, t, latest))
    result = {"time": start_time + np.arange(n + 1) * step}
    for i, ref in enumerate(record):
        result[ref] = data[:, i]
    return result
