"""The compiled simulation core as the rest of mdl calls it: compiled once, announced.

The integrator (mdl/sim/core/integrator.py, its entry points in entries.py, one per kind
of mode) is numba code that serves every model.  numba compiles an entry point the first
time it is needed after an installation (or an upgrade of numba, llvmlite or Python), and
mdl keeps its machine code as an object file (objects.py), which later commands load
without importing numba.  That compile takes seconds once, so it is announced on the
``mdl`` logger, which the command line prints on stderr whether or not it is a terminal.
A damaged or stale object file costs a compile, not a failure.
"""

from __future__ import annotations

import numpy as np

from .arguments import EVALUATE, RUN, eigen_pack, new_scratch
from .constants import I_AFFINE, I_DISCRETE, I_NLOCK, I_W, SERIAL_ROWS
from .threads import run_chunks
from . import objects

# The core's C functions, and what each serves (said as one is compiled).
CORE = objects.Group("mdl's simulation core", ("sim/core",) + objects.COMPILING,
                     "mdl.sim.core.entries",
                     {"run_affine": "affine modes", "run_dop853": "nonlinear modes", "run_discrete": "discrete modes",
                      "evaluate": "fields and levels", "sdist": "obstacles", "sdist_rate": "obstacles",
                      "grid": "grids"})
KINDS = CORE.kinds
entry, loaded = CORE.entry, CORE.loaded


def entry_point(ints) -> str:
    """The integrator's entry point for a mode (its kind in ``ints``, run_mode.parameters)."""
    if ints[I_DISCRETE]:
        return "run_discrete"
    return "run_affine" if ints[I_AFFINE] else "run_dop853"


def _packed(eig) -> tuple:
    """(lam, V^T, V^-T, P): the mode's eigen-decomposition with P packed by
    arguments.eigen_pack, made once a batch and held by the caller while the core borrows it."""
    lam, VT, VinvT, xstar = eig
    return lam, VT, VinvT, eigen_pack(lam, VT, VinvT, xstar)


def _descriptor(md, ints, reals, E, MT, packed, Y0, out_x, out_res, stop, rec, per_step) -> tuple:
    """The descriptor of a run entry point's call (arguments.py), and the scratch of the
    rows made for it (arguments.new_scratch), which the caller holds until the call returns."""
    scratch = new_scratch(int(ints[I_W]), int(ints[I_NLOCK]))
    d = RUN.pack(*md, per_step, ints, reals, E, MT, *packed, Y0, out_x, out_res, stop, rec, *scratch)
    return d, scratch


def run_batch(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop) -> None:
    """The mode's entry point of the integrator over the rows of Y0, in chunks on the
    threads of this process (threads.py); a small batch on this thread alone. The same bits
    however it is cut: rows are independent."""
    rec = np.empty((0, Y0.shape[1]))
    if Y0.shape[0] < SERIAL_ROWS:
        run_recorded(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop, rec, 0)
        return
    run = entry(entry_point(ints))
    packed = _packed(eig)  # (held until the last chunk has returned)

    def chunk(a, b):
        # Row slices of C-contiguous arrays are C-contiguous, as the descriptor needs.
        d, scratch = _descriptor(md, ints, reals, E, MT, packed, Y0[a:b], out_x[a:b], out_res[a:b], stop, rec, 0)
        run(d)
        del scratch  # (held until here)

    run_chunks(chunk, Y0.shape[0])


def run_recorded(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop, rec, per_step) -> int:
    """The mode's entry point of the integrator on this thread (recording when given room
    for the states), compiled on first use."""
    run = entry(entry_point(ints))
    packed = _packed(eig)
    d, scratch = _descriptor(md, ints, reals, E, MT, packed, Y0, out_x, out_res, stop, rec, per_step)
    count = run(d)
    del packed, scratch
    return int(count)


def evaluate(md, Y, F, L, bits) -> None:
    """entries.evaluate, compiled on first use: at every row of Y, the field into F, the
    level function into L and the running cost's conditions into bits."""
    run = entry("evaluate")
    run(EVALUATE.pack(*md, Y, F, L, bits))


__all__ = ["KINDS", "entry", "entry_point", "evaluate", "loaded", "run_batch", "run_recorded"]
