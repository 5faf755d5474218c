"""`Array`: a numpy array on the wire (dtype code, shape, little-endian bytes).

An `Array` is a plain msgspec struct so that it encodes as a three-entry map
(``dtype``, ``shape``, ``data``) that any msgpack implementation can read.
Only two element types travel: little-endian float64 (``"f8"``) and int32 (``"i4"``).
"""
from __future__ import annotations

from typing import Any

import msgspec
import numpy as np

#: wire dtype code -> numpy dtype (always little-endian)
DTYPES: dict[str, np.dtype[Any]] = {"f8": np.dtype("<f8"), "i4": np.dtype("<i4")}
DTYPE_NAMES: dict[str, str] = {"f8": "float64", "i4": "int32"}
_F8, _I4 = np.dtype("<f8"), np.dtype("<i4")  # on a big-endian machine no native array is either


class Array(msgspec.Struct, frozen=True, kw_only=True):
    """An n-dimensional array: ``dtype`` code ("f8" | "i4"), ``shape``, row-major ``data`` bytes.

    After `protocol.decode`, ``data`` is a memoryview into the received buffer, so
    `numpy()` is zero-copy and **read-only**; call ``.copy()`` on it to modify.
    """

    dtype: str
    shape: tuple[int, ...]
    data: memoryview

    def numpy(self) -> np.ndarray:
        """Return the array as a numpy view on ``data`` (read-only when ``data`` is).

        Raises:
            ValueError: the dtype code is unknown or the byte length does not match the shape.
        """
        dtype = DTYPES.get(self.dtype)
        if dtype is not None:  # the common case first: a consistent array (checked by its shape)
            try:
                a = np.frombuffer(self.data, dtype=dtype).reshape(self.shape)
                if a.shape == tuple(self.shape):
                    return a
            except (ValueError, TypeError):
                pass
        # a consistent array took the path above, so array_problem names what is wrong
        raise ValueError(array_problem(self) or f"inconsistent array: dtype {self.dtype!r}, shape {self.shape}")


def to_array(values: Any, dtype: str | None = None) -> Array:
    """Pack a numpy array (or anything `numpy.asarray` takes) into an `Array`.

    The data is copied, so later changes to ``values`` never alter the message.

    Args:
        values: the array; integer arrays become int32, everything else float64 (unless ``dtype``).
        dtype: force a wire dtype code, "f8" or "i4".

    Raises:
        ValueError: unknown ``dtype`` code, or an integer value that does not fit in int32.
    """
    if type(values) is np.ndarray and dtype is None:
        # the hot path (a service's every message): a native float64 or int32 array packs as is
        # (tobytes copies in C order, whatever the strides), 3 -> ~1.2 us
        if values.dtype is _F8:
            return Array(dtype="f8", shape=values.shape, data=memoryview(values.tobytes()))
        if values.dtype is _I4:
            return Array(dtype="i4", shape=values.shape, data=memoryview(values.tobytes()))
    a = np.asarray(values)
    if dtype is None:
        dtype = "i4" if a.dtype.kind in "iub" else "f8"
    if dtype not in DTYPES:
        raise ValueError(f"to_array: dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    if dtype == "i4" and a.size and a.dtype.kind in "iu" and (a.min() < -(2**31) or a.max() >= 2**31):
        raise ValueError("to_array: integer values do not fit in int32")
    a = np.ascontiguousarray(a, dtype=DTYPES[dtype])
    return Array(dtype=dtype, shape=tuple(int(n) for n in a.shape), data=memoryview(a.tobytes()))


def array_problem(arr: Array) -> str:
    """Return "" if ``arr`` is self-consistent, else a sentence saying what is wrong."""
    dtype = DTYPES.get(arr.dtype)
    if dtype is None:
        return f"unknown dtype code {arr.dtype!r} (expected one of {sorted(DTYPES)})"
    count = 1
    for n in arr.shape:  # a plain loop: this runs for every array received (1.4 -> 0.26 us)
        if n < 0:
            return f"negative dimension in shape {arr.shape}"
        count *= n
    expected = count * dtype.itemsize
    data = arr.data
    got = data.nbytes if type(data) is memoryview else memoryview(data).nbytes
    if got != expected:
        shape = "(" + ",".join(map(str, arr.shape)) + ("," if len(arr.shape) == 1 else "") + ")"
        return f"expected {expected} bytes for shape {shape} {DTYPE_NAMES[arr.dtype]}, got {got}"
    return ""
