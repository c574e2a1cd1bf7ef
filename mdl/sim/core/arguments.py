"""The arguments of the core's entry points, made in Python and without numba.

The core's entry points take their arguments as one vector of 64-bit integers, the
descriptor (base/descriptors.py): a C signature, ``int64 f(int64 *d)``, which machine code
loaded without numba (objects.py) can be called with through ctypes.  ``RUN`` and
``EVALUATE`` are their layouts: the model's eight integers (``md``, model_calls.py), for a
run the integer ``per_step``, then the arrays.  entries.py reads them back at the layouts'
offsets.  The arrays of a run are made here too: the packed eigen-decomposition and the
scratch of the rows, which the caller holds while the core borrows them.
"""

from __future__ import annotations

import numpy as np

from ...base.descriptors import C128, F64, I64, Layout
from .constants import RK_DENSE, RK_STAGES_EXT

_MD = tuple((f"md{i}", I64, 0) for i in range(8))
RUN = Layout(_MD + (("per_step", I64, 0), ("ints", I64, 1), ("reals", F64, 1), ("E", F64, 2), ("MT", F64, 2),
                    ("lam", C128, 1), ("VT", C128, 2), ("VinvT", C128, 2), ("P", F64, 2),
                    ("Y0", F64, 2), ("out_x", F64, 2), ("out_res", F64, 2), ("stop", I64, 1), ("rec", F64, 2),
                    ("Fd", F64, 2), ("Ks", F64, 2), ("work", F64, 2), ("vec", F64, 2), ("bits", F64, 1),
                    ("res", F64, 1)))
EVALUATE = Layout(_MD + (("Y", F64, 2), ("F", F64, 2), ("L", F64, 2), ("bits", F64, 2)))


def eigen_pack(lam, VT, VinvT, xstar) -> np.ndarray:
    """x* as the flows of within_step.py take it, (n, 1), or with the real parts of the
    decomposition when every imaginary part is 0, (n, 2 + 2n): x*, lam, V^-T, V^T by columns
    (the real path of eigen_advance_real).  One array, not four: each array is an address
    and its shape in a call's descriptor, and these calls are the hot path.  Plain numpy (copies of the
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


__all__ = ["EVALUATE", "RUN", "eigen_pack", "new_scratch"]
