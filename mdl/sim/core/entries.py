"""The core's entry points, one per kind of mode, as C functions: ``int64 f(int64 *d)``.

``d`` is the descriptor of the call (arguments.py, base/descriptors.py): the model's integers
and the arrays of the call by address and shape, made arrays again here.  A C signature, so that the machine code can
be kept as an object file and loaded without numba (objects.py, which calls ``build``
when its cache has no code for an entry point, and keeps what numba compiled).

An entry point compiles the rows' code into itself, and
so does every compiled function between it and them (numba optimizes and compiles the code
of a callee again in each caller), so a command compiles only the kinds its modes have: the
exact flow of an affine mode, DOP853 (integrator.run_row), the steps of a discrete mode
(discrete.py).  numba drops the code of a branch on a None argument before it types it, so
``_serial`` with None for the kinds it is not compiles none of their code.
"""

from __future__ import annotations

import numpy as np

from ...base import compiled
from ...base.compiled import c_array1 as a1, c_array2 as a2
from .arguments import EVALUATE, RUN
from .geometry import HELPERS
from .model_calls import borrowed, breaks, field, inline, level
from .discrete import run_discrete_row
from .integrator import run_row


@inline
def _serial(mode, Y0, out_x, out_res, stop, recording, scratch, dop, steps):
    # The rows of Y0, one after another, for an entry point below: a continuous mode on
    # the exact flow (dop None) or DOP853, or a discrete mode (steps not None).
    md, ints, reals, E, MT, eig = mode
    lam, VT, VinvT, P = eig
    rec, per_step = recording
    Fd, Ks, work, vec, bits, res = scratch
    eig_b = (borrowed(lam), borrowed(VT), borrowed(VinvT), borrowed(P))
    scratch_b = (borrowed(Fd), borrowed(Ks), borrowed(work), borrowed(vec), borrowed(bits), borrowed(res))
    mode_b = (md, borrowed(ints), borrowed(reals), borrowed(E), borrowed(MT), eig_b)
    Y0_b, out_x_b, out_res_b, stop_b = borrowed(Y0), borrowed(out_x), borrowed(out_res), borrowed(stop)
    rec_n = np.zeros(1, dtype=np.int64)
    recording_b = (borrowed(rec), borrowed(rec_n), per_step)
    for r in range(Y0.shape[0]):
        if steps is not None:
            run_discrete_row(mode_b, Y0_b, r, out_x_b, out_res_b, stop_b, recording_b, scratch_b)
        else:
            run_row(mode_b, Y0_b, r, out_x_b, out_res_b, stop_b, recording_b, scratch_b, dop)
    return rec_n[0]


# Each run entry point: run_row for every row of Y0 on this thread; batches.run_batch runs
# chunks of a large batch through one on several threads (a C function holds no GIL).
# ``recording`` is (rec, per_step): with a non-empty ``rec`` (one row), the states along
# the run are recorded (see run_row); each returns their count.  ``eig`` is (lam, V^T,
# V^-T, P) with P packed by arguments.eigen_pack, ``scratch`` from arguments.new_scratch.

# Where each argument starts in the descriptor (numba reads module globals as constants).
(_INTS, _REALS, _E, _MT, _LAM, _VT, _VINVT, _P, _Y0, _OUT_X, _OUT_RES, _STOP, _REC, _FD, _KS, _WORK, _VEC, _BITS,
 _RES) = (RUN.offsets[n] for n, _, ndim in RUN.fields if ndim)
_PER_STEP = RUN.offsets["per_step"]
_Y, _F, _L, _LOCKS = (EVALUATE.offsets[n] for n, _, ndim in EVALUATE.fields if ndim)
assert [n for n, _, ndim in RUN.fields + EVALUATE.fields if ndim] == (
    "ints reals E MT lam VT VinvT P Y0 out_x out_res stop rec Fd Ks work vec bits res Y F L bits").split(), \
    "the unpacking below is in this order"
assert [RUN.offsets[f"md{i}"] for i in range(8)] == list(range(8)) == [EVALUATE.offsets[f"md{i}"] for i in range(8)]


@inline
def _md(d):
    return (d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7])


@inline
def _run(d, dop, steps):
    f8, i8, c16 = np.float64, np.int64, np.complex128
    mode = (_md(d), a1(d, _INTS, i8), a1(d, _REALS, f8), a2(d, _E, f8), a2(d, _MT, f8),
            (a1(d, _LAM, c16), a2(d, _VT, c16), a2(d, _VINVT, c16), a2(d, _P, f8)))
    scratch = (a2(d, _FD, f8), a2(d, _KS, f8), a2(d, _WORK, f8), a2(d, _VEC, f8), a1(d, _BITS, f8),
               a1(d, _RES, f8))
    return _serial(mode, a2(d, _Y0, f8), a2(d, _OUT_X, f8), a2(d, _OUT_RES, f8), a1(d, _STOP, i8),
                   (a2(d, _REC, f8), d[_PER_STEP]), scratch, dop, steps)


def run_affine(d):
    """A linear or affine mode from every row of Y0: the exact flow."""
    return _run(d, None, None)


def run_dop853(d):
    """A nonlinear mode from every row of Y0: DOP853 with its dense output."""
    return _run(d, True, None)


def run_discrete(d):
    """A discrete mode from every row of Y0, step by step (discrete.py)."""
    return _run(d, None, True)


def evaluate(d):
    """At every row of Y (B, w): the field into F (B, w), [g, L_f g, holds] of the level
    function into L (B, 3), and the running cost's conditions into bits (B, >= nlock)."""
    md = _md(d)
    f8 = np.float64
    Y, F, L, bits = a2(d, _Y, f8), a2(d, _F, f8), a2(d, _L, f8), a2(d, _LOCKS, f8)
    res = np.empty(3)
    for r in range(Y.shape[0]):
        field(md, Y[r], F[r])
        m, dm, holds = level(md, Y[r], F[r], res)
        L[r, 0] = m
        L[r, 1] = dm
        L[r, 2] = 1.0 if holds else 0.0
        breaks(md, Y[r], bits[r])
    return 0


# Every C function of the core by name, with its signature: the entry points, and the
# helpers the tapes call (geometry.py).
C_FUNCTIONS = {f.__name__: (compiled.C_SIGNATURE, f)
               for f in (run_affine, run_dop853, run_discrete, evaluate)} | HELPERS


def build(name: str):
    """numba's C function ``name`` (C_FUNCTIONS), compiled now (uncached: objects.py keeps
    its machine code)."""
    signature, fn = C_FUNCTIONS[name]
    return compiled.compile_c(signature, fn, error_model="numpy")
