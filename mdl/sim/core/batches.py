"""The compiled simulation core as the rest of mdl calls it: compiled once, announced.

The integrator (mdl/sim/core/integrator.py, its entry points in entries.py, one per kind
of mode) is numba code that serves every model; numba compiles an entry point on its first
call after an installation (or an upgrade of numba or Python) and caches the machine code on
disk (next to its files, or under ``NUMBA_CACHE_DIR``, which mdl sets to
``$MDL_CACHE_DIR/numba`` when only ``MDL_CACHE_DIR`` is given).  That compile takes seconds
once, so it is announced on the ``mdl`` logger, which the command line prints
on stderr whether or not it is a terminal.  A damaged cache entry is dropped first
(base/compiled.py), so it costs a compile, not a failure.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ...base import compiled
from ...base.compiled import cache_folder, is_cached, repair_all
from .constants import I_AFFINE, I_DISCRETE, I_NLOCK, I_W, SERIAL_ROWS
from .integrator import new_scratch
from .threads import run_chunks
from .within_step import eigen_pack
from . import entries  # mdl/__init__.py chose the cache folder (MDL_CACHE_DIR)

log = logging.getLogger("mdl")
_checked: set[str] = set()


# The core's stamp: numba keeps a function's machine code valid while the file of that
# function is unchanged, and an entry point compiles in everything it calls from the other
# files (an edit of breaks.py alone would leave the cached integrator as it was).  So every
# file of this folder is stamped, and the mdl modules they import (base/compiled.py).
STAMP = compiled.Stamp("mdl-core.sha256", [__package__], imports=[compiled])
drop_stale = STAMP.drop_stale


# What each entry point of the integrator serves, as its compile is announced.
KINDS = {"run_affine": "affine modes", "run_dop853": "nonlinear modes", "run_discrete": "discrete modes",
         "evaluate": "fields and levels"}


def entry_point(ints) -> str:
    """The integrator's entry point for a mode (its kind in ``ints``, run_mode.parameters)."""
    if ints[I_DISCRETE]:
        return "run_discrete"
    return "run_affine" if ints[I_AFFINE] else "run_dop853"


def _ensure(name: str) -> None:
    """Announce, before it happens, a compile of the core that the cache cannot spare."""
    if name in _checked:
        return
    _checked.add(name)
    disp = getattr(entries, name)
    if disp.signatures:
        return
    drop_stale()
    repair_all()  # damaged cache entries (of the core and what it calls) are dropped: compiled anew
    if is_cached(disp) is not False:
        return
    where = cache_folder(disp)
    log.warning("compiling mdl's simulation core for %s (once per installation, 5-20 s%s)", KINDS[name],
                f"; cached in {where}" if where else "")
    _pending[name] = time.perf_counter()


_pending: dict[str, float] = {}


def _done(name: str) -> None:
    t0 = _pending.pop(name, None)
    if t0 is not None:
        log.warning("compiled the simulation core for %s in %.0f s", KINDS[name], time.perf_counter() - t0)


def _core(md, ints, reals, E, MT, eig) -> tuple:
    """The mode's part of run_serial's arguments: the eigen-decomposition packed
    (within_step.eigen_pack), held by the caller while the core borrows it."""
    lam, VT, VinvT, xstar = eig
    return md, ints, reals, E, MT, (lam, VT, VinvT, eigen_pack(lam, VT, VinvT, xstar))


def _scratch(ints) -> tuple:
    return new_scratch(int(ints[I_W]), int(ints[I_NLOCK]))


def run_batch(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop) -> None:
    """The mode's entry point of the integrator over the rows of Y0, in chunks on the
    threads of this process (threads.py); a small batch on this thread alone. The same bits
    however it is cut: rows are independent."""
    if Y0.shape[0] < SERIAL_ROWS:
        run_recorded(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop, np.empty((0, Y0.shape[1])), 0)
        return
    name = entry_point(ints)
    _ensure(name)
    run = getattr(entries, name)
    rec = np.empty((0, Y0.shape[1]))
    mode = _core(md, ints, reals, E, MT, eig)
    # Row slices of C-contiguous arrays are C-contiguous: the one compiled signature.
    run_chunks(lambda a, b: run(*mode, Y0[a:b], out_x[a:b], out_res[a:b], stop, (rec, 0), _scratch(ints)),
               Y0.shape[0])
    _done(name)


def run_recorded(md, ints, reals, E, MT, eig, Y0, out_x, out_res, stop, rec, per_step) -> int:
    """The mode's entry point of the integrator on this thread (recording when given room
    for the states), compiled on first use."""
    name = entry_point(ints)
    _ensure(name)
    count = getattr(entries, name)(*_core(md, ints, reals, E, MT, eig), Y0, out_x, out_res, stop, (rec, per_step),
                                      _scratch(ints))
    _done(name)
    return int(count)


def evaluate(*args) -> None:
    """entries.evaluate, compiled on first use."""
    _ensure("evaluate")
    entries.evaluate(*args)
    _done("evaluate")


__all__ = ["evaluate", "run_batch", "run_recorded"]
