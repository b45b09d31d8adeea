"""What a co-simulation run is, independent of the master that runs it.

:class:`Experiment` is built from a scenario by :mod:`drc_cosim.scenario` and run by either
master (:mod:`drc_cosim.master` on FMPy, :mod:`drc_cosim.libcosim_run` on libcosim); its checks
(step, time span, exchange order) are made here, once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .loop import ALGORITHMS  # the one list of exchange orders, for Python blocks and FMUs

__all__ = ["ALGORITHMS", "ComponentSpec", "Experiment", "Failure", "RunResult"]


@dataclass
class ComponentSpec:
    """A named FMU instance and its start values (name -> value; a list fills ``x[1..n]``)."""

    name: str
    fmu: Path
    start: dict = field(default_factory=dict)


@dataclass
class Experiment:
    """Everything a master needs.

    Parameters
    ----------
    components : sequence of ComponentSpec
        In Gauss-Seidel stepping order.
    connections : sequence of (str, str)
        ("comp.output", "comp.input") pairs, Real variables.
    step, stop_time, start_time : float
        Communication step and time span [s]; the span is a whole number of steps.
    algorithm : {"jacobi", "gauss-seidel"}
        Exchange order (``drc_cosim.loop.ALGORITHMS``).
    record : "*" or sequence of str
        See :func:`drc_cosim.naming.record_names`.
    inputs : mapping "comp.input" -> list of signal tables
        Exogenous inputs (:mod:`drc_cosim.signals`, checked; csv files absolute).
    transforms : mapping "comp.input" -> list of signal tables
        Transforms of connected values (:mod:`drc_cosim.signals`).
    output : path or None
        CSV file; None keeps the rows in memory only.
    flush_every : int
        Rows between CSV flushes.
    name : str
        Run name (status file, messages).

    Raises
    ------
    ValueError
        A step, span, exchange order or flush period out of range (the message names it).
    """

    components: Sequence[ComponentSpec]
    connections: Sequence[tuple[str, str]]
    step: float
    stop_time: float
    start_time: float = 0.0
    algorithm: str = "jacobi"
    record: str | Sequence[str] = "*"
    output: Path | None = None
    flush_every: int = 200
    name: str = "run"
    inputs: dict = field(default_factory=dict)
    transforms: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        if not (self.step > 0 and np.isfinite(self.step)):
            raise ValueError(f"step must be a finite number > 0 s, got {self.step!r}")
        span = (self.stop_time - self.start_time) / self.step
        if not span >= 0 or abs(span - round(span)) > 1e-6:
            raise ValueError(f"stop_time - start_time ({self.stop_time} - {self.start_time} s) must be a "
                             f"non-negative whole number of steps of {self.step} s")
        if not isinstance(self.flush_every, int) or self.flush_every < 1:
            raise ValueError(f"flush_every must be an integer >= 1, got {self.flush_every!r}")

    @property
    def n_steps(self) -> int:
        """Communication steps from start_time to stop_time."""
        return int(round((self.stop_time - self.start_time) / self.step))


@dataclass
class Failure:
    """Where and why a run stopped early."""

    time: float
    step: int
    component: str | None
    function: str
    status: str
    last_log: str | None
    message: str

    def __str__(self) -> str:
        who = f"component {self.component!r}" if self.component else "the master"
        log = f"; last FMU log: {self.last_log}" if self.last_log else ""
        return (f"stopped at t = {self.time:.6g} s (step {self.step}) in {who}, {self.function}: "
                f"{self.status}{log} ({self.message})")

    @property
    def interrupted(self) -> bool:
        """The run was stopped by Ctrl-C (SIGINT), not by an FMU."""
        return self.status == "interrupted"


@dataclass
class RunResult:
    """Outcome of a run by either master: ``data`` holds the rows ``[t, columns...]`` reached."""

    name: str
    algorithm: str
    completed: bool
    steps: int
    t_end: float
    columns: list[str]
    output: Path | None
    failure: Failure | None = None
    timing: dict | None = None
    data: np.ndarray | None = None
