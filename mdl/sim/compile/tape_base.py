"""Tapes: straight-line scalar code whose numbers are data (the instruction set).

A tape is the *structure* of one compiled function (the field of a law, the level function
of an interrupt, the conditions of a running cost): a tuple of instructions over numbered
registers, every vector and matrix expanded into scalars (shapes are static), every value
carrying its derivative along a tangent (forward mode, which gives L_f g exactly).  The
numbers of the model (constants, thresholds, family indices after folding, grid cells,
polygon vertices) are not in the tape: each is a slot of the function's constant vector,
read at run time.  Two modes whose expressions differ only in their numbers, such as the
members of a family ``xi1[j in 1..5]``, have one tape; editing a number changes the data,
never the code, so nothing is compiled again (mdl/sim/native.py compiles each distinct
tape once per process).

Instructions (``r`` a register, ``k`` a slot of the constant vector ``c``)::

    ("y", i) ("dy", i) ("c", k)        load y[i], dy[i], c[k]           -> number
    ("lit", v)                          a number of the code itself (0.0, 1.0, 0.5, ...)
    ("true",) ("false",)                                                 -> condition
    ("fadd", r, r) ("fsub", r, r) ("fmul", r, r) ("fdiv", r, r) ("fneg", r)
    ("fn", name, r[, r])                sin cos tan exp log sqrt tanh fabs floor ceil
                                        atan2 pow                        -> number
    ("fcmp", op, r, r)                  < <= > >= == != (NaN: only != holds)
    ("and", r, r) ("or", r, r) ("not", r) ("beq", r, r) ("bne", r, r)    on conditions
    ("select", r, r, r)                 cond ? a : b
    ("b2f", r) ("f2b", r)               condition <-> 1.0 / 0.0 (f2b: v != 0)
    ("sdist", rx, ry, k)                signed distance to the polygons of table k
    ("sdist_rate", rx, ry, rdx, rdy, k) its derivative along (dx, dy)
    ("grid", rx, ry, k)                 the cell of grid table k is a wall -> condition
    ("out", i, r)                       out[i] = r
    ("outdy", i, r)                     dy[i] = r (the field of a field-and-level function)

The arithmetic of each operation (the order of sums, the derivative formulas) is fixed
here once; tests/test_tape.py checks it against the numpy closures of mdl/sim/compile/closures.py
op by op.  Nothing of an MDL file's text reaches a tape: only numbers, as data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class Unsupported(Exception):
    """An operation of the expression language that has no tape form."""


@dataclass(frozen=True, kw_only=True)
class Code:
    """One compiled function: its tape (the structure) and its constants (the data)."""

    tape: tuple[tuple, ...]
    consts: np.ndarray  # float64, the vector c the tape reads


class Tape:
    """A tape under construction; registers are instruction positions."""

    def __init__(self) -> None:
        self.code: list[tuple] = []
        self.consts: list[float] = []
        self._lits: dict[tuple, int] = {}

    def op(self, *ins) -> int:
        self.code.append(ins)
        return len(self.code) - 1

    def lit(self, v: float) -> int:
        key = ("lit", float(v), bool(np.signbit(v)))
        if key not in self._lits:
            self._lits[key] = self.op("lit", float(v))
        return self._lits[key]

    def const(self, v: float) -> int:
        """A number of the model: a slot of c."""
        self.consts.append(float(v))
        return self.op("c", len(self.consts) - 1)

    def table(self, values: np.ndarray) -> int:
        """A table of numbers (polygon edges, grid cells) in c; returns its first slot."""
        base = len(self.consts)
        self.consts.extend(float(v) for v in np.asarray(values, dtype=float).ravel())
        return base

    def finish(self) -> Code:
        return Code(tape=tuple(self.code), consts=np.asarray(self.consts, dtype=float))


# A value of the emitter is one (value, derivative) register pair per scalar component,
# row-major; the derivative of a condition is the literal 0.
Pair = tuple[int, int]
