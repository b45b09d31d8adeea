"""Plain data to bytes and back: how a Python model's FMU state crosses a trust boundary.

An FMU state may come from a file, another process or a colleague, so its bytes are parsed as
data and never executed: :func:`decode` builds only ``None``, ``bool``, ``int``, ``float``,
``str``, ``list``, ``tuple``, ``dict`` (keys ``str``, ``int`` or ``float``) and numpy arrays of
float64, int64 or bool, refuses anything else with ValueError, and bounds the nesting depth and
every length by the bytes actually there. (Unlike pickle, which runs any callable a payload
names.) The format is a tag byte per value, little-endian fixed-size numbers:

    N T F            None, True, False
    i <int64>        f <float64>
    s <u32 n> bytes  UTF-8 text
    l|t <u32 n> ...  list, tuple of n values
    d <u32 n> ...    dict of n key, value pairs
    a <u8 dtype> <u8 ndim> <u32 dims>... raw   array (dtype 0 float64, 1 int64, 2 bool), C order
"""

from __future__ import annotations

import math
import struct

import numpy as np

MAX_DEPTH = 32
_DTYPES = (np.dtype("<f8"), np.dtype("<i8"), np.dtype("?"))
_U32 = struct.Struct("<I")
_I64 = struct.Struct("<q")
_F64 = struct.Struct("<d")


def encode(value) -> bytes:
    """The bytes of `value`, plain data only (TypeError names anything else)."""
    out = bytearray()
    _encode(value, out, 0, "state")
    return bytes(out)


def _encode(value, out: bytearray, depth: int, where: str) -> None:
    if depth > MAX_DEPTH:
        raise TypeError(f"{where}: nested deeper than {MAX_DEPTH}")
    if value is None:
        out += b"N"
    elif value is True or value is False or isinstance(value, np.bool_):
        out += b"T" if value else b"F"
    elif isinstance(value, (int, np.integer)):
        out += b"i" + _I64.pack(int(value))
    elif isinstance(value, (float, np.floating)):
        out += b"f" + _F64.pack(float(value))
    elif isinstance(value, str):
        data = value.encode("utf-8")
        out += b"s" + _U32.pack(len(data)) + data
    elif isinstance(value, (list, tuple)):
        out += (b"l" if isinstance(value, list) else b"t") + _U32.pack(len(value))
        for i, item in enumerate(value):
            _encode(item, out, depth + 1, f"{where}[{i}]")
    elif isinstance(value, dict):
        out += b"d" + _U32.pack(len(value))
        for key, item in value.items():
            if not isinstance(key, (str, int, float)) or isinstance(key, bool):
                raise TypeError(f"{where}: dict key {key!r} must be a str, int or float")
            _encode(key, out, depth + 1, where)
            _encode(item, out, depth + 1, f"{where}[{key!r}]")
    elif isinstance(value, np.ndarray):
        kind = {"f": 0, "i": 1, "b": 2}.get(value.dtype.kind)
        if kind is None or value.ndim > 8:
            raise TypeError(f"{where}: array of dtype {value.dtype} / {value.ndim} dims is not plain data")
        array = np.ascontiguousarray(value, dtype=_DTYPES[kind])
        out += b"a" + bytes((kind, array.ndim)) + b"".join(_U32.pack(n) for n in array.shape)
        out += array.tobytes()
    else:
        raise TypeError(f"{where}: a {type(value).__name__} is not plain data (None, bool, int, float, str, "
                        "list, tuple, dict, numpy array)")


def decode(data: bytes):
    """The value `encode` wrote; ValueError for anything else (nothing is executed)."""
    view = memoryview(data)
    value, end = _decode(view, 0, 0)
    if end != len(view):
        raise ValueError(f"{len(view) - end} bytes after the end of the data")
    return value


def _need(view, at: int, n: int) -> None:
    if n < 0 or at + n > len(view):
        raise ValueError(f"truncated at byte {at}: {n} more bytes needed, {len(view) - at} there")


def _decode(view, at: int, depth: int):
    if depth > MAX_DEPTH:
        raise ValueError(f"nested deeper than {MAX_DEPTH}")
    _need(view, at, 1)
    tag = view[at]
    at += 1
    if tag == 0x4E:                          # N
        return None, at
    if tag in (0x54, 0x46):                  # T F
        return tag == 0x54, at
    if tag == 0x69:                          # i
        _need(view, at, 8)
        return _I64.unpack_from(view, at)[0], at + 8
    if tag == 0x66:                          # f
        _need(view, at, 8)
        return _F64.unpack_from(view, at)[0], at + 8
    if tag == 0x73:                          # s
        _need(view, at, 4)
        n = _U32.unpack_from(view, at)[0]
        _need(view, at + 4, n)
        try:
            return str(view[at + 4:at + 4 + n], "utf-8"), at + 4 + n
        except UnicodeDecodeError as exc:
            raise ValueError(f"text at byte {at} is not UTF-8") from exc
    if tag in (0x6C, 0x74, 0x64):            # l t d
        _need(view, at, 4)
        n = _U32.unpack_from(view, at)[0]
        _need(view, at + 4, n)               # at least one byte per item: a bound before looping
        at += 4
        if tag == 0x64:
            out = {}
            for _ in range(n):
                key, at = _decode(view, at, depth + 1)
                if not isinstance(key, (str, int, float)) or isinstance(key, bool):
                    raise ValueError(f"a dict key before byte {at} is not a str, int or float")
                out[key], at = _decode(view, at, depth + 1)
            return out, at
        items = []
        for _ in range(n):
            item, at = _decode(view, at, depth + 1)
            items.append(item)
        return (items if tag == 0x6C else tuple(items)), at
    if tag == 0x61:                          # a
        _need(view, at, 2)
        kind, ndim = view[at], view[at + 1]
        if kind >= len(_DTYPES) or ndim > 8:
            raise ValueError(f"array at byte {at}: unknown dtype {kind} or {ndim} dimensions")
        at += 2
        _need(view, at, 4 * ndim)
        shape = tuple(_U32.unpack_from(view, at + 4 * i)[0] for i in range(ndim))
        at += 4 * ndim
        size = math.prod(shape) * _DTYPES[kind].itemsize
        _need(view, at, size)
        array = np.frombuffer(view[at:at + size], dtype=_DTYPES[kind]).reshape(shape).copy()
        return array, at + size
    raise ValueError(f"unknown tag {tag!r} at byte {at - 1}: not a state written by this FMU")


def non_finite(value, where: str = "state") -> str | None:
    """The first place in `value` that holds a NaN or an infinity, or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else where
    if isinstance(value, np.ndarray):
        return None if value.dtype.kind != "f" or np.isfinite(value).all() else where
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            bad = non_finite(item, f"{where}[{i}]")
            if bad:
                return bad
    if isinstance(value, dict):
        for key, item in value.items():
            bad = non_finite(item, f"{where}[{key!r}]")
            if bad:
                return bad
    return None
