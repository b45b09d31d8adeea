"""The coupling loop: blocks -- Python objects or FMUs -- advanced together on a fixed grid.

One loop serves `drc_cosim.blocks.interconnect` (Python use: the tests, the study) and the
FMU master (`drc_cosim.master`, which adds FMU policy on top: CSV streaming, Ctrl-C,
failure attribution with the FMU's last log line). So a scenario's wiring, its exogenous
inputs and transforms (`drc_cosim.signals`) and its exchange order mean the same numbers
on Python blocks and on FMUs.

Stepping rule, on the grid t_k = start_time + k step (an integer counter: no drift):

- ``jacobi``: every block gets its inputs from the values all blocks had at t_k, then all
  advance to t_k+1. Exact for blocks without direct feed-through, independent of order.
- ``gauss-seidel``: the blocks advance one after the other in the order given; each reads
  the newest values, so a later block sees t_k+1 outputs of the earlier ones.

An input is driven by a connection (possibly through a transform chain ``a x + b_k``), by
an exogenous signal (data or a Python callable of t) or by nothing (it keeps whatever the
block holds). Row k of the record holds, at t_k, every recorded output as the block gave
it; a recorded driven input holds what its wiring gives at t_k (the source's value through
its transform, or the signal's value), which under Jacobi is exactly what the block is
given for the step from t_k.

Cost: the values move as Python floats in lists (for the handful of signals of a control loop
3-5x cheaper per value than numpy indexing); an FMU port gathers its inputs, calls
fmi2SetReal, fmi2DoStep and fmi2GetReal on arrays built once, in one Python frame. A record
row is appended flat, ``[t, every read value]``, and the recorded columns are picked from a
chunk of rows at once into a record preallocated in blocks of up to `Loop.RECORD_BLOCK` rows.
What the master adds over a bare hand-written loop is measured by
``benchmarks/bench_master.py --callgrind`` (docs/design.md §5 quotes it).

(Over 400 lines on purpose: the wiring resolution, the record layout and the two stepping loops
share their index tables; split, the exchange rule would be written in two places.)
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from operator import itemgetter

import numpy as np

from .errors import CosimError, UnknownNameError, suggest
from .naming import record_names, split_name, wire
from .signals import Chain, check_chain

__all__ = ["ALGORITHMS", "Loop", "StepError"]

ALGORITHMS = ("jacobi", "gauss-seidel")
"""The exchange orders, for Python blocks and FMUs alike."""


class StepError(Exception):
    """A block failed while the loop was calling it.

    Attributes
    ----------
    block : str or None
        The block being called (None: the loop itself, e.g. an exogenous callable or Ctrl-C).
    steps : int
        Steps completed; rows 0 .. steps of the record are valid.
    error : BaseException
        What was raised.
    function : str
        The FMI function (``error.function`` when the block is an FMU) or the block method.
    """

    def __init__(self, block: str | None, steps: int, error: BaseException, function: str):
        super().__init__(block, steps, error, function)
        self.block, self.steps, self.error, self.function = block, steps, error, function

    def __str__(self) -> str:
        who = f"block {self.block!r}" if self.block else "the loop"
        return f"{who}, {self.function}, after {self.steps} steps: {type(self.error).__name__}: {self.error}"


class PortFailure(Exception):
    """Raised by a port's step: block `name` raised `error` (the loop turns it into a StepError)."""

    def __init__(self, name: str, error: BaseException):
        super().__init__(name, error)
        self.name, self.error = name, error


def _getter(keys: Sequence) -> Callable:
    """``f(x) -> tuple`` of ``x[key]`` for `keys` (also for one key or none)."""
    if not keys:
        return lambda x: ()
    if len(keys) == 1:
        key = keys[0]
        return lambda x: (x[key],)
    return itemgetter(*keys)


class _PythonPort:
    """A Python Block in the loop: its inputs by name in, the values the loop reads out.

    A block with ``step_vector(t, h, *u)`` (u: every input in ``inputs`` order; outputs as
    an array in ``outputs`` order) is called that way, without dicts; an input nothing
    drives is then passed as ``block.input_defaults[name]``, else 0.0.
    """

    def __init__(self, name: str, block, driven: Sequence[str], reads: Sequence[str]):
        self.name, self.block = name, block
        self.driven, self.reads = tuple(driven), tuple(reads)
        outputs = list(block.outputs)
        self._pick = _getter([outputs.index(r) for r in self.reads])
        self._pick_dict = _getter(list(self.reads))
        vector = getattr(block, "step_vector", None)
        self.step = self._step_dict
        if vector is not None:
            order = list(block.inputs)
            defaults = getattr(block, "input_defaults", {}) or {}
            self._full = [float(defaults.get(n, 0.0)) for n in order]
            self._slots = [order.index(d) for d in self.driven]
            self._vector = vector
            self.step = self._step_vector

    def start(self, t0: float, stop_time: float) -> None:
        self.block.reset(t0)

    def read(self) -> list:
        return list(self._pick_dict(self.block.output()))

    def _step_dict(self, t: float, h: float, u) -> tuple:
        try:
            return self._pick_dict(self.block.step(t, h, dict(zip(self.driven, u))))
        except Exception as e:  # noqa: BLE001 - attributed to this block by the loop
            raise PortFailure(self.name, e) from e

    def _step_vector(self, t: float, h: float, u) -> tuple:
        try:
            full = self._full
            for j, value in zip(self._slots, u):
                full[j] = value
            return self._pick(self._vector(t, h, *full).tolist())
        except Exception as e:  # noqa: BLE001
            raise PortFailure(self.name, e) from e

    def stepper(self, gather) -> Callable:
        """``f(t, h, values, row) -> tuple``: the loop's gather and this block's step in one frame (the
        Jacobi fast path: two Python calls fewer per block and step than ``step(t, h, gather(...))``).

        The same operations as :meth:`step` in the same order; as there, a failure of the gather is the
        loop's and a failure of the block is this block's (`PortFailure`).
        """
        name = self.name
        source = getattr(gather, "source", None)
        if source is not None:
            ci, pick_in = source
            inputs = lambda values, row, t: pick_in(values[ci])  # noqa: E731
        else:
            inputs = gather
        if self.step == self._step_vector:
            full, slots, vector, pick = self._full, self._slots, self._vector, self._pick
            if source is not None and len(slots) == 1:   # e.g. a plant driven by one reference
                (j,) = slots

                def step(t, h, values, row):
                    (value,) = pick_in(values[ci])
                    try:
                        full[j] = value
                        return pick(vector(t, h, *full).tolist())
                    except Exception as e:  # noqa: BLE001
                        raise PortFailure(name, e) from e
                return step

            def step(t, h, values, row):
                u = inputs(values, row, t)
                try:
                    for j, value in zip(slots, u):
                        full[j] = value
                    return pick(vector(t, h, *full).tolist())
                except Exception as e:  # noqa: BLE001
                    raise PortFailure(name, e) from e
            return step
        block_step, driven, pick_dict = self.block.step, self.driven, self._pick_dict
        if not driven:   # an open-loop reference: no inputs

            def step(t, h, values, row):
                try:
                    return pick_dict(block_step(t, h, {}))
                except Exception as e:  # noqa: BLE001
                    raise PortFailure(name, e) from e
            return step

        def step(t, h, values, row):
            u = inputs(values, row, t)
            try:
                return pick_dict(block_step(t, h, dict(zip(driven, u))))
            except Exception as e:  # noqa: BLE001
                raise PortFailure(name, e) from e
        return step

    def timed(self, tm: dict) -> Callable:
        step, clock, key = self.step, time.perf_counter, self.name
        tm["doStep"].setdefault(key, 0.0)

        def timed_step(t, h, u):
            c0 = clock()
            try:
                return step(t, h, u)
            finally:
                tm["doStep"][key] += clock() - c0
        return timed_step

    def readable(self, signal: str) -> bool:
        return signal in self.block.outputs


def _port(name: str, block, driven, reads):
    maker = getattr(block, "loop_port", None)  # an FMU: drc_cosim.fmu_block.FmuBlock
    return maker(driven, reads) if maker is not None else _PythonPort(name, block, driven, reads)


def _readable(block, signal: str) -> bool:
    check = getattr(block, "readable", None)
    return check(signal) if check is not None else signal in block.outputs


class Loop:
    """Blocks, their wiring and a time grid, ready to run (all names checked here).

    Parameters
    ----------
    blocks : mapping name -> Block
        Python Blocks (`drc_cosim.blocks.Block`) or FMUs (`drc_cosim.fmu_block.FmuBlock`);
        started (reset) at `start_time` by :meth:`run`. Gauss-Seidel steps them in this order.
    connections : mapping ``"block.output" -> "block.input"`` (or a list of inputs), or pairs
    step, stop_time, start_time : float
        Communication step and time span [s]; the span must be a whole number of steps.
    algorithm : {"jacobi", "gauss-seidel"}
    inputs : mapping ``"block.input"`` -> signal data, list of them, or callable of t [s]
        Exogenous inputs (`drc_cosim.signals`); a callable is called once per step at t_k.
    transforms : mapping ``"block.input"`` -> signal data, list of them, or callable
        Applied to the connected value on its way to the input (`drc_cosim.signals`); a
        callable gets the value and returns the input, once per step.
    record : "*", "block.*", "block.signal" or a sequence of them, optional
        Default: every output of every block ("*" for an FMU also takes its inputs).
    folder : path, optional
        Where a relative csv signal file is looked up.
    """

    RECORD_BLOCK = 65536
    """Rows preallocated at once: a run of up to this many points records into one array."""

    def __init__(self, blocks: Mapping[str, object], connections, *, step: float, stop_time: float,
                 start_time: float = 0.0, algorithm: str = "jacobi", inputs: Mapping | None = None,
                 transforms: Mapping | None = None, record=None, folder=None):
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm = {algorithm!r}: must be one of {', '.join(ALGORITHMS)}")
        if not (isinstance(step, (int, float)) and step > 0.0 and math.isfinite(step)):
            raise ValueError(f"step = {step!r} s must be > 0")
        span = (stop_time - start_time) / step
        if not span >= 0 or abs(span - round(span)) > 1e-6:
            raise ValueError(f"stop_time - start_time ({stop_time} - {start_time} s) must be a non-negative "
                             f"whole number of steps of {step} s")
        self.step, self.start_time, self.stop_time = float(step), float(start_time), float(stop_time)
        self.n_steps = int(round(span))
        self.algorithm = algorithm
        self.blocks = dict(blocks)
        self.names = list(self.blocks)
        for name in self.names:
            if not name or "." in name:
                raise CosimError(f"block name {name!r} must be non-empty and contain no '.'")
        inputs, transforms = dict(inputs or {}), dict(transforms or {})
        sources = wire(connections, {b: tuple(blk.outputs) for b, blk in self.blocks.items()},
                       {b: tuple(blk.inputs) for b, blk in self.blocks.items()},
                       extra=[(dst, f"input signal {dst}") for dst in inputs])
        for ref in transforms:
            if split_name(ref) not in sources:
                driven = sorted(".".join(k) for k in sources)
                raise UnknownNameError(f"transform of {ref!r}: nothing drives that input (give it a connection or "
                                       f"an input signal)." + suggest(ref, driven, "driven inputs"))
        n_points = self.n_steps + 1
        # every data chain is one channel of the schedule, whose row k holds each chain's b_k
        self.chains: list[Chain] = []

        def channel(how, where, transform):
            self.chains.append(Chain(check_chain(how, where, transform, folder), transform, self.start_time,
                                     self.step, n_points))
            return len(self.chains) - 1

        reads: dict[str, list[str]] = {b: [] for b in self.names}

        def read_slot(b, s):
            if s not in reads[b]:
                reads[b].append(s)
            return ("v", self.names.index(b), reads[b].index(s))

        # per driven input: (source, transform); source ("v", block index, read index) | ("s", channel) |
        # ("f", callable of t); transform None | ("a", a, channel) | ("g", callable of the value)
        wiring: dict[tuple[str, str], tuple] = {}
        for b in self.names:  # block and input order: the reads and channels come out deterministic
            for s in self.blocks[b].inputs:
                src = sources.get((b, s))
                if src is None:
                    continue
                ref = f"{b}.{s}"
                if isinstance(src, tuple):
                    source = read_slot(*src)
                else:
                    how = inputs[ref]
                    source = ("f", how) if callable(how) else ("s", channel(how, f"inputs.{ref}", False))
                how = transforms.get(ref)
                if how is None:
                    transform = None
                elif callable(how):
                    transform = ("g", how)
                else:
                    ch = channel(how, f"transforms.{ref}", True)
                    transform = ("a", self.chains[ch].a, ch)
                wiring[(b, s)] = (source, transform)
        self.wiring = wiring

        # record columns: a read of the block, or what a driven input's wiring gives
        def io(name):
            blk = self.blocks[name]
            return list(getattr(blk, "record_all", None) or blk.outputs)

        def check_name(ref):
            b, s = split_name(ref)
            if b not in self.blocks:
                raise UnknownNameError(f"cannot record {ref}: no block {b!r}." + suggest(b, self.names, "blocks"))
            if (b, s) not in wiring and not _readable(self.blocks[b], s):
                raise UnknownNameError(f"cannot record {ref}: not a block output."
                                       + suggest(s, self.blocks[b].outputs, f"outputs of {b}"))
        if record is None:
            record = [f"{b}.{o}" for b in self.names for o in self.blocks[b].outputs]
        self.columns = record_names(record, {b: io(b) for b in self.names}, check_name)
        # per column: ("v", ci, ix) a read value, or ("d", source, a, channel or None) a driven input
        self._record: list[tuple] = []
        for ref in self.columns:
            b, s = split_name(ref)
            w = wiring.get((b, s))
            if w is None:
                self._record.append(read_slot(b, s))
                continue
            source, transform = w
            if source[0] == "f" or (transform is not None and transform[0] == "g"):
                raise CosimError(f"cannot record {ref}: it is driven through a Python callable (record its "
                                 f"source, or give the signal or transform as data)")
            if transform is None and source[0] == "v":
                self._record.append(source)
            else:
                a, ch = (1.0, None) if transform is None else (transform[1], transform[2])
                self._record.append(("d", source, a, ch))
        self._reads = reads
        self._ops = [[wiring[(b, s)] for s in self.blocks[b].inputs if (b, s) in wiring] for b in self.names]
        self._driven = [[s for s in self.blocks[b].inputs if (b, s) in wiring] for b in self.names]

    # -- running ---------------------------------------------------------------------------------

    @staticmethod
    def _gather(ops: list[tuple]) -> Callable:
        """``g(values, row, t) -> sequence``: a port's inputs from the read values and the schedule row."""
        if all(source[0] == "v" and transform is None for source, transform in ops):
            pairs = [(source[1], source[2]) for source, _ in ops]
            if len({ci for ci, _ in pairs}) <= 1:  # all from one block: one itemgetter
                ci, pick = (pairs[0][0] if pairs else 0), _getter([ix for _, ix in pairs])
                gather = lambda values, row, t: pick(values[ci])  # noqa: E731
                gather.source = (ci, pick)  # a port may inline it (FmuBlock's fused step)
                return gather
            return lambda values, row, t: [values[ci][ix] for ci, ix in pairs]

        def gather(values, row, t):
            u = []
            for source, transform in ops:
                kind = source[0]
                x = values[source[1]][source[2]] if kind == "v" else row[source[1]] if kind == "s" else source[1](t)
                if transform is not None:
                    x = transform[1] * x + row[transform[2]] if transform[0] == "a" else transform[1](x)
                u.append(float(x))
            return u
        return gather

    def _recorder(self) -> tuple[Callable, np.ndarray]:
        """``r(t, values, row) -> list`` (a record row, port-grouped) and the permutation to column order."""
        by_port: dict[int, list[tuple[int, int]]] = {}
        derived = []
        for col, rec in enumerate(self._record):
            if rec[0] == "v":
                by_port.setdefault(rec[1], []).append((col, rec[2]))
            else:
                derived.append((col, *rec[1:]))
        groups = [(ci, _getter([ix for _, ix in items])) for ci, items in by_port.items()]
        order = [0] + [1 + col for items in by_port.values() for col, _ in items] + [1 + d[0] for d in derived]
        perm = np.argsort(order)
        terms = [d[1:] for d in derived]
        if not terms and len(groups) <= 2:  # the usual case, without a Python loop per row
            (c0, p0), (c1, p1) = (groups + [(0, lambda x: ())] * 2)[:2]
            return (lambda t, values, row: (t, *p0(values[c0]), *p1(values[c1]))), perm

        def record(t, values, row):
            out = [t]
            for ci, pick in groups:
                out += pick(values[ci])
            for source, a, ch in terms:
                x = values[source[1]][source[2]] if source[0] == "v" else row[source[1]]
                out.append(a * x + (row[ch] if ch is not None else 0.0))
            return out
        return record, perm

    def _jacobi(self, ports, gathers, values, row, schedule, pending, chunk, flush, stop) -> None:
        """The common case at the least cost per step: Jacobi, no timing, no progress callback, the
        record a flat list of [t, read values...] (`chunk` is in list entries)."""
        t0, h = self.start_time, self.step
        steppers = []
        for port, gather in zip(ports, gathers):
            make = getattr(port, "stepper", None)  # gather and step in one frame, when the port can
            if make is not None:
                steppers.append(make(gather))
            else:
                steppers.append(lambda t, h, values, row, step=port.step, gather=gather:
                                step(t, h, gather(values, row, t)))
        append, extend = pending.append, pending.extend
        for k in range(self.n_steps):
            t = t0 + k * h
            values = [step(t, h, values, row) for step in steppers]
            if schedule is not None:
                row = schedule(k + 1)
            append(t0 + (k + 1) * h)
            for v in values:
                extend(v)
            if len(pending) >= chunk:
                flush()
            if stop:
                raise KeyboardInterrupt

    def _general(self, ports, gathers, record, values, row, schedule, pending, chunk, flush, stop, progress,
                 progress_every, timing) -> None:
        """Either order, with optional timing and progress; `record` None: the flat record of `_jacobi`."""
        t0, h, n = self.start_time, self.step, self.n_steps
        steps = [port.timed(timing) for port in ports] if timing is not None else [port.step for port in ports]
        clock = time.perf_counter
        jacobi = self.algorithm == "jacobi"
        idx = range(len(ports))
        for k in range(n):
            t = t0 + k * h
            if jacobi:
                c0 = clock() if timing is not None else 0.0
                us = [g(values, row, t) for g in gathers]
                if timing is not None:
                    timing["exchange"] += clock() - c0
                values = [steps[i](t, h, us[i]) for i in idx]
            else:
                values = list(values)
                for i in idx:
                    values[i] = steps[i](t, h, gathers[i](values, row, t))
            if schedule is not None:
                row = schedule(k + 1)
            c0 = clock() if timing is not None else 0.0
            if record is None:
                pending.append(t0 + (k + 1) * h)
                for v in values:
                    pending.extend(v)
            else:
                pending.append(record(t0 + (k + 1) * h, values, row))
            if len(pending) >= chunk:
                flush()
            if timing is not None:
                timing["record"] += clock() - c0
                timing["steps"] += 1
            if progress is not None and (k + 1) % progress_every == 0:
                progress(k + 1, n)
            if stop:
                raise KeyboardInterrupt

    def run(self, *, sink: Callable[[np.ndarray], None] | None = None, chunk: int = 256,
            progress: Callable[[int, int], None] | None = None, progress_every: int = 100,
            stop: list | None = None, timing: dict | None = None) -> np.ndarray:
        """Start every block at ``start_time``, step to ``stop_time``, return the record.

        Parameters
        ----------
        sink : callable, optional
            Gets each chunk of finished rows (an array ``[time, columns...]``) as soon as it is
            complete, and the partial chunk when the run ends or fails (a CSV writer).
        chunk : int
            Rows per chunk (rows are moved into the record and the sink chunk by chunk).
        progress : callable, optional
            ``progress(k, n)`` every `progress_every` steps.
        stop : list, optional
            Checked after every step; non-empty stops the run (raised as KeyboardInterrupt
            inside a StepError): how a Ctrl-C handler asks the loop to stop.
        timing : dict, optional
            ``{"doStep": {block: 0.0}, "exchange": 0.0, "record": 0.0, "steps": 0}``, added to.

        Returns
        -------
        numpy.ndarray
            Rows ``[t_k, columns...]``, k = 0 .. n_steps.

        Raises
        ------
        StepError
            A block (or a callable) raised; ``.steps`` rows were completed and are in
            ``.record`` (the partial record) and were given to the sink.
        """
        n, h, t0 = self.n_steps, self.step, self.start_time
        ports = [_port(b, self.blocks[b], self._driven[i], self._reads[b]) for i, b in enumerate(self.names)]
        gathers = [self._gather(ops) for ops in self._ops]
        record, perm = self._recorder()
        identity = bool(np.array_equal(perm, np.arange(len(perm))))
        # without derived columns a row is [t, every read value] appended flat (no tuple per row); the
        # recorded columns are picked from it per chunk, vectorized
        flat = all(rec[0] == "v" for rec in self._record)
        counts = [len(self._reads[b]) for b in self.names]
        stride = 1 + sum(counts)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        pick = [0] + [1 + int(offsets[rec[1]]) + rec[2] for rec in self._record] if flat else None
        chunk = max(1, int(chunk))
        width = len(self.columns) + 1
        size = min(n + 1, self.RECORD_BLOCK)
        blocks: list[np.ndarray] = [np.empty((size, width))]
        filled = [0, 0]  # rows in the record; rows in the last block
        pending: list = []

        def pending_rows() -> int:
            return len(pending) // stride if flat else len(pending)

        def flush() -> None:
            if not pending:
                return
            if flat:
                rows = np.array(pending, dtype=float).reshape(-1, stride)[:, pick]
            else:
                rows = np.array(pending, dtype=float)
                if not identity:
                    rows = rows[:, perm]
            pending.clear()
            start = 0
            while start < len(rows):
                last = blocks[-1]
                if filled[1] == last.shape[0]:
                    blocks.append(np.empty((min(n + 1 - filled[0], self.RECORD_BLOCK), width)))
                    last, filled[1] = blocks[-1], 0
                take = min(len(rows) - start, last.shape[0] - filled[1])
                last[filled[1]:filled[1] + take] = rows[start:start + take]
                filled[0] += take
                filled[1] += take
                start += take
            if sink is not None:
                sink(rows)

        def result() -> np.ndarray:
            if len(blocks) == 1:
                return blocks[0][:filled[0]]
            return np.concatenate([*blocks[:-1], blocks[-1][:filled[1]]])

        # schedule rows (b_k of every data chain) chunk by chunk, as Python lists
        chains = self.chains
        sched = {"k0": 0, "k1": 0, "rows": [[]]}

        def schedule(k: int) -> list:
            if k >= sched["k1"]:
                k0, k1 = k, min(k + 1024, n + 1)
                block = np.column_stack([c.values(k0, k1) for c in chains])
                sched.update(k0=k0, k1=k1, rows=block.tolist())
            return sched["rows"][k - sched["k0"]]

        current, phase = None, "reset"
        try:
            for i, port in enumerate(ports):
                current = i
                port.start(t0, self.stop_time)
            values = []
            phase = "output"
            for i, port in enumerate(ports):
                current = i
                values.append(port.read())
            current, phase = None, "step"
            for source, transform in self.wiring.values():
                if transform is not None and transform[0] == "a" and chains[transform[2]].has_tare:
                    if source[0] == "v":
                        x0 = values[source[1]][source[2]]
                    elif source[0] == "s":
                        x0 = float(chains[source[1]].values(0, 1)[0])
                    else:
                        x0 = float(source[1](t0))
                    chains[transform[2]].start(x0)
            row = schedule(0) if chains else []
            if flat:
                pending.append(t0)
                for v in values:
                    pending.extend(v)
            else:
                pending.append(record(t0, values, row))
            if timing is None and progress is None and self.algorithm == "jacobi" and flat:
                self._jacobi(ports, gathers, values, row, schedule if chains else None,
                             pending, chunk * stride, flush, stop)
            else:
                self._general(ports, gathers, None if flat else record, values, row, schedule if chains else None,
                              pending, chunk * stride if flat else chunk, flush, stop, progress, progress_every,
                              timing)
        except (Exception, KeyboardInterrupt) as e:  # noqa: BLE001 - any failure ends the run cleanly
            if isinstance(e, PortFailure):
                name, error = e.name, e.error
            else:
                name, error = (None if current is None else self.names[current]), e
            done = max(0, filled[0] + pending_rows() - 1)  # rows recorded: t_0 .. t_done
            function = getattr(error, "function", None) or phase
            failure = StepError(name, done, error, function)
            try:
                flush()
            finally:
                failure.record = result()
            raise failure from error
        flush()
        return result()

