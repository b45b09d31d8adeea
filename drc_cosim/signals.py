"""Exogenous signals and connection transforms as plain data.

A scenario drives an unconnected input with a signal, and alters a connected value on
its way to an input with a transform (a gauge bias, noise, a calibration gain, a tare),
both as data so that every master runs the same numbers::

    [inputs]
    "plant.torque_disturbance" = [{kind = "pulse", start = 0.8, duration = 0.02, amplitude = 0.5},
                                  {kind = "pulse", start = 1.8, duration = 0.02, amplitude = 0.5}]

    [transforms]
    "DRC.strain_crank" = [{kind = "constant", value = 1e-5}, {kind = "noise", std = 2e-6, seed = 7}]

Kinds (every time in [s], every value in the unit of the input it drives):

``constant``  ``value``
``step``      ``time``, ``value`` (from `time` on), ``initial`` (before it, default 0)
``pulse``     ``start``, ``duration`` (> 0), ``amplitude``: on for start <= t < start + duration
``noise``     ``std`` (>= 0), ``seed`` (an integer >= 0 or a list of them), ``mean`` (default 0):
              Gaussian white noise, sample k of ``numpy.random.default_rng(seed).standard_normal``
              at communication point k, so a run is reproducible and identical on every master
``csv``       ``file`` (relative to the scenario file), ``column``, ``time_column`` (default
              ``"time"``), ``interpolation`` (``"linear"`` or ``"hold"``: the last sample at or
              before t), ``scale`` (default 1), ``extrapolation`` (``"error"``, the default: the
              run must lie inside the file's time span; or ``"hold"``: the end values)
``gain``      ``value``: multiplies (transforms only)
``tare``      no keys: subtracts the value at the run's start time (transforms only; a gauge
              zeroed at rest)

A list is a chain. For an input it is a sum (a bias plus noise). For a transform it is
applied in order to the connected value x: an additive kind adds its signal, ``gain``
multiplies, ``tare`` subtracts what the chain gives at the start. A chain is affine,
``a x + b_k``, which is how the loop applies it (one multiply-add per input and step).

Signals are sampled at the communication points t_k = start_time + k step and held over
the step, as a master holds every input. Edges (step, pulse) are compared with a tolerance
of 1e-9 step, so that the round-off of t_k cannot move an edge by a whole step.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .errors import CosimError, UnknownNameError, suggest

__all__ = ["KINDS", "TRANSFORM_KINDS", "check", "check_chain", "Chain", "evaluate"]


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _seed(v) -> bool:
    if isinstance(v, int) and not isinstance(v, bool):
        return v >= 0
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, int) and not isinstance(x, bool)
                                                              and x >= 0 for x in v)


_NUMBER = (_number, "a finite number")
# kind -> {key: (check, what, default or REQUIRED)}
REQUIRED = object()
KINDS: dict[str, dict[str, tuple]] = {
    "constant": {"value": (*_NUMBER, REQUIRED)},
    "step": {"time": (*_NUMBER, REQUIRED), "value": (*_NUMBER, REQUIRED), "initial": (*_NUMBER, 0.0)},
    "pulse": {"start": (*_NUMBER, REQUIRED), "duration": (lambda v: _number(v) and v > 0, "a number > 0 [s]", REQUIRED),
              "amplitude": (*_NUMBER, REQUIRED)},
    "noise": {"std": (lambda v: _number(v) and v >= 0, "a number >= 0", REQUIRED),
              "seed": (_seed, "an integer >= 0 or a list of them", REQUIRED), "mean": (*_NUMBER, 0.0)},
    "csv": {"file": (lambda v: isinstance(v, str) and v != "", "a file name", REQUIRED),
            "column": (lambda v: isinstance(v, str) and v != "", "a column name", REQUIRED),
            "time_column": (lambda v: isinstance(v, str) and v != "", "a column name", "time"),
            "interpolation": (lambda v: v in ("linear", "hold"), "\"linear\" or \"hold\"", "linear"),
            "extrapolation": (lambda v: v in ("error", "hold"), "\"error\" or \"hold\"", "error"),
            "scale": (*_NUMBER, 1.0)},
    "gain": {"value": (*_NUMBER, REQUIRED)},
    "tare": {},
}
TRANSFORM_KINDS = ("gain", "tare")
"""Kinds that act on a connected value, not alone: allowed in transforms only."""


def check(spec, where: str, transform: bool = False, folder: Path | None = None) -> dict:
    """`spec` checked and completed with its defaults (a new dict).

    Parameters
    ----------
    spec : mapping
        ``{"kind": ..., key: value, ...}``.
    where : str
        Named in every message (``"inputs.plant.torque_disturbance[0]"``).
    transform : bool
        Allow the transform-only kinds (`TRANSFORM_KINDS`).
    folder : path, optional
        A relative csv ``file`` is made absolute against it (the scenario file's folder).

    Raises
    ------
    UnknownNameError
        An unknown kind or key (with suggestions).
    CosimError
        A missing key, a value of the wrong type, a transform-only kind in an input.
    """
    if not isinstance(spec, Mapping):
        raise CosimError(f"{where} = {spec!r}: must be a table with a 'kind' ({', '.join(KINDS)})")
    kind = spec.get("kind")
    allowed = list(KINDS) if transform else [k for k in KINDS if k not in TRANSFORM_KINDS]
    if kind not in allowed:
        if kind in TRANSFORM_KINDS:
            raise CosimError(f"{where}: kind {kind!r} acts on a connected value; it belongs in [transforms], "
                             f"not in [inputs]")
        raise UnknownNameError(f"{where}: unknown signal kind {kind!r}." + suggest(str(kind), allowed, "kinds"))
    keys = KINDS[kind]
    out = {"kind": kind}
    for key, value in spec.items():
        if key == "kind":
            continue
        if key not in keys:
            raise UnknownNameError(f"{where}: a {kind} signal has no key {key!r}."
                                   + suggest(key, keys, f"keys of {kind}"))
        ok, what, _ = keys[key]
        if not ok(value):
            raise CosimError(f"{where}.{key} = {value!r}: must be {what}")
        out[key] = list(value) if isinstance(value, tuple) else value
    for key, (_, what, default) in keys.items():
        if key not in out:
            if default is REQUIRED:
                raise CosimError(f"{where}: a {kind} signal needs {key!r} ({what})")
            out[key] = default
    if kind == "csv" and folder is not None and not Path(out["file"]).is_absolute():
        out["file"] = str((Path(folder) / out["file"]).resolve())
    return out


def check_chain(value, where: str, transform: bool = False, folder: Path | None = None) -> list[dict]:
    """A signal or a list of them (see :func:`check`) as a checked list."""
    items = [value] if isinstance(value, Mapping) else value
    if not isinstance(items, (list, tuple)) or not items:
        raise CosimError(f"{where} = {value!r}: must be a signal table or a non-empty list of them")
    return [check(s, f"{where}[{i}]" if len(items) > 1 else where, transform, folder) for i, s in enumerate(items)]


# -- evaluation ----------------------------------------------------------------------------------


def _read_csv(spec: dict) -> tuple[np.ndarray, np.ndarray]:
    path = Path(spec["file"])
    try:
        with open(path, encoding="utf-8", newline="") as f:
            reader = csv.reader(f)
            header = [h.strip() for h in next(reader)]
            for key in ("time_column", "column"):
                if spec[key] not in header:
                    raise UnknownNameError(f"csv signal {path}: no column {spec[key]!r}."
                                           + suggest(spec[key], header, "columns"))
            it, iv = header.index(spec["time_column"]), header.index(spec["column"])
            rows = [(float(r[it]), float(r[iv])) for r in reader if r]
    except FileNotFoundError:
        raise UnknownNameError(f"csv signal: file {path} not found") from None
    except (ValueError, IndexError, StopIteration) as e:
        raise CosimError(f"csv signal {path}: not a numeric CSV with a header line ({e})") from None
    t, v = (np.array(c, dtype=float) for c in zip(*rows)) if rows else (np.empty(0), np.empty(0))
    if t.size < 1 or not np.all(np.isfinite(t)) or not np.all(np.isfinite(v)) or np.any(np.diff(t) <= 0):
        raise CosimError(f"csv signal {path}: needs at least one row, finite values and strictly increasing "
                         f"{spec['time_column']!r}")
    return t, v


class _Source:
    """One additive signal, evaluated block by block at communication points k0..k1-1."""

    def __init__(self, spec: dict, start_time: float, step: float, n_points: int):
        self.spec, self.t0, self.h = spec, float(start_time), float(step)
        self.tol = 1e-9 * self.h
        self._rng, self._next = None, 0
        if spec["kind"] == "csv":
            self.data = _read_csv(spec)
            t_end = start_time + (n_points - 1) * step
            t = self.data[0]
            if spec["extrapolation"] == "error" and (start_time < t[0] - self.tol or t_end > t[-1] + self.tol):
                raise CosimError(f"csv signal {spec['file']} column {spec['column']!r} covers "
                                 f"{t[0]:g} .. {t[-1]:g} s, the run needs {start_time:g} .. {t_end:g} s "
                                 f"(or set extrapolation = \"hold\")")

    def values(self, k0: int, k1: int) -> np.ndarray:
        s, kind = self.spec, self.spec["kind"]
        k = np.arange(k0, k1)
        t = self.t0 + k * self.h
        if kind == "constant":
            return np.full(k.size, float(s["value"]))
        if kind == "step":
            return np.where(t >= s["time"] - self.tol, float(s["value"]), float(s["initial"]))
        if kind == "pulse":
            on = (t >= s["start"] - self.tol) & (t < s["start"] + s["duration"] - self.tol)
            return np.where(on, float(s["amplitude"]), 0.0)
        if kind == "noise":
            if self._rng is None or k0 != self._next:  # sequential blocks draw on; anything else restarts
                self._rng = np.random.default_rng(s["seed"])
                if k0:
                    self._rng.standard_normal(k0)
            self._next = k1
            return s["mean"] + s["std"] * self._rng.standard_normal(k.size)
        if kind == "csv":
            tt, vv = self.data
            if s["interpolation"] == "linear":
                out = np.interp(t, tt, vv)
            else:
                out = vv[np.clip(np.searchsorted(tt, t + self.tol, side="right") - 1, 0, tt.size - 1)]
            return s["scale"] * out
        raise AssertionError(kind)


def evaluate(chain: Sequence[Mapping], start_time: float, step: float, n_points: int) -> np.ndarray:
    """The sum of an input's signals at t_k, k = 0 .. n_points - 1 (checked with :func:`check`)."""
    total = np.zeros(n_points)
    for spec in chain:
        total += _Source(check(spec, "signal"), start_time, step, n_points).values(0, n_points)
    return total


class Chain:
    """A checked chain as the loop applies it: ``a x + b_k`` (a = 0 for an input's sum of signals).

    Parameters
    ----------
    specs : list of dict
        From :func:`check_chain`.
    transform : bool
        A transform of a connected value x (else an input's sum, independent of x).
    start_time, step : float
        The communication grid [s].
    n_points : int
        Communication points of the run (steps + 1).
    """

    def __init__(self, specs: Sequence[Mapping], transform: bool, start_time: float, step: float, n_points: int):
        self.specs = [dict(s) for s in specs]
        self.transform = transform
        # each additive element (and tare) is scaled by the product of the gains after it
        weights, w = [], 1.0
        for spec in reversed(self.specs):
            weights.append(w)
            if spec["kind"] == "gain":
                w *= spec["value"]
        weights.reverse()
        self.a = w if transform else 0.0
        """The factor on the connected value: the product of every gain (0 for an input)."""
        self._elements = [(spec, None if spec["kind"] == "tare" else _Source(spec, start_time, step, n_points), weight)
                          for spec, weight in zip(self.specs, weights) if spec["kind"] != "gain"]
        self._offset: float | None = None if self.has_tare else 0.0

    @property
    def has_tare(self) -> bool:
        return any(spec["kind"] == "tare" for spec, _, _ in self._elements)

    def start(self, x0: float) -> None:
        """Fix the tare constants from the connected value at the start time, `x0`."""
        if not self.has_tare:
            return
        # walk the chain forward at k = 0 keeping (a, b) of the prefix; a tare adds -(a x0 + b)
        a, b, tares = 1.0, 0.0, []
        first = iter([float(src.values(0, 1)[0]) for _, src, _ in self._elements if src is not None])
        for spec in self.specs:
            if spec["kind"] == "gain":
                a, b = a * spec["value"], b * spec["value"]
            elif spec["kind"] == "tare":
                tares.append(-(a * x0 + b))
                b += tares[-1]
            else:
                b += next(first)
        weights = [w for _, src, w in self._elements if src is None]
        self._offset = float(sum(c * w for c, w in zip(tares, weights)))

    def values(self, k0: int, k1: int) -> np.ndarray:
        """b_k for k0 <= k < k1 (call :meth:`start` first when the chain has a tare)."""
        if self._offset is None:
            raise CosimError("Chain.values before Chain.start")
        out = np.full(k1 - k0, self._offset)
        for _, src, weight in self._elements:
            if src is not None:
                out += weight * src.values(k0, k1)
        return out
