"""The level function of a condition (its margin), as an expression of the model.

The simulator finds an interrupt's event on the zero set of a level function g, positive
where the interrupt holds and negative where it fails, and reads the transversality
|L_f g| off its rate along the flow.  The rules are written here once, as a rewrite of the
condition into a numeric expression of the model's own operations; every form of the
simulation compiles it as any expression: the numpy closures (mdl/sim/compile/closures.py,
whose complex step gives the rate) and the tapes (mdl/sim/compile/tape.py, forward mode).

* a constant: 1 where it holds, -1 where it does not;
* ``a < b``, ``a <= b``: b - a; ``a > b``, ``a >= b``: a - b;
* ``a == b`` of numbers: -|a - b| (it holds only on the surface), ``a != b``: |a - b|;
* two conditions compared (``==``, ``!=``): the distance of the nearer one to flipping,
  min(|g1|, |g2|), positive where the comparison holds;
* ``and``, ``or``: min and max of the two margins (the second where strictly better: a NaN
  margin of one side leaves the other, and the condition's truth decides);
* ``not``: -g; ``if t then c1 else c2``: if t then g1 else g2;
* ``inside(p, obstacle)``: minus the signed distance of p to the obstacle;
* anything else (a grid lookup): only its sign is known, 1 or -1.
"""

from __future__ import annotations

import numpy as np

from .ir import BOOL, NUM, Apply, Const, Ir


def _num(v: float) -> Const:
    return Const(np.asarray(v), NUM)


def margin(ir: Ir) -> Ir:
    """The level function of condition ``ir``: a numeric scalar expression (see above)."""
    if isinstance(ir, Const):
        return _num(1.0 if bool(ir.value) else -1.0)
    assert isinstance(ir, Apply), ir
    if ir.op == "cmp" and ir.args[0].type.kind == "num":
        a, b = ir.args
        if ir.data in ("<", "<="):
            return Apply("sub", (b, a), NUM)
        if ir.data in (">", ">="):
            return Apply("sub", (a, b), NUM)
        wide = a.type if len(a.type.shape) >= len(b.type.shape) else b.type
        dist = Apply("call", (Apply("sub", (a, b), wide),), NUM, "norm")
        return Apply("neg", (dist,), NUM) if ir.data == "==" else dist
    if ir.op == "cmp":
        m1, m2 = margin(ir.args[0]), margin(ir.args[1])
        dist = Apply("call", (Apply("call", (m1,), NUM, "abs"), Apply("call", (m2,), NUM, "abs")), NUM, "min")
        sides = Apply("cmp", (Apply("cmp", (m1, _num(0.0)), BOOL, ">"), Apply("cmp", (m2, _num(0.0)), BOOL, ">")),
                      BOOL, ir.data)
        return Apply("cond", (sides, dist, Apply("neg", (dist,), NUM)), NUM)
    if ir.op in ("and", "or"):
        return Apply("call", (margin(ir.args[0]), margin(ir.args[1])), NUM, "min" if ir.op == "and" else "max")
    if ir.op == "not":
        return Apply("neg", (margin(ir.args[0]),), NUM)
    if ir.op == "cond":
        return Apply("cond", (ir.args[0], margin(ir.args[1]), margin(ir.args[2])), NUM)
    if ir.op == "inside":
        return Apply("neg", (Apply("signed_distance", ir.args, NUM, ir.data),), NUM)
    return Apply("cond", (ir, _num(1.0), _num(-1.0)), NUM)


__all__ = ["margin"]
