"""Learning's compiled code compiled in a second process, while this one compiles the core.

After an installation, the first ``mdl learn`` compiles two things one after the other, on
one core: the simulation core's entry point for its kinds of modes (sim/core/entries.py) and
learning's own compiled functions (learn/kernels.py: the merge's cells and hash table, the
layers' marks, Q-learning's rounds), 5-7 s more.  Neither needs the other to compile, and the
machine has a second core: ``start`` spawns ``python -m mdl.learn.warm``, which compiles
learning's functions and keeps their object files (calls.LEARNING), while this process
compiles its own kinds of the core (``run_mode.load_core``); ``wait`` then joins it, before
the first compiled call of learning, whose code is loaded from the object files.

Nothing depends on the child: if it fails or is killed, this process compiles what it
lacks itself (it only takes longer).  It is not started when learning's code is kept
already, when no folder can keep it (the child's work would be lost), or for a cluster
(whose workers load or compile their own).
"""

from __future__ import annotations

import atexit
import logging
import os
import subprocess
import sys
import time

from ..sim.core import objects
from .calls import LEARNING

log = logging.getLogger("mdl")

_child: subprocess.Popen | None = None
_inside = False  # this process is the child (warm.py): it starts none of its own


def needed() -> bool:
    """Whether learning's compiled code is missing from a folder that can keep it (the
    functions that are kept are loaded)."""
    return objects.where() is not None and bool(LEARNING.missing())


def start() -> bool:
    """Spawn the child that compiles learning's code, when it is not kept; True when one
    was started."""
    global _child
    if _inside or _child is not None or not needed():
        return False
    try:
        _child = subprocess.Popen([sys.executable, "-m", f"{__package__}.warm"], stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    except OSError:  # no process to spare: compiled here, as before
        return False
    atexit.register(_stop)
    return True


def wait() -> None:
    """Join the child (if one was started): its object files are there to load after this.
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
    # An object file is written whole or not at all (renamed into place), so stopping it
    # leaves none damaged.
    if _child is not None and _child.poll() is None:
        _child.kill()
        _child.wait()
