"""What a `Plant` prepares from its parameters, computed once per parameter values and shared.

Building a plant costs tens of milliseconds of Python before its first step: the four-bar's
trigonometric matrix stacks (`drc_fmu.mechanics.fourbar.FourBar`), the static Newton at ``q0``
with the Python Hessian of the geometric stiffness (every `Plant.reset`), the consistent initial
acceleration, the compiled step's sparse tables and the drive's matrix exponentials. None of it
depends on anything but the parameter values, and a study or a sweep builds a plant per run
with the same values, so each piece is computed once per process and then served from here.

Correctness of the keys: a key is the parameter object's type and, per field, its name, the
type of its value and ``repr`` of the value (`value_key`). ``repr`` of a float is exact (it
round-trips) and tells ``-0.0`` from ``0.0``, and the value's type tells ``1`` from ``1.0``,
``True`` from ``1``; so two keys are equal only when every field is the same number of the same
type, and a plant built from a cached entry is the plant built from scratch bit for bit
(tests/test_plant_prepared.py). Parameter objects are frozen dataclasses; the arrays handed out
are either copied (the static state, which the integrator overwrites) or shared read-only (the
model's own arrays and the kernel's tables: `FourBar` does not change after construction, and
its arrays are made non-writeable so that one plant cannot alter another's model).

Each cache holds at most `MAX_ENTRIES` parameter sets (least recently used dropped first);
`clear` empties them all (a test, or memory).
"""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict

import numpy as np

MAX_ENTRIES = 16
"""Parameter sets kept per cache: a sweep varies a few, a study repeats one."""

_LOCK = threading.Lock()


def value_key(obj) -> tuple:
    """Hashable key of a frozen parameter dataclass: equal only for equal values of equal types."""
    return (type(obj).__qualname__,) + tuple(
        (f.name, type(v).__name__, repr(v)) for f in dataclasses.fields(obj) for v in (getattr(obj, f.name),))


class _Cache:
    """A bounded least-recently-used mapping; `get(key, make)` computes a missing entry once."""

    def __init__(self, size: int = MAX_ENTRIES):
        self.size = size
        self.entries: OrderedDict = OrderedDict()
        self.hits = self.misses = 0

    def get(self, key, make):
        with _LOCK:
            if key in self.entries:
                self.entries.move_to_end(key)
                self.hits += 1
                return self.entries[key]
        value = make()   # outside the lock: it may take milliseconds and other caches
        with _LOCK:
            self.misses += 1
            self.entries[key] = value
            self.entries.move_to_end(key)
            while len(self.entries) > self.size:
                self.entries.popitem(last=False)
        return value

    def clear(self) -> None:
        with _LOCK:
            self.entries.clear()
            self.hits = self.misses = 0


MODELS = _Cache()
STATICS = _Cache(4 * MAX_ENTRIES)
TABLES = _Cache()
DRIVES = _Cache(4 * MAX_ENTRIES)
VALID = _Cache(4 * MAX_ENTRIES)
CACHES = {"models": MODELS, "statics": STATICS, "kernel_tables": TABLES, "drives": DRIVES, "validated": VALID}


def clear() -> None:
    """Empty every cache (the next plant prepares everything again)."""
    for cache in CACHES.values():
        cache.clear()


def _freeze(obj) -> None:
    """Make the ndarray attributes of `obj` (one level) non-writeable."""
    for value in vars(obj).values():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)


def validated(obj, key: tuple | None = None):
    """`obj` after its ``validate()`` (ValueError naming what is out of range), run once per values."""
    VALID.get(key or value_key(obj), lambda: obj.validate() and True)
    return obj


def four_bar(params, key: tuple | None = None):
    """The `FourBar` of validated `params` (`key`: their `value_key`), shared by every plant of equal
    parameter values (read-only)."""
    from ..mechanics.fourbar import FourBar

    def make():
        model = FourBar(params=params)
        _freeze(model)
        for term in (model._geo, model._curv):
            if term is not None:
                _freeze(term)
        return model

    return MODELS.get(key or value_key(params), make)


def static_state(model, q0: float, servo_on: bool, key: tuple | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """``(x0, holding, acc0)`` at rest at crank angle `q0` [rad]: static equilibrium, holding torque, x''.

    x0 = [u_static; q0] [m, rad] and the consistent acceleration acc0 (n,) [m/s2, rad/s2] under the
    holding torque when `servo_on` (else no torque), as `GeneralizedAlpha.reset` computes it; new
    arrays on every call (the integrator and the kernel overwrite theirs). `key`: `value_key` of
    ``model.params``.
    """
    def make():
        u_static, holding = model.static_equilibrium(q0)
        x = np.append(u_static, q0)
        load = np.zeros(x.size)
        load[-1] = holding if servo_on else 0.0
        v = np.zeros(x.size)
        mass, force = model.evaluate(x[-1], v[-1], x[:-1], v[:-1])   # as GeneralizedAlpha.reset
        acc = np.linalg.solve(mass, force + load)
        for array in (x, acc):
            array.setflags(write=False)
        return x, float(holding), acc

    key = (key or value_key(model.params), "q0", type(q0).__name__, repr(q0), bool(servo_on))
    x, holding, acc = STATICS.get(key, make)
    return x.copy(), holding, acc.copy()


def kernel_tables(model, make, key: tuple | None = None):
    """The compiled step's tables of `model` (`drc_fmu.plant.kernel.model_tables`), made once per parameters."""
    return TABLES.get(key or value_key(model.params), make)


def drive_coefficients(gains, h: float, make):
    """The drive's `DriveCoefficients` for `gains` and step `h` [s], made once per (gains, h)."""
    return DRIVES.get((value_key(gains), "h", repr(float(h))), make)
