"""The core's entry points, one per kind of mode, called from Python (batches.py).

Each is compiled on its first call: an entry point compiles the rows' code into itself, and
so does every compiled function between it and them (numba optimizes and compiles the code
of a callee again in each caller), so a command compiles only the kinds its modes have: the
exact flow of an affine mode, DOP853 (integrator.run_row), the steps of a discrete mode
(discrete.py).  numba drops the code of a branch on a None argument before it types it, so
``_serial`` with None for the kinds it is not compiles none of their code.
"""

from __future__ import annotations

import numpy as np

from .model_calls import borrowed, breaks, entry, field, inline, level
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


# All three take the same arguments: run_row for every row of Y0 on this thread;
# batches.run_batch runs chunks of a large batch through one on several threads (it
# releases the GIL).  ``recording`` is (rec, per_step): with a non-empty ``rec`` (one row),
# the states along the run are recorded (see run_row); each returns their count.  ``eig``
# is (lam, V^T, V^-T, P) with P packed by within_step.eigen_pack, ``scratch`` from
# new_scratch: arrays the caller holds until this call returns, so that no row needs their
# reference counts (model_calls.borrowed).


@entry
def run_affine(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop, recording, scratch):
    """A linear or affine mode from every row of Y0: the exact flow."""
    return _serial((md, ints, reals, E, MT, eig), Y0, out_x, out_res, stop, recording, scratch, None, None)


@entry
def run_dop853(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop, recording, scratch):
    """A nonlinear mode from every row of Y0: DOP853 with its dense output."""
    return _serial((md, ints, reals, E, MT, eig), Y0, out_x, out_res, stop, recording, scratch, True, None)


@entry
def run_discrete(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop, recording, scratch):
    """A discrete mode from every row of Y0, step by step (discrete.py)."""
    return _serial((md, ints, reals, E, MT, eig), Y0, out_x, out_res, stop, recording, scratch, None, True)


@entry
def evaluate(md, Y, F, L, bits):
    """At every row of Y (B, w): the field into F (B, w), [g, L_f g, holds] of the level
    function into L (B, 3), and the running cost's conditions into bits (B, >= nlock)."""
    res = np.empty(3)
    for r in range(Y.shape[0]):
        field(md, Y[r], F[r])
        m, dm, holds = level(md, Y[r], F[r], res)
        L[r, 0] = m
        L[r, 1] = dm
        L[r, 2] = 1.0 if holds else 0.0
        breaks(md, Y[r], bits[r])
