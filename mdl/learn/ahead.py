"""Learning's compiled code compiled in a second process, while this one compiles the core.

After an installation, the first ``mdl learn`` compiles two things one after the other, on
one core: the simulation core's entry point for its kinds of modes (sim/core/entries.py) and
learning's own compiled functions (the merge's cells and hash table, the layers' marks,
Q-learning's rounds), 5-7 s more.  Neither needs the other to compile, and the machine has a
second core: ``start`` spawns ``python -m mdl.learn.warm METHOD``, which learns a tiny
discrete problem by that method (its discrete core costs it 3 s) and so compiles and caches
learning's functions with the signatures every problem calls them with, while this process
compiles its own kinds of the core (``run_mode.load_core``); ``wait`` then joins it, before
the first compiled call of learning, whose code is loaded from the cache.

Nothing depends on the child: if it fails, is killed, or compiled another signature, this
process compiles what it lacks itself, as it always did (it only takes longer).  It is not
started when learning's code is cached already, when no cache folder is kept (the child's
work would be lost), or for a cluster (whose workers compile their own).
"""

from __future__ import annotations

import atexit
import logging
import os
import subprocess
import sys
import time

from ..base import compiled

log = logging.getLogger("mdl")

_child: subprocess.Popen | None = None
_inside = False  # this process is the child (warm.py): it starts none of its own


# The compiled functions every learning by each method calls (in the order it first does).
USED = {"dp": ("cells._cells", "cells._insert", "cells._look", "cells._add", "explorer._reached_marks",
               "explorer._collect")}
USED["q"] = USED["dp"] + ("qloop.run_round", "qloop.compare_q")


def _used(method: str) -> list:
    from . import cells, explorer, qloop

    modules = {"cells": cells, "explorer": explorer, "qloop": qloop}
    cells.STAMP.drop_stale()  # what their first calls would drop, dropped first
    qloop.STAMP.drop_stale()
    return [getattr(modules[m], f) for m, f in (name.split(".") for name in USED[method])]


def needed(method: str) -> bool:
    """Whether learning's compiled code for ``method`` is missing from a cache that is kept."""
    found = [compiled.is_cached(d) for d in _used(method)]
    return any(f is False for f in found)  # None: no cache (or unreadable): nothing to gain


def start(method: str) -> bool:
    """Spawn the child that compiles learning's code for ``method`` ("q" or "dp"), when it is
    not cached; True when one was started."""
    global _child
    if _inside or _child is not None or not needed(method):
        return False
    try:
        _child = subprocess.Popen([sys.executable, "-m", f"{__package__}.warm", method], stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    except OSError:  # no process to spare: compiled here, as before
        return False
    atexit.register(_stop)
    return True


def wait() -> None:
    """Join the child (if one was started): its cached code is there to load after this.
    Said on the ``mdl`` logger when there is still something to wait for."""
    global _child
    if _child is None:
        return
    try:
        if _child.poll() is None:
            t0 = time.perf_counter()
            log.warning("compiling mdl's learning code (once per installation, a few seconds)")
            _child.wait()
            log.warning("compiled mdl's learning code in %.0f s more", time.perf_counter() - t0)
    finally:
        _child = None


def _stop() -> None:
    # This process ends first (an error, Ctrl-C): the child's work is of no use to it.
    # numba writes a cache entry whole or not at all, so stopping it leaves none damaged.
    if _child is not None and _child.poll() is None:
        _child.kill()
        _child.wait()
