"""The compiled plant step: one C call per communication step (servo, generalized-alpha, model, outputs).

`Plant` (``model="nonlinear"``) runs its steps here unless ``kernel=False`` or
``DRC_COSIM_NO_KERNEL=1``; the Python model (`drc_fmu.mechanics.fourbar.FourBar`,
`drc_fmu.plant.integrators.GeneralizedAlpha`, `drc_fmu.plant.servo.Servo`) stays the
definition of the physics and the test oracle (agreement to 1e-12 relative, tests/test_plant_kernel.py).
Python prepares the structure once (`FourBar.element_structure`, the servo's exact drive
coefficients per step length); C does the arithmetic (``native/plant_step.c``).

Finding the library (`load`): a prebuilt copy next to this module (a wheel, or the plant FMU's
embedded package), else the per-user cache of `drc_fmu.native`, else compiled there once
(one ``cc`` run, about 0.5 s; see `drc_fmu.native`). Never written into the package folder.
"""

from __future__ import annotations

import ctypes
import math
import os
from pathlib import Path

import numpy as np

from ..mechanics.curvature import GAUSS_POINTS
from .integrators import REFRESH_REACH

try:
    from .. import native
except ImportError:   # a copy of the package without the build helper (an FMU that embeds only the plant)
    native = None

NATIVE_DIR = Path(__file__).resolve().parent / "native"
SOURCES = (NATIVE_DIR / "plant_step.c", NATIVE_DIR / "plant_step.h")
"""The kernel's C sources (the header is hashed with them)."""

STEM = "drc_plant"
FLAGS = ("-ftree-vectorize", "-fvect-cost-model=cheap", "-funroll-loops")
"""Beyond `drc_fmu.native.CFLAGS` (``-O2 -ffp-contract=off``): vectorize the element products and the
inverse's application (no reassociation: the results are those of the scalar code); about 25 % fewer
instructions per step. ``-O3`` was measured at 8 % more instructions per step (callgrind, (1, 2, 7));
``-march=native`` is left out because a prebuilt library (a wheel, the plant FMU) must run on any x86-64."""
ABI = 5
GAUSS = GAUSS_POINTS  # DRC_PLANT_GAUSS: curvature stiffening's points per element (`load` checks the struct size)
LEVELS = 5            # h and four halvings (Plant's step halving down to h / 16)
DRIVE_N = 12
INFO = 8
DISABLE_ENV = "DRC_COSIM_NO_KERNEL"
"""Set to 1 to run the Python oracle everywhere (no compiler needed)."""

OK, ASSEMBLY, CONVERGENCE, DIVERGED, SINGULAR, BAD_CALL = range(6)

_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int32)


class Model(ctypes.Structure):
    """Mirror of ``DrcPlantModel`` (native/plant_step.h); `load` checks the sizes agree."""

    _fields_ = [
        ("n_full", ctypes.c_int32), ("n_free", ctypes.c_int32), ("n_elements", ctypes.c_int32 * 3),
        ("gauge_links", ctypes.c_int32 * 3), ("servo_on", ctypes.c_int32), ("feedforward", ctypes.c_int32),
        ("max_iter", ctypes.c_int32), ("geometric", ctypes.c_int32), ("curvature", ctypes.c_int32),
        ("term_start", ((ctypes.c_int32 * 6) * 2) * 3),
        ("nodes", _ip * 3), ("term_entry", (_ip * 2) * 3), ("term_value", (_dp * 2) * 3),
        ("lumped", _dp), ("sens_index", _ip), ("sens_value", _dp), ("gravity", _dp), ("gauges", _dp),
        *((name, ctypes.c_double) for name in (
            "frame", "crank", "coupler", "follower", "eta", "lam", "EA")),
        ("element_length", ctypes.c_double * 3),
        ("curv_xi", ctypes.c_double * GAUSS), ("curv_weight", (ctypes.c_double * GAUSS) * 3),
        *((name, ctypes.c_double) for name in (
            "alpha_m", "alpha_f", "gamma", "beta",
            "tol", "refresh_ratio", "extrapolate", "refresh_reach", "Kpp", "T_ff", "torque_limit", "count",
            "ripple_amplitude", "ripple_periods")),
        ("drive", (ctypes.c_double * DRIVE_N) * LEVELS),
    ]


class Call(ctypes.Structure):
    """Mirror of ``DrcPlantCall``: the pointers of one plant and the inputs of the next step."""

    _fields_ = [("model", ctypes.c_void_p), ("state", _dp), ("work", _dp), ("iwork", _ip), ("out", _dp),
                ("info", _dp), ("q_ref_start", ctypes.c_double), ("q_ref_end", ctypes.c_double),
                ("disturbance", ctypes.c_double), ("h", ctypes.c_double), ("count", ctypes.c_int32),
                ("pad", ctypes.c_int32)]


TERM_RTOL = 1e-14
"""Trigonometric coefficients below this fraction of a link's largest are the fit's rounding
noise of exact zeros (a frame element's matrix has 44 non-zero coefficients of 180) and are left out."""


UPPER = (np.arange(6)[:, None] <= np.arange(6)[None, :]).ravel()
"""Row + column entries on or above the diagonal of a 6 x 6 matrix."""


def sparse_terms(coef: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, entry, value): the non-zero entries on and above the diagonal of symmetric (5, 6, 6)
    coefficients C_j, by harmonic j (the C step mirrors the rest: the element matrices are symmetric).

    ``entry[start[j]:start[j + 1]]`` (6 row + column) and ``value[...]`` are those of C_j.
    """
    flat = np.asarray(coef, dtype=float).reshape(5, 36)
    if not np.array_equal(coef, np.transpose(coef, (0, 2, 1))):
        raise ValueError("element matrix coefficients must be symmetric")
    keep = (np.abs(flat) > TERM_RTOL * np.abs(flat).max()) & UPPER
    start = np.concatenate([[0], np.cumsum(keep.sum(axis=1))]).astype(np.int32)
    entry = np.concatenate([np.flatnonzero(row) for row in keep]).astype(np.int32)
    return start, entry, flat[keep].copy()


def sparse_rows(matrix: np.ndarray, width: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(indices, values), (rows, width) each: the non-zero entries of each row of `matrix`, zero-padded."""
    rows = matrix.shape[0]
    index, value = np.zeros((rows, width), dtype=np.int32), np.zeros((rows, width))
    for i, row in enumerate(matrix):
        nz = np.flatnonzero(row)
        if nz.size > width:
            raise ValueError(f"row {i} of the sensitivity map has {nz.size} non-zero entries (at most {width})")
        index[i, :nz.size], value[i, :nz.size] = nz, row[nz]
    return index, value


def enabled() -> bool:
    """False when ``DRC_COSIM_NO_KERNEL`` is set to anything but ``0`` or empty, or without `drc_fmu.native`."""
    return native is not None and os.environ.get(DISABLE_ENV, "") in ("", "0")


def compile_library(out_dir: Path) -> Path:
    """Compile the kernel into `out_dir` (for a wheel or an FMU that ships it prebuilt); return the file."""
    return native.compile_library(STEM, SOURCES, Path(out_dir), FLAGS)


_LIB = None


def load(reporter=None) -> ctypes.CDLL:
    """The kernel library, with its functions typed; compiled into the user cache on first use.

    Raises
    ------
    drc_fmu.native.NativeBuildError
        No compiler, a failed build, or a library whose layout does not match this module.
    """
    global _LIB
    if _LIB is not None:
        return _LIB
    if native is None:
        raise ImportError("drc_fmu.native (the C build helper) is not part of this package: no compiled plant step")
    lib = native.load(STEM, SOURCES, search=(Path(__file__).resolve().parent, NATIVE_DIR), flags=FLAGS,
                      reporter=reporter)
    size = ctypes.c_size_t
    for name, res, args in (
            ("drc_plant_abi", ctypes.c_int32, []), ("drc_plant_model_size", size, []),
            ("drc_plant_state_size", size, [ctypes.c_int32]), ("drc_plant_work_size", size, [ctypes.c_int32] * 2),
            ("drc_plant_iwork_size", size, [ctypes.c_int32] * 2), ("drc_plant_invalidate", None, [ctypes.c_void_p]),
            ("drc_plant_step", ctypes.c_int32, [ctypes.c_void_p]),
            ("drc_plant_outputs", ctypes.c_int32, [ctypes.c_void_p] * 5),
            ("drc_plant_residual", ctypes.c_int32, [ctypes.c_void_p] * 5 + [ctypes.c_double, ctypes.c_void_p]),
            ("drc_plant_iteration_matrix", ctypes.c_int32, [ctypes.c_void_p] * 4 + [ctypes.c_double, ctypes.c_void_p])):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    if lib.drc_plant_abi() != ABI or lib.drc_plant_model_size() != ctypes.sizeof(Model):
        raise native.NativeBuildError(
            f"the plant kernel library does not match drc_fmu.plant.kernel (ABI {lib.drc_plant_abi()}, "
            f"model struct {lib.drc_plant_model_size()} bytes; expected ABI {ABI}, {ctypes.sizeof(Model)} bytes)")
    _LIB = lib
    return lib


def _pointer(array: np.ndarray, kind=_dp):
    return array.ctypes.data_as(kind)


def model_tables(structure: dict) -> tuple[Model, list]:
    """The structure part of a `Model` (`FourBar.element_structure` as C tables) and the arrays it
    points into (keep them alive as long as the struct or a copy of it): the same for every plant
    of equal parameters (`drc_fmu.plant.prepared.kernel_tables` caches it)."""
    s = structure
    keep = []

    def held(array, dtype=np.float64):
        array = np.array(array, dtype=dtype, order="C")   # a copy: the C side reads it for the struct's life
        array.setflags(write=False)
        keep.append(array)
        return array

    m = Model()
    m.n_full, m.n_free = int(s["n_full"]), int(s["n_free"])
    for link in range(3):
        nodes = held(s["nodes"][link], np.int32)
        m.n_elements[link] = nodes.shape[0] - 1
        m.nodes[link] = _pointer(nodes, _ip)
        for kind, name in enumerate(("mass_coef", "stiff_coef")):
            start, entry, value = sparse_terms(s[name][link])
            m.term_start[link][kind][:] = start.tolist()
            m.term_entry[link][kind] = _pointer(held(entry, np.int32), _ip)
            m.term_value[link][kind] = _pointer(held(value))
        m.gauge_links[link] = int(s["gauge_links"][link])
    m.lumped = _pointer(held(s["lumped"]))
    index, value = sparse_rows(np.asarray(s["sensitivity_map"], dtype=float))
    m.sens_index = _pointer(held(index, np.int32), _ip)
    m.sens_value = _pointer(held(value))
    m.gravity = _pointer(held(s["gravity"]))
    m.gauges = _pointer(held(s["gauges"]))
    for name in ("frame", "crank", "coupler", "follower", "eta", "lam"):
        setattr(m, name, float(s[name]))
    m.geometric = bool(s["geometric"])
    m.EA = float(s["EA"])
    m.element_length[:] = [float(v) for v in s["element_lengths"]]
    m.curvature = bool(s["curvature"])
    points, weights = np.asarray(s["curvature_points"], dtype=float), np.asarray(s["curvature_weights"], dtype=float)
    if points.shape != (GAUSS,) or weights.shape != (3, GAUSS):
        raise ValueError(f"curvature_points {points.shape} / curvature_weights {weights.shape}: expected ({GAUSS},) "
                         f"and (3, {GAUSS}) (the kernel's Gauss points per element)")
    m.curv_xi[:] = points.tolist()
    for link in range(3):
        m.curv_weight[link][:] = weights[link].tolist()
    return m, keep


class Kernel:
    """One plant's compiled step: the structure as C data and the work arrays, built once.

    Parameters
    ----------
    structure : dict or None
        `drc_fmu.mechanics.fourbar.FourBar.element_structure` (None when `tables` is given).
    integrator : GeneralizedAlpha
        Source of the integrator's coefficients and Newton settings.
    servo : Servo or None
        The servo (None: no motor torque).
    lib : ctypes.CDLL, optional
        `load()` by default.
    tables : (Model, list), optional
        `model_tables(structure)`, when the caller has them (cached per parameters).
    """

    def __init__(self, structure: dict, integrator, servo, lib=None, tables=None):
        self.lib = lib = lib or load()
        self.servo = servo
        template, keep = tables if tables is not None else model_tables(structure)
        e, N = int(template.n_free), int(template.n_full)
        self.n_free, self.n = e, e + 1
        # a copy of the template: its pointers go into `keep`, which this kernel holds
        m = self.model = Model.from_buffer_copy(template)
        g = integrator
        m.alpha_m, m.alpha_f, m.gamma, m.beta = g.alpha_m, g.alpha_f, g.gamma, g.beta
        m.tol, m.refresh_ratio, m.extrapolate, m.max_iter = g.tol, g.refresh_ratio, g.extrapolate, g.max_iter
        m.refresh_reach = REFRESH_REACH
        m.servo_on = servo is not None
        if servo is not None:
            gains = servo.gains
            m.feedforward = bool(gains.feedforward)
            m.Kpp, m.T_ff, m.torque_limit = gains.Kpp, gains.T_ff, gains.torque_limit
            m.count, m.ripple_amplitude, m.ripple_periods = servo.count, gains.ripple_amplitude, gains.ripple_periods
        self._keep = (template, keep)
        self.state = np.zeros(lib.drc_plant_state_size(e))
        self.work = np.zeros(lib.drc_plant_work_size(N, e))
        self.iwork = np.zeros(lib.drc_plant_iwork_size(N, e), dtype=np.int32)
        self.out = np.zeros(7)
        self.info = np.zeros(INFO)
        self.h = 0.0
        self._model_ptr = ctypes.addressof(m)
        self._ptrs = tuple(a.ctypes.data for a in (self.state, self.work, self.iwork, self.out, self.info))
        call = self.call = Call()
        call.model = self._model_ptr
        call.state, call.work, call.out, call.info = (_pointer(a) for a in (self.state, self.work, self.out, self.info))
        call.iwork = _pointer(self.iwork, _ip)
        self._call = ctypes.c_void_p(ctypes.addressof(call))
        self._step = lib.drc_plant_step
        n = self.n
        # views of the state (layout in native/plant_step.h)
        self.views = {"x": self.state[:n], "v": self.state[n:2 * n], "acc": self.state[2 * n:3 * n],
                      "acc_prev": self.state[3 * n:4 * n], "a": self.state[4 * n:5 * n]}
        self.servo_view = self.state[5 * n:5 * n + 5]
        self.matrix_h = self.state[5 * n + 5:5 * n + 6]
        self.matrix = self.state[5 * n + 6:].reshape(n, n)

    def set_step(self, h: float) -> None:
        """Drive coefficients for internal step `h` [s] and its halvings (as `Servo.coefficients`)."""
        table = self.model.drive
        for level in range(LEVELS):
            row = table[level]
            row[0] = h
            if self.servo is not None:
                c = self.servo.coefficients(h)
                row[1:12] = (c.p00, c.p01, c.p10, c.p11, c.i_e0, c.t_e0, c.i_e1, c.t_e1, c.decay, c.ki_h,
                             math.exp(-h / self.servo.gains.T_ff))
            h = 0.5 * h
        self.h = table[0][0]

    def invalidate(self) -> None:
        """Forget cached factorizations (after the iteration matrix in `state` was replaced)."""
        self.lib.drc_plant_invalidate(self._ptrs[1])

    def set_split(self, h: float, count: int) -> None:
        """The internal step `h` [s] and how many of them make one call of the C step (`Plant.step_vector`
        sets only the reference's end and the disturbance per call; the C step carries the start on)."""
        if h != self.h:
            self.set_step(h)
            self.call.h = h
        self.call.count = count

    def residual(self, x, v, acc, load_q: float = 0.0) -> np.ndarray:
        """Newton residual ``f + b load_q - M_gen acc`` at (x, v) (a test entry point)."""
        x, v, acc = (np.ascontiguousarray(a, dtype=float) for a in (x, v, acc))
        res = np.empty(self.n)
        code = self.lib.drc_plant_residual(self._model_ptr, self._ptrs[1], x.ctypes.data, v.ctypes.data,
                                           acc.ctypes.data, float(load_q), res.ctypes.data)
        if code:
            raise ValueError(f"kernel residual failed with code {code} at q = {x[-1]!r}")
        return res

    def iteration_matrix(self, x, v, h: float) -> np.ndarray:
        """``M_gen + gamma' C_t + beta' K_t`` for step `h` at (x, v) (a test entry point)."""
        x, v = (np.ascontiguousarray(a, dtype=float) for a in (x, v))
        matrix = np.empty((self.n, self.n))
        code = self.lib.drc_plant_iteration_matrix(self._model_ptr, self._ptrs[1], x.ctypes.data, v.ctypes.data,
                                                   float(h), matrix.ctypes.data)
        self.invalidate()
        if code:
            raise ValueError(f"kernel iteration matrix failed with code {code} at q = {x[-1]!r}")
        return matrix

    def outputs(self) -> int:
        state, work, _, out, info = self._ptrs
        return self.lib.drc_plant_outputs(self._model_ptr, state, work, out, info)
