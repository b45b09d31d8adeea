"""The C law in Python through ctypes: the controller at C speed, as a `drc_cosim.blocks.Block`.

`NativeControl(params)` is `DelayedReferenceControl(params)` computed by the C twin
(``control/native/drc_law.c``, the FMU's law) instead of the Python reference implementation: the
same inputs, outputs and numbers (bit for bit, tests/test_native_xval.py), for the runs where the
controller's Python cost matters (the comparison study, tuning sweeps). The Python class stays the
readable oracle; there is no second Python implementation of the law.

How: the law's sources, a small adapter (``drc_fast.c``: values by FMU value reference in, the
law's structs bound by the FMU's own generated table ``fmu_config.h``) and the controller's
generated headers (``drc_config.h``: r, n, plan mode; ``drc_maps.h``: the strain maps) are
compiled once per user and source version by `drc_fmu.native` (cache folder, content-hashed
names). Parameters that change from run to run (gains, the move, the correction's filter) are
values, not code: one library serves every controller of the same structure and maps.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import math
from collections.abc import Mapping

import numpy as np

from . import native_files
from .parameters import VECTOR_FIELDS, DRCParameters, input_names, output_names

STEM = "drc_fast"
_MSG = 1024


def _generated(params: DRCParameters) -> dict[str, str]:
    """The headers of this controller's structure: the FMU's table and the law's configuration."""
    from ..fmi import description as describe

    spec = describe.drc_spec(params, STEM, "", None, ())
    return {"fmu_config.h": describe.config_header(spec),
            "drc_config.h": describe.drc_config_header(params, STEM),
            **native_files.generated(params)}, spec


def _structure(params: DRCParameters) -> DRCParameters:
    """`params` with every declared value fixed (zeros, the class defaults): only the structure
    (names, r, n, plan mode, history, maps) is left, so that one library serves every value."""
    from ..params import declared

    fields = {p.name: np.zeros(params.shape(p.name)) if p.name in VECTOR_FIELDS else p.default
              for p in declared(DRCParameters)}
    return dataclasses.replace(params, **fields)


def _library(params: DRCParameters):
    from .. import native

    texts, _ = _generated(_structure(params))
    spec = _generated(params)[1]
    digest = hashlib.sha256("\0".join(f"{k}\0{v}" for k, v in sorted(texts.items())).encode()).hexdigest()[:16]
    folder = native.cache_dir() / "drc_fast_headers" / digest
    if not all((folder / name).is_file() for name in texts):
        folder.mkdir(parents=True, exist_ok=True)
        for name, text in texts.items():
            tmp = folder / f".{name}.part"
            tmp.write_text(text)
            tmp.replace(folder / name)
    sources = [*native_files.SOURCES.values(), native_files.NATIVE_DIR / "drc_fast.c",
               *(folder / name for name in sorted(texts))]
    lib = native.load(STEM, sources)
    if not getattr(lib, "_drc_fast_typed", False):
        double_p = ctypes.POINTER(ctypes.c_double)
        lib.drc_fast_size.restype = ctypes.c_size_t
        lib.drc_fast_nvars.restype = ctypes.c_int
        lib.drc_fast_init.argtypes = [ctypes.c_void_p, double_p, ctypes.c_double, ctypes.c_char_p, ctypes.c_size_t]
        lib.drc_fast_outputs.argtypes = [ctypes.c_void_p, double_p, ctypes.c_char_p, ctypes.c_size_t]
        lib.drc_fast_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, double_p,
                                      ctypes.c_char_p, ctypes.c_size_t]
        lib._drc_fast_typed = True
    return lib, spec


class NativeControl:
    """`DelayedReferenceControl` computed by the C law (module docstring); a Block.

    Parameters
    ----------
    params : DRCParameters
        Validated on construction (the Python messages).
    t0 : float
        Time of the first sample instant [s].

    Inputs left out of a step keep their start values (``q_meas`` 0, ``dq_gate`` 1), as an
    unconnected FMU input does; ``q_meas`` is read only with ``map_angle = "measured"``.
    `get_state` returns the law's state as bytes (plain data).
    """

    def __init__(self, params: DRCParameters, t0: float = 0.0):
        problems = params.errors()
        if problems:
            raise ValueError("; ".join(problems))
        self.params = params
        self.inputs = input_names(params)
        self.outputs = output_names(params)
        self._lib, spec = _library(params)
        # a ctypes array: setting and reading single items costs less than through numpy
        self._values = (ctypes.c_double * self._lib.drc_fast_nvars())()
        vr = {}
        for var in spec.variables:
            p = var.param
            vr[p.name] = var.vr
            if p.kind is str:
                self._values[var.vr] = float(list(p.choices).index(p.default))
            elif p.kind is bool:
                self._values[var.vr] = 1.0 if p.default else 0.0
            else:
                self._values[var.vr] = float(p.default)
        self._in = {name: vr[name] for name in self.inputs}
        self._out = [vr[name] for name in self.outputs]
        self._law = ctypes.create_string_buffer(self._lib.drc_fast_size())
        self._msg = ctypes.create_string_buffer(_MSG)
        self._ptr = ctypes.cast(self._values, ctypes.POINTER(ctypes.c_double))
        self._step = self._lib.drc_fast_step
        self.reset(t0)

    def _fail(self, what: str):
        raise ValueError(f"{what}: {self._msg.value.decode()}")

    def reset(self, t0: float = 0.0) -> None:
        if not math.isfinite(t0) or abs(t0) / self.params.sample_period >= 2.0 ** 52:
            raise ValueError(f"start time t0 = {t0!r} s must be finite and |t0| / sample_period < 2^52 "
                             "(the sample grid must be countable from it)")
        if self._lib.drc_fast_init(self._law, self._ptr, float(t0), self._msg, _MSG):
            self._fail("parameters")
        if self._lib.drc_fast_outputs(self._law, self._ptr, self._msg, _MSG):
            self._fail("outputs")

    def output(self) -> dict[str, float]:
        values = self._values
        return dict(zip(self.outputs, [values[i] for i in self._out]))

    def step(self, t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]:
        values, where = self._values, self._in
        try:
            for name, value in inputs.items():
                values[where[name]] = value
        except KeyError as exc:
            raise KeyError(f"{exc.args[0]!r} is not an input; inputs are {', '.join(self.inputs)}") from None
        except TypeError:
            raise ValueError(f"inputs must be numbers; got {dict(inputs)!r}") from None
        if self._step(self._law, t, h, self._ptr, self._msg, _MSG):
            self._fail(f"step at t = {t!r} s")
        return dict(zip(self.outputs, [values[i] for i in self._out]))

    def get_state(self) -> bytes:
        return self._law.raw + bytes(self._values)

    def set_state(self, state: bytes) -> None:
        size = len(self._law.raw)
        ctypes.memmove(self._law, state[:size], size)
        ctypes.memmove(self._values, state[size:], ctypes.sizeof(self._values))
