"""The arguments of mdl's C functions as one vector of 64-bit integers: the *descriptor*.

mdl's compiled functions are C functions with one signature, ``int64 f(int64 *d)``, so
their machine code can be kept as object files and called through ctypes without numba
(sim/core/objects.py).  A ``Layout`` lists a function's arguments in order, each a scalar
(``ndim`` 0: an int64, a float64 by its bits, a bool as 0 or 1) or a C-contiguous array (its
address, then its shape).  ``Layout.pack`` writes a call's descriptor here, in Python and
without numba; the function reads it back at ``Layout.offsets`` (an integer as ``d[k]``, the
rest with base/compiled.py's ``c_float``, ``c_array1`` ...), from the same table: the order
is written once.

The caller holds the arrays until the call returns: the compiled code borrows them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

F64, I64, I32, C128, BOOL = (np.dtype(t) for t in (np.float64, np.int64, np.int32, np.complex128, np.bool_))


@dataclass(frozen=True)
class Layout:
    """A C function's arguments: ``fields`` are (name, dtype, ndim), ndim 0 for a scalar."""

    fields: tuple[tuple[str, np.dtype, int], ...]

    @property
    def offsets(self) -> dict[str, int]:
        """Where each argument starts in the descriptor (an array: its address, then its shape)."""
        out, at = {}, 0
        for name, _, ndim in self.fields:
            out[name] = at
            at += 1 + ndim  # a scalar, or an address and ndim lengths
        return out

    def at(self, *names: str) -> tuple[int, ...]:
        """The offsets of the arguments ``names``."""
        offsets = self.offsets
        return tuple(offsets[n] for n in names)

    @property
    def size(self) -> int:
        return sum(1 + ndim for _, _, ndim in self.fields)

    def pack(self, *values) -> np.ndarray:
        """The descriptor of a call with ``values``, in the order of ``fields``."""
        d = []
        for (name, dtype, ndim), v in zip(self.fields, values, strict=True):
            if ndim == 0:
                d.append(int(np.float64(v).view(np.int64)) if dtype == F64 else int(v))
                continue
            if v.dtype != dtype or v.ndim != ndim or not v.flags.c_contiguous:
                raise TypeError(f"the argument {name} must be a C-contiguous {ndim}-D {dtype} array, "
                                f"not {v.ndim}-D {v.dtype}{'' if v.flags.c_contiguous else ' (not contiguous)'}")
            d.append(v.__array_interface__["data"][0])
            d.extend(v.shape)
        return np.array(d, dtype=np.int64)


__all__ = ["BOOL", "C128", "F64", "I32", "I64", "Layout"]
