"""The arguments of the core's entry points, made in Python and without numba.

The core's entry points take their arrays as one vector of 64-bit integers, the
*descriptor*: a C signature, ``int64 f(int64 *d)``, which machine code loaded without numba
(objects.py) can be called with through ctypes.  The descriptor holds the model's eight
integers (``md``, model_calls.py), then one integer of the call, then, for each array in
the order of ``RUN`` (or ``EVALUATE``), its address and its shape.  ``pack`` writes it here
and c_entries.py reads it back, both from these tables: the order is written once.

Every array must be C-contiguous with its table's element type and number of dimensions
(``pack`` checks): the compiled code indexes it as such.  The caller holds the arrays until
the call returns; the core borrows them (model_calls.borrowed).
"""

from __future__ import annotations

import numpy as np

from .constants import RK_DENSE, RK_STAGES_EXT

F64, I64, C128 = np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.complex128)
HEAD = 9  # md (8 integers), then the call's integer (per_step; 0 for evaluate)

# (name, element type, dimensions), in the descriptor's order.
RUN = (("ints", I64, 1), ("reals", F64, 1), ("E", F64, 2), ("MT", F64, 2),
       ("lam", C128, 1), ("VT", C128, 2), ("VinvT", C128, 2), ("P", F64, 2),
       ("Y0", F64, 2), ("out_x", F64, 2), ("out_res", F64, 2), ("stop", I64, 1), ("rec", F64, 2),
       ("Fd", F64, 2), ("Ks", F64, 2), ("work", F64, 2), ("vec", F64, 2), ("bits", F64, 1), ("res", F64, 1))
EVALUATE = (("Y", F64, 2), ("F", F64, 2), ("L", F64, 2), ("bits", F64, 2))


def offsets(table) -> dict[str, int]:
    """Where each array of ``table`` starts in the descriptor: its address, then its shape."""
    out, at = {}, HEAD
    for name, _, ndim in table:
        out[name] = at
        at += 1 + ndim
    return out


def size(table) -> int:
    """The descriptor's length for ``table``."""
    return HEAD + sum(1 + ndim for _, _, ndim in table)


def pack(table, md, extra: int, arrays) -> np.ndarray:
    """The descriptor of a call: ``md``, ``extra``, then each array of ``arrays`` (in the
    order of ``table``) as its address and shape."""
    d = [*md, extra]
    for (name, dtype, ndim), a in zip(table, arrays, strict=True):
        if a.dtype != dtype or a.ndim != ndim or not a.flags.c_contiguous:
            raise TypeError(f"the core's argument {name} must be a C-contiguous {ndim}-D {dtype} array, "
                            f"not {a.ndim}-D {a.dtype}{'' if a.flags.c_contiguous else ' (not contiguous)'}")
        d.append(a.__array_interface__["data"][0])
        d.extend(a.shape)
    return np.array(d, dtype=np.int64)


def eigen_pack(lam, VT, VinvT, xstar) -> np.ndarray:
    """x* as the flows of within_step.py take it, (n, 1), or with the real parts of the
    decomposition when every imaginary part is 0, (n, 2 + 2n): x*, lam, V^-T, V^T by columns
    (the real path of eigen_advance_real).  One array, not four: a call passes every array
    as seven arguments, and these calls are the hot path.  Plain numpy (copies of the
    values), made by the core's caller, which holds it while the core borrows it."""
    n = xstar.size
    # (an imaginary part that is NaN is not 0 either)
    real = n > 0 and not any(np.any(a.imag != 0.0) for a in (lam, VT, VinvT))
    P = np.zeros((n, 2 + 2 * n if real else 1))
    P[:, 0] = xstar
    if real:
        P[:, 1] = lam.real
        P[:, 2:2 + n] = VinvT.real
        P[:, 2 + n:] = VT.real
    return P


def new_scratch(w: int, nlock: int) -> tuple:
    """The buffers of one chunk of rows (see integrator.run_row), made by the caller of an
    entry point, which borrows them, so they must outlive its call."""
    return (np.empty((RK_DENSE, w)), np.empty((RK_STAGES_EXT, w)), np.empty((3, w + 1)), np.empty((6, w)),
            np.empty(max(nlock, 1)), np.empty(3))


__all__ = ["EVALUATE", "HEAD", "RUN", "eigen_pack", "new_scratch", "offsets", "pack", "size"]
