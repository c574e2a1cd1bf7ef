"""Functions, obstacles and grids of the expression language on a tape (see tape.py)."""

from __future__ import annotations

import math

import numpy as np

from ...model.ops import NORM_TINY
from .tape_base import Pair, Unsupported


class Functions:
    """The calls of an Emitter: elementwise functions, reductions, obstacles, grids."""

    # -- functions --------------------------------------------------------------------------------
    def _unary(self, f: str, x: Pair) -> Pair:
        t = self.t
        v, d = x
        if f in ("floor", "ceil"):
            return t.op("fn", f, v), self.zero
        if f == "sign":
            # 1, -1 or 0, and NaN for NaN (as numpy).
            pos, neg = t.op("fcmp", ">", v, self.zero), t.op("fcmp", "<", v, self.zero)
            inner = t.op("select", neg, t.lit(-1.0), t.lit(0.0))
            known = t.op("select", pos, t.lit(1.0), inner)
            return t.op("select", t.op("fcmp", "!=", v, v), v, known), self.zero
        if f == "abs":
            val = t.op("fn", "fabs", v)
            if not self.derivs:
                return val, self.zero
            return val, t.op("select", t.op("fcmp", ">=", v, self.zero), d, t.op("fneg", d))
        val = t.op("fn", f, v)
        if not self.derivs:
            return val, self.zero
        if f == "sin":
            der = t.op("fmul", t.op("fn", "cos", v), d)
        elif f == "cos":
            der = t.op("fmul", t.op("fneg", t.op("fn", "sin", v)), d)
        elif f == "tan":
            c = t.op("fn", "cos", v)
            der = t.op("fdiv", d, t.op("fmul", c, c))
        elif f == "exp":
            der = t.op("fmul", val, d)
        elif f == "log":
            der = t.op("fdiv", d, v)
        elif f == "sqrt":
            der = t.op("fdiv", t.op("fmul", t.lit(0.5), d), val)
        elif f == "tanh":
            der = t.op("fmul", t.op("fsub", t.lit(1.0), t.op("fmul", val, val)), d)
        else:
            raise Unsupported(f)
        return val, der

    UNARY = ("sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "abs", "sign", "floor", "ceil")

    def _call(self, ir):
        t = self.t
        f = ir.data
        args = self._args(ir)
        if f in self.UNARY:
            return [self._unary(f, x) for x in args[0]]
        if f == "atan2":
            ys, xs = self._bcast(*args)
            out = []
            for a, b in zip(ys, xs):
                val = t.op("fn", "atan2", a[0], b[0])
                if not self.derivs:
                    out.append((val, self.zero))
                    continue
                r = t.op("fadd", t.op("fmul", b[0], b[0]), t.op("fmul", a[0], a[0]))
                num = t.op("fsub", t.op("fmul", b[0], a[1]), t.op("fmul", a[0], b[1]))
                out.append((val, t.op("fdiv", num, r)))
            return out
        if f in ("min", "max"):
            cmp = "<" if f == "min" else ">"
            items = [[x] for x in args[0]] if len(args) == 1 else args
            acc = items[0]
            for nxt in items[1:]:
                acc, nxt = self._bcast(acc, nxt)
                new = []
                for a, b in zip(acc, nxt):
                    better = t.op("fcmp", cmp, b[0], a[0])
                    new.append((t.op("select", better, b[0], a[0]), self._d("select", better, b[1], a[1])))
                acc = new
            return acc
        if f == "norm":
            return [self._norm(args[0])]
        if f == "dot":
            return [self._dotsum(list(zip(args[0], args[1])))]
        if f == "sum":
            return [(self._sum([x[0] for x in args[0]]), self._dsum([x[1] for x in args[0]]))]
        if f == "clamp":
            x, lo, hi = args
            n = max(len(x), len(lo), len(hi))
            x, lo, hi = (v * n if len(v) == 1 else v for v in (x, lo, hi))
            out = []
            for a, lo_, hi_ in zip(x, lo, hi):
                # max(min(x, hi), lo): with lo > hi that is lo, as in mdl/model/ops.py.
                above = t.op("fcmp", "<", hi_[0], a[0])
                m = (t.op("select", above, hi_[0], a[0]), self._d("select", above, hi_[1], a[1]))
                below = t.op("fcmp", ">", lo_[0], m[0])
                out.append((t.op("select", below, lo_[0], m[0]), self._d("select", below, lo_[1], m[1])))
            return out
        raise Unsupported(f)

    def _norm(self, xs: list[Pair]) -> Pair:
        """sqrt of the sum of squares; the derivative x.dx / norm (0 at the origin)."""
        t = self.t
        sq = self._sum([t.op("fmul", x[0], x[0]) for x in xs])
        nv = t.op("fn", "sqrt", sq)
        if len(xs) > 1:
            # Overflow and underflow of the squares: the norm of the vector scaled by its
            # largest component instead (ops.NORM_TINY; the same rule).
            m = t.op("fn", "fabs", xs[0][0])
            for x in xs[1:]:
                a = t.op("fn", "fabs", x[0])
                m = t.op("select", t.op("fcmp", ">", a, m), a, m)
            scaled = [t.op("fdiv", x[0], m) for x in xs]
            alt = t.op("fmul", m, t.op("fn", "sqrt", self._sum([t.op("fmul", q, q) for q in scaled])))
            lost = t.op("or", t.op("fcmp", "!=", t.op("fsub", sq, sq), self.zero),  # inf or nan
                        t.op("fcmp", "<", sq, t.lit(NORM_TINY)))
            usable = t.op("and", t.op("fcmp", ">", m, self.zero), t.op("fcmp", "<", m, t.lit(math.inf)))
            nv = t.op("select", t.op("and", lost, usable), alt, nv)
        if not self.derivs:
            return nv, self.zero
        dot = self._sum([t.op("fmul", x[0], x[1]) for x in xs])
        return nv, t.op("select", t.op("fcmp", ">", nv, self.zero), t.op("fdiv", dot, nv), self.zero)

    # -- obstacles and grids ----------------------------------------------------------------------
    def _polygons(self, polygons) -> int:
        rows = []
        for k, poly in enumerate(polygons):
            a = np.asarray(poly, dtype=float)
            b = np.roll(a, -1, axis=0)
            for i in range(len(a)):
                rows.append([a[i, 0], a[i, 1], b[i, 0], b[i, 1], float(k)])
        # The count first, so that a polygon with more vertices is more data, not more code.
        return self.t.table(np.concatenate([[len(rows)], np.ravel(rows)]))

    def _sdist(self, ir) -> Pair:
        (p,) = self._args(ir)
        k = self._polygons(ir.data)
        val = self.t.op("sdist", p[0][0], p[1][0], k)
        return val, self._d("sdist_rate", p[0][0], p[1][0], p[0][1], p[1][1], k)

    def _signed_distance(self, ir):
        return [self._sdist(ir)]

    def _inside(self, ir):
        v, _ = self._sdist(ir)
        return [(self.t.op("fcmp", "<", v, self.zero), self.zero)]

    def _clearance(self, ir):
        t = self.t
        v, d = self._sdist(ir)
        out = t.op("fcmp", ">", v, self.zero)
        return [(t.op("select", out, v, self.zero), self._d("select", out, d, self.zero))]

    def _grid(self, ir):
        (p,) = self._args(ir)
        cells = np.asarray(ir.data, dtype=float)
        k = self.t.table(np.concatenate([cells.shape, cells.ravel()]))
        return [(self.t.op("grid", p[0][0], p[1][0], k), self.zero)]
