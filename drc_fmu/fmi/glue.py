"""The Python side of the project's Python FMUs: a model class, its variables as data.

An FMU script declares its variables (`VARIABLES`, a tuple of `Var`: the pythonfmu way of
declaring them, as data) and implements small hooks on top of :class:`FmuModel`:

``setup()``
    called at fmi2ExitInitializationMode, after the C core checked every value against its
    declared range; builds the maths objects from ``self.v`` (the values by name), writes the
    initial outputs (:meth:`FmuModel.write_outputs`) and returns a list of error strings for
    cross-parameter problems (empty when fine); an exception it raises is a problem too.
``step(t, h)``
    advances from ``t`` by ``h`` [s] and returns the outputs at ``t + h``, in declaration order
    (a sequence) or by name (a mapping). ``self.inputs`` holds the inputs (a float64 view in
    declaration order), ``self.v`` every value by name.
``internal_state()`` / ``restore_internal_state(s)``
    everything that is not an FMI variable, as plain data (`drc_fmu.fmi.plain`: None, bool, int,
    float, str, list, tuple, dict, numpy arrays), so that fmi2GetFMUstate / fmi2SetFMUstate and
    their serialized form roll back bit-exactly; ``restore_internal_state`` validates what it gets
    and raises ValueError naming the field otherwise.

Everything FMI is elsewhere, once for both FMUs: the phases, the fmi2Set*/Get* calls, range
checks, the time check, the FMU state box with its checksum are the C core's
(``drc_fmu/fmi/core/fmi2_core.c``, docs/fmi.md); ``drc_fmu/fmi/python/model.c`` calls the
``_fmu_*`` methods below, one Python call per fmi2DoStep (outputs returned as a tuple or list are
copied into the core's array in C). The values live in the core's array:
``self.v`` and ``self.inputs`` read it in place.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from . import plain
from .variables import Var  # noqa: F401 - the FMU scripts import Var from here

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
"""FMI 2.0 statuses, for :meth:`FmuModel.log`."""

_SEQUENCES = (tuple, list)


class Discard(Exception):
    """Raised by ``step``: the step is not taken and the model asks to end the run.

    The FMU returns fmi2Discard with the message, and then tells a master that asks
    (fmi2GetBooleanStatus(fmi2Terminated)) that it wants to terminate. Any other exception is
    fmi2Error.
    """


def scalar_table(variables) -> list[tuple[str, Var, int | None]]:
    """Every FMU scalar of `variables` in value-reference order: (FMI name, its Var, vector index).

    Inputs first, then outputs, then parameters, each in declaration order: the table the
    generator writes into ``fmu_config.h`` and the model reads at run time (one rule, both sides).
    """
    rows = []
    for causality in ("input", "output", "parameter"):
        for var in variables:
            if var.causality == causality:
                for i, name in enumerate(var.scalar_names()):
                    rows.append((name, var, i if var.size else None))
    return rows


class _Values(Mapping):
    """The FMU's values by variable name, read from (and written into) the core's array."""

    def __init__(self, model: "FmuModel"):
        self._model = model

    def __getitem__(self, name):
        first, var = self._model._where[name]
        array = self._model._values
        if var.size:
            items = array[first:first + var.size]
            return items.copy() if var.kind is float else [self._convert(var, x) for x in items]
        return self._convert(var, array[first])

    @staticmethod
    def _convert(var, x):
        kind = var.kind
        if kind is float:
            return float(x)
        if kind is str:
            return var.choices[int(x)]
        return bool(x) if kind is bool else int(x)

    def __setitem__(self, name, value):
        first, var = self._model._where[name]
        if var.size:
            self._model._values[first:first + var.size] = value
        elif var.kind is str:
            self._model._values[first] = var.choices.index(value)
        else:
            self._model._values[first] = float(value)

    def __iter__(self):
        return iter(self._model._where)

    def __len__(self):
        return len(self._model._where)


class FmuModel:
    """Base class of the project's Python FMUs: variables as data, one Python call per step."""

    VARIABLES: tuple[Var, ...] = ()
    DEFAULT_EXPERIMENT = (0.0, 1.0, 1e-3)
    """(startTime, stopTime, stepSize) [s] of the modelDescription's DefaultExperiment."""

    description = ""

    def __init__(self, instance_name: str = "", resources: str | None = None, **_):
        self.instance_name = instance_name
        self.resources = resources
        self._log: list = []                     # (status, category, message): the C side drains it
        table = scalar_table(self.VARIABLES)
        self._where = {}
        for vr, (_, var, index) in enumerate(table):
            if index in (None, 0):
                self._where[var.name] = (vr, var)
        self._n_in = sum(1 for _, var, _ in table if var.causality == "input")
        self._n_out = sum(1 for _, var, _ in table if var.causality == "output")
        self._outputs = [var.name for var in self.VARIABLES if var.causality == "output"]
        self._out_sizes = [var.size or 1 for var in self.VARIABLES if var.causality == "output"]
        self._flat = all(size == 1 for size in self._out_sizes)     # one number per output
        self._values = np.array([_start(var, index) for _, var, index in table], dtype=float)
        self._bind_views()
        self.v = _Values(self)
        self._built_from = None

    def _bind_views(self):
        self.inputs = self._values[:self._n_in]
        self._output_view = self._values[self._n_in:self._n_in + self._n_out]

    # ------------------------------------------------------------------ hooks
    def setup(self) -> list[str]:
        return []

    def step(self, t: float, h: float):
        raise NotImplementedError

    def internal_state(self) -> Any:
        return None

    def restore_internal_state(self, state: Any) -> None:
        pass

    def write_outputs(self, values) -> None:
        """Store outputs given as `step` returns them (e.g. the initial ones, from `setup`)."""
        if type(values) is np.ndarray or self._flat and not isinstance(values, Mapping):
            self._output_view[:] = values
            return
        if isinstance(values, Mapping):
            values = [values[name] for name in self._outputs]
        if self._flat:
            self._output_view[:] = values
        else:
            self._output_view[:] = np.concatenate([np.ravel(v) for v in values])

    def log(self, message: str, status: int = OK, category: str | None = None) -> None:
        """Send `message` to the importer's logger (Warning and worse always, OK only with logging on)."""
        self._log.append((int(status), category or ("logAll" if status == OK else "logStatusWarning"), str(message)))

    # ------------------------------------------------- called by python/model.c
    def _fmu_bind(self, memory) -> None:
        """Read and write the values in the C core's array (`memory`: a writable buffer of doubles)."""
        self._values = np.frombuffer(memory, dtype=np.float64)
        self._bind_views()

    def _parameters(self) -> bytes:
        return self._values[self._n_in + self._n_out:].tobytes()

    def _fmu_initialize(self) -> None:
        problems = list(self.setup())
        if problems:
            raise ValueError("; ".join(problems))
        self._built_from = self._parameters()

    def _fmu_step(self, t: float, h: float):
        """The model's step; its outputs returned to the C side (a tuple or list of numbers, which
        it copies: the fast path) or written here (an array, a mapping, vector outputs: None).
        The core checks them (finite) and restores the previous ones on failure."""
        values = self.step(t, h)
        if self._flat:
            kind = type(values)
            if kind in _SEQUENCES:
                return values
            if kind is np.ndarray:
                return values.tolist()      # copied in C: cheaper than a numpy slice assignment
        self.write_outputs(values)
        return None

    def _fmu_reset(self) -> None:
        self._built_from = None

    def _fmu_get_state(self) -> bytes:
        return plain.encode(self.internal_state() if self._built_from is not None else None)

    @staticmethod
    def _fmu_check_state(payload: bytes) -> None:
        """ValueError when `payload` is no state of a Python FMU (parsed as data, nothing run)."""
        bad = plain.non_finite(plain.decode(payload))
        if bad:
            raise ValueError(f"{bad} is not finite")

    def _fmu_set_state(self, payload: bytes, has_model: bool) -> None:
        """Restore a payload that passed `_fmu_check_state`; the core already holds its values.

        With `has_model` the model is rebuilt from the saved parameters when they differ from
        those it was built from (or it was never built), then its internal state is restored;
        a failure restores what was there before and raises.
        """
        internal = plain.decode(payload)
        if not has_model:
            self._built_from = None
            return
        if internal is None:
            raise ValueError("the state has no model state although its phase needs one")
        before = (self._built_from, self.internal_state() if self._built_from is not None else None,
                  self.__dict__.copy())
        try:
            if self._parameters() != self._built_from:
                problems = list(self.setup())
                if problems:
                    raise ValueError("the saved parameters no longer build a model: " + "; ".join(problems))
                self._built_from = self._parameters()
            self.restore_internal_state(internal)
        except Exception:
            built, state, attributes = before
            self.__dict__.clear()
            self.__dict__.update(attributes)
            if built is not None and state is not None:
                self.restore_internal_state(state)
            raise


def _start(var: Var, index: int | None) -> float:
    value = var.start if index is None else list(var.start)[index]
    if var.kind is str:
        return float(list(var.choices).index(value))
    return float(value)
