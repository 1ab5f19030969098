"""Leaf checks of single wire values, shared by the field kinds and the fast paths.

A ``_get_*`` check takes a received (unpacked msgpack) value and returns it, or raises :class:`WireError`
naming ``where``, the field path ("pose.lhat"); a ``_put_*`` check takes an attribute of a message object and
returns what msgpack will send.  Floats are float64 (finite on the wire), points ``[x, y]`` pairs, arrays
``{"dtype": "<f8", "shape": [...], "data": <bin>}`` maps of raw little-endian float64 in C order.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np

from supcov.wire.context import _ITEMSIZE, DTYPE, WireContext, WireError


def _what(v: Any) -> str:
    """A short description of a received value for messages (never the repr of something huge)."""
    if v is None or isinstance(v, (bool, float)):
        return repr(v)
    if isinstance(v, int):
        return repr(v) if abs(v) < 10 ** 20 else "a huge integer"
    if isinstance(v, str):
        return repr(v) if len(v) <= 40 else repr(v[:40]) + "..."
    if isinstance(v, (bytes, bytearray)):
        return repr(bytes(v)) if len(v) <= 16 else f"{len(v)} bytes"
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return f"a map of {len(v)}"
    return f"a {type(v).__name__}"


def _get_float(v: Any, where: str) -> float:
    if type(v) is not float:
        raise WireError(f"{where}: must be a float, got {_what(v)}")
    if not math.isfinite(v):
        raise WireError(f"{where}: must be finite, got {v!r}")
    return v


def _get_int(v: Any, where: str, lo: int, hi: int) -> int:
    if type(v) is not int:
        raise WireError(f"{where}: must be an integer, got {_what(v)}")
    if not lo <= v <= hi:
        raise WireError(f"{where}: {v} is outside [{lo}, {hi}]")
    return v


def _get_list(v: Any, where: str, lo: int, hi: int) -> list:
    if type(v) is not list:
        raise WireError(f"{where}: must be a list, got {_what(v)}")
    if not lo <= len(v) <= hi:
        raise WireError(f"{where}: has {len(v)} elements, expected {lo}..{hi}")
    return v


def _check_keys(m: dict, expected: frozenset, where: str) -> None:
    if m.keys() != expected:
        missing = sorted(expected - m.keys())
        if missing:
            raise WireError(f"{where}: missing field {missing[0]!r}")
        extra = next(k for k in m if k not in expected)
        raise WireError(f"{where}: unexpected field {_what(extra)}")


def _get_map(v: Any, where: str, keys: frozenset) -> dict:
    if type(v) is not dict:
        raise WireError(f"{where}: must be a map, got {_what(v)}")
    _check_keys(v, keys, where)
    return v


def _as_float(x: Any, where: str) -> float:
    if isinstance(x, (str, bytes)):  # float("1.5") would succeed
        raise WireError(f"{where}: must be a number, got {_what(x)}")
    return float(x)


def _put_float(x: Any, where: str) -> float:
    x = _as_float(x, where)
    if not math.isfinite(x):
        raise WireError(f"{where}: cannot send non-finite {x!r}")
    return x


def _put_int(x: Any, where: str, lo: int, hi: int) -> int:
    if isinstance(x, bool):
        raise WireError(f"{where}: must be an integer, got a bool")
    x = operator.index(x)  # np.int64 → int; a float raises TypeError
    if not lo <= x <= hi:
        raise WireError(f"{where}: {x} is outside [{lo}, {hi}]")
    return x


def _put_vec2(p: Any, where: str) -> list[float]:
    if len(p) != 2:
        raise WireError(f"{where}: must be a point (x, y), got {len(p)} values")
    return [_put_float(p[0], where), _put_float(p[1], where)]


def _get_vec2(v: Any, where: str) -> tuple[float, float]:
    _get_list(v, where, 2, 2)
    return _get_float(v[0], f"{where}[0]"), _get_float(v[1], f"{where}[1]")


_ARRAY_KEYS = frozenset({"dtype", "shape", "data"})


def _put_array(a: Any, where: str, ndim: int, cols: int | None = None) -> dict:
    arr = np.asarray(a, dtype=DTYPE)
    if arr.ndim != ndim or (cols is not None and arr.shape[-1] != cols):
        raise WireError(f"{where}: must have shape {'(n, 2)' if cols else f'{ndim} dimensions'}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise WireError(f"{where}: cannot send NaN or infinite values")
    return {"dtype": DTYPE, "shape": list(arr.shape), "data": arr.tobytes()}  # tobytes is C order


def _get_array(v: Any, where: str, dims: tuple[tuple[int, int], ...]) -> np.ndarray:
    """A float64 array whose axis n has a length in ``dims[n]`` (inclusive range)."""
    _get_map(v, where, _ARRAY_KEYS)
    if v["dtype"] != DTYPE:
        raise WireError(f"{where}.dtype: only {DTYPE!r} (little-endian float64) is accepted, got {_what(v['dtype'])}")
    shape = _get_list(v["shape"], f"{where}.shape", len(dims), len(dims))
    for n, (lo, hi) in zip(shape, dims):
        _get_int(n, f"{where}.shape", lo, hi)
    data = v["data"]
    if type(data) is not bytes:
        raise WireError(f"{where}.data: must be bin, got {_what(data)}")
    need = math.prod(shape) * _ITEMSIZE
    if len(data) != need:
        raise WireError(f"{where}.data: shape {shape} needs {need} bytes, got {len(data)}")
    # astype copies: the caller gets its own writable, native-order array, not a view of the payload.
    arr = np.frombuffer(data, dtype=DTYPE).astype(np.float64).reshape(shape)
    if not np.isfinite(arr).all():
        raise WireError(f"{where}: contains NaN or infinite values")
    return arr


def _get_block(i0: Any, j0: Any, a: Any, where: str, ctx: WireContext) -> tuple[int, int, np.ndarray]:
    """A block (i0, j0, values) of grid cells that must lie inside the grid."""
    ny, nx = ctx.grid_shape
    i0 = _get_int(i0, f"{where}.i0", 0, ny)
    j0 = _get_int(j0, f"{where}.j0", 0, nx)
    return i0, j0, _get_array(a, f"{where}.a", ((0, ny - i0), (0, nx - j0)))
