"""Level functions of conditions on a tape: positive where a condition holds (see tape.py)."""

from __future__ import annotations

from ...model.ir import Apply, Const, Ir
from .tape_base import Pair


class Margins:
    """The level function of an Emitter's conditions."""

    # -- level functions --------------------------------------------------------------------------
    def margin(self, ir: Ir) -> Pair:
        """(value, derivative) of the level function of a condition: positive where it
        holds, negative where it fails; the same rules as closures.compile_margin."""
        t = self.t
        if isinstance(ir, Const):
            return t.const(1.0 if bool(ir.value) else -1.0), self.zero
        assert isinstance(ir, Apply)
        if ir.op == "cmp" and ir.args[0].type.kind == "num":
            a, b = self._bcast(self.emit(ir.args[0]), self.emit(ir.args[1]))
            op = ir.data
            if op in ("<", "<="):
                return t.op("fsub", b[0][0], a[0][0]), self._d("fsub", b[0][1], a[0][1])
            if op in (">", ">="):
                return t.op("fsub", a[0][0], b[0][0]), self._d("fsub", a[0][1], b[0][1])
            # == and !=: the distance |a - b|, negative for == (it holds only on the surface).
            diffs = [(t.op("fsub", x[0], y[0]), self._d("fsub", x[1], y[1])) for x, y in zip(a, b)]
            nv, d = self._norm(diffs)
            return (t.op("fneg", nv), self._d("fneg", d)) if op == "==" else (nv, d)
        if ir.op == "cmp":  # two conditions compared: each margin's distance to flipping
            (m1, d1), (m2, d2) = self.margin(ir.args[0]), self.margin(ir.args[1])
            a1, a2 = self._unary("abs", (m1, d1)), self._unary("abs", (m2, d2))
            smaller = t.op("fcmp", "<", a2[0], a1[0])
            dist = t.op("select", smaller, a2[0], a1[0])
            ddist = self._d("select", smaller, a2[1], a1[1])
            same = t.op("beq", t.op("fcmp", ">", m1, self.zero), t.op("fcmp", ">", m2, self.zero))
            if ir.data == "!=":
                same = t.op("not", same)
            return (t.op("select", same, dist, t.op("fneg", dist)),
                    self._d("select", same, ddist, t.op("fneg", ddist)) if self.derivs else self.zero)
        if ir.op in ("and", "or"):
            # min (and) or max (or) of the two margins, in the form of the min and max
            # functions: the second where it is strictly better, so a NaN margin of one
            # side leaves the other (the condition is false there: its truth decides).
            (m1, d1), (m2, d2) = self.margin(ir.args[0]), self.margin(ir.args[1])
            pick = t.op("fcmp", "<" if ir.op == "and" else ">", m2, m1)
            return t.op("select", pick, m2, m1), self._d("select", pick, d2, d1)
        if ir.op == "not":
            m, d = self.margin(ir.args[0])
            return t.op("fneg", m), self._d("fneg", d)
        if ir.op == "cond":
            test = self.emit(ir.args[0])[0][0]
            (m1, d1), (m2, d2) = self.margin(ir.args[1]), self.margin(ir.args[2])
            return t.op("select", test, m1, m2), self._d("select", test, d1, d2)
        if ir.op == "inside":
            v, d = self._sdist(ir)
            return t.op("fneg", v), self._d("fneg", d)
        # A grid lookup or another step function: only its sign is known.
        v = self.emit(ir)[0][0]
        return t.op("select", v, t.lit(1.0), t.lit(-1.0)), self.zero
