"""Learning's compiled functions as Python calls them: C functions kept as object files.

Each of learning's compiled functions (kernels.py) is a C function whose arguments are one
descriptor (base/descriptors.py), laid out by ``LAYOUTS``; ``call(name, *values)`` packs
the values and calls it, loaded from its object file or, once per installation, compiled
by numba (sim/core/objects.py).  So a ``mdl learn`` whose code is kept never imports numba.
The group's sources are kernels.py and the modules it takes numbers from (its digest:
an edit of any of them compiles the group again).
"""

from __future__ import annotations

from ..base.descriptors import BOOL, F64, I32, I64, Layout
from ..sim.core import objects
from ..sim.core.objects import Group

LAYOUTS = {
    "cells_of": Layout((("X", F64, 2), ("tol", F64, 0), ("out", I64, 2))),
    "owners_of": Layout((("keys", I64, 2), ("parts", I64, 0), ("out", I64, 1))),
    "insert": Layout((("keys", I64, 2), ("slots", I32, 1), ("known", I64, 2), ("size", I64, 0), ("ids", I64, 1),
                      ("fresh", I64, 1))),
    "look": Layout((("X", F64, 2), ("ok", BOOL, 1), ("tol", F64, 0), ("slots", I32, 1), ("known", I64, 2),
                    ("keys", I64, 2), ("at", I64, 1), ("ids", I32, 1), ("absent", I64, 0), ("first", I64, 0),
                    ("end", I64, 0))),
    "add": Layout((("X", F64, 2), ("keys", I64, 2), ("at", I64, 1), ("slots", I32, 1), ("known", I64, 2),
                   ("size", I64, 0), ("xs", F64, 2), ("ids", I32, 1))),
    "rehash": Layout((("known", I64, 2), ("size", I64, 0), ("slots", I32, 1))),
    "reached_marks": Layout((("next", I32, 2), ("frontier", I64, 1), ("seen", BOOL, 1))),
    "q_round": Layout((("pick", I64, 1), ("acts", I64, 1), ("xid", I32, 1), ("depth", I32, 1), ("W", F64, 2),
                       ("lookup", I32, 2), ("Q", F64, 2), ("P", F64, 3), ("count", I64, 0), ("next", I32, 2),
                       ("row", I32, 1), ("cost", F64, 2), ("tau", F64, 2), ("terminal", F64, 1), ("goal", BOOL, 1),
                       ("N", I64, 0), ("gamma", F64, 0), ("by_time", BOOL, 0), ("schedule", I64, 0),
                       ("alpha0", F64, 0), ("exactly", BOOL, 0), ("init", F64, 0), ("fresh", I64, 1),
                       ("out", I64, 1))),
    "q_compare": Layout((("Q", F64, 2), ("P", F64, 3), ("pool", I64, 1), ("rows", F64, 2), ("again", BOOL, 0),
                         ("out", F64, 1))),
}

_WHAT = "the merge, the layers and Q-learning"
LEARNING = Group("mdl's learning code",
                 ("learn/kernels.py", "learn/qkernels.py", "learn/calls.py", "learn/cells.py", "learn/qloop.py",
                  "learn/table.py", "model/ir.py") + objects.COMPILING,
                 "mdl.learn.kernels", {name: _WHAT for name in LAYOUTS}, together=True)


def call(name: str, *values) -> int:
    """The C function ``name`` of learning with ``values`` (in the order of its layout)."""
    return LEARNING.entry(name)(LAYOUTS[name].pack(*values))


__all__ = ["LAYOUTS", "LEARNING", "call"]
