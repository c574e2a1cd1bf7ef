"""Model expressions to tapes: straight-line scalar code whose numbers are data.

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

The arithmetic of each operation (the order of sums, the derivative formulas) is fixed
here once; tests/test_tape.py checks it against the numpy closures of mdl/sim/compiler.py
op by op.  Nothing of an MDL file's text reaches a tape: only numbers, as data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.ir import Apply, ClockRef, Const, InputRef, Ir, StateRef


class Unsupported(Exception):
    """An operation of the expression language that has no tape form."""


@dataclass(frozen=True)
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
        return Code(tuple(self.code), np.asarray(self.consts, dtype=float))


# A value of the emitter is one (value, derivative) register pair per scalar component,
# row-major; the derivative of a condition is the literal 0.
Pair = tuple[int, int]


class Emitter:
    """Emit one function body onto a tape.

    ``derivs`` False leaves the derivatives out (a field needs values only): every
    derivative is then the literal 0 and costs nothing.
    """

    def __init__(self, tape: Tape, clock_cols: tuple[int, ...] = (), derivs: bool = True):
        self.t = tape
        self.clock_cols = clock_cols
        self.derivs = derivs
        self.zero = tape.lit(0.0)
        self.inputs: dict[int, Pair] = {}

    # -- helpers --------------------------------------------------------------------------------
    def _d(self, *ins) -> int:
        """A derivative instruction (the literal 0 when derivatives are off)."""
        return self.t.op(*ins) if self.derivs else self.zero

    def _sum(self, regs: list[int]) -> int:
        """r0 + r1 + ... left to right (0 when empty)."""
        if not regs:
            return self.t.lit(0.0)
        acc = regs[0]
        for r in regs[1:]:
            acc = self.t.op("fadd", acc, r)
        return acc

    def _dsum(self, regs: list[int]) -> int:
        return self._sum(regs) if self.derivs else self.zero

    @staticmethod
    def _bcast(a: list, b: list) -> tuple[list, list]:
        if len(a) == len(b):
            return a, b
        if len(a) == 1:
            return a * len(b), b
        return a, b * len(a)

    def with_law(self, inputs, law) -> Emitter:
        """Emit a law first, so that expressions over the inputs use its registers."""
        for var, ir in zip(inputs, law.assigns):
            vals = self.emit(ir)
            if len(vals) == 1 and var.size > 1:
                vals = vals * var.size  # a scalar law for a vector input broadcasts
            for i, v in enumerate(vals):
                self.inputs[var.start + i] = v
        return self

    # -- values -----------------------------------------------------------------------------------
    def emit(self, ir: Ir) -> list[Pair]:
        """Flattened (value, derivative) registers of ``ir``, row-major."""
        t = self.t
        if isinstance(ir, Const):
            vals = np.asarray(ir.value).ravel()
            if ir.type.kind == "bool":
                return [(t.op("f2b", t.const(1.0 if v else 0.0)), self.zero) for v in vals]
            return [(t.const(v), self.zero) for v in vals]
        if isinstance(ir, StateRef):
            size = ir.type.shape[0] if ir.type.shape else 1
            return [(t.op("y", ir.start + i), self._d("dy", ir.start + i)) for i in range(size)]
        if isinstance(ir, InputRef):
            size = ir.type.shape[0] if ir.type.shape else 1
            return [self.inputs[ir.start + i] for i in range(size)]
        if isinstance(ir, ClockRef):
            col = self.clock_cols[ir.index]
            return [(t.op("y", col), self._d("dy", col))]
        assert isinstance(ir, Apply)
        method = getattr(self, "_" + ir.op, None)
        if method is None:
            raise Unsupported(ir.op)
        return method(ir)

    def _args(self, ir: Apply) -> list[list[Pair]]:
        return [self.emit(a) for a in ir.args]

    def _elementwise(self, ir, fn):
        a, b = self._bcast(*self._args(ir))
        return [fn(x, y) for x, y in zip(a, b)]

    def _add(self, ir):
        t = self.t
        return self._elementwise(ir, lambda x, y: (t.op("fadd", x[0], y[0]), self._d("fadd", x[1], y[1])))

    def _sub(self, ir):
        t = self.t
        return self._elementwise(ir, lambda x, y: (t.op("fsub", x[0], y[0]), self._d("fsub", x[1], y[1])))

    def _scale(self, ir):
        t = self.t

        def one(x, y):
            v = t.op("fmul", x[0], y[0])
            if not self.derivs:
                return v, self.zero
            return v, t.op("fadd", t.op("fmul", x[1], y[0]), t.op("fmul", x[0], y[1]))

        return self._elementwise(ir, one)

    def _div(self, ir):
        t = self.t

        def one(x, y):
            q = t.op("fdiv", x[0], y[0])
            if not self.derivs:
                return q, self.zero
            return q, t.op("fdiv", t.op("fsub", x[1], t.op("fmul", q, y[1])), y[0])

        return self._elementwise(ir, one)

    def _pow(self, ir):
        t = self.t
        exp_ir = ir.args[1]
        fixed = isinstance(exp_ir, Const) and np.asarray(exp_ir.value).size == 1
        e = float(np.asarray(exp_ir.value).ravel()[0]) if fixed else None

        def one(x, y):
            if e == 2.0:
                # x * x: what LLVM makes of pow(x, 2.0), exact; the derivative 2 x dx.
                v = t.op("fmul", x[0], x[0])
                d = self._d("fmul", t.op("fmul", y[0], x[0]), x[1])
                return v, d
            v = t.op("fn", "pow", x[0], y[0])
            if fixed:
                if e == 0.0 or not self.derivs:
                    return v, self.zero
                # e * x^(e - 1) * dx, with e - 1 a number of the model too.
                em1 = t.const(e - 1.0)
                return v, t.op("fmul", t.op("fmul", y[0], t.op("fn", "pow", x[0], em1)), x[1])
            if not self.derivs:
                return v, self.zero
            # d(x^y) = x^y (dy log x + y dx / x)
            inner = t.op("fadd", t.op("fmul", y[1], t.op("fn", "log", x[0])),
                         t.op("fdiv", t.op("fmul", y[0], x[1]), x[0]))
            return v, t.op("fmul", v, inner)

        return self._elementwise(ir, one)

    def _neg(self, ir):
        return [(self.t.op("fneg", x[0]), self._d("fneg", x[1])) for x in self.emit(ir.args[0])]

    def _dotsum(self, terms: list[tuple[Pair, Pair]]) -> Pair:
        t = self.t
        val = self._sum([t.op("fmul", a[0], b[0]) for a, b in terms])
        if not self.derivs:
            return val, self.zero
        parts = []
        for a, b in terms:
            parts += [t.op("fmul", a[1], b[0]), t.op("fmul", a[0], b[1])]
        return val, self._sum(parts)

    def _matvec(self, ir):
        A, v = self._args(ir)
        rows, cols = ir.args[0].type.shape
        return [self._dotsum([(A[i * cols + j], v[j]) for j in range(cols)]) for i in range(rows)]

    def _matmat(self, ir):
        A, B = self._args(ir)
        n, k = ir.args[0].type.shape
        m = ir.args[1].type.shape[1]
        return [self._dotsum([(A[i * k + j], B[j * m + c]) for j in range(k)]) for i in range(n) for c in range(m)]

    def _stack(self, ir):
        out: list[Pair] = []
        for part in self._args(ir):
            out.extend(part)
        return out

    def _index(self, ir):
        (base,) = self._args(ir)
        shape = ir.args[0].type.shape
        ranges = [list(range(p[0], p[1])) if isinstance(p, tuple) else [p] for p in ir.data]
        ranges.extend(list(range(s)) for s in shape[len(ir.data):])
        strides = [int(np.prod(shape[i + 1:])) for i in range(len(shape))]
        out: list[Pair] = []

        def walk(level, offset):
            if level == len(ranges):
                out.append(base[offset])
                return
            for i in ranges[level]:
                walk(level + 1, offset + i * strides[level])

        walk(0, 0)
        return out

    # -- conditions -------------------------------------------------------------------------------
    def _cmp(self, ir):
        t = self.t
        a, b = self._bcast(*self._args(ir))
        op = ir.data
        if ir.args[0].type.kind == "bool":
            return [(t.op("beq" if op == "==" else "bne", a[0][0], b[0][0]), self.zero)]
        if op in ("==", "!="):
            acc = None
            for x, y in zip(a, b):
                eq = t.op("fcmp", "==", x[0], y[0])
                acc = eq if acc is None else t.op("and", acc, eq)
            return [(acc if op == "==" else t.op("not", acc), self.zero)]
        return [(t.op("fcmp", op, a[0][0], b[0][0]), self.zero)]

    def _and(self, ir):
        a, b = self._args(ir)
        return [(self.t.op("and", a[0][0], b[0][0]), self.zero)]

    def _or(self, ir):
        a, b = self._args(ir)
        return [(self.t.op("or", a[0][0], b[0][0]), self.zero)]

    def _not(self, ir):
        (a,) = self._args(ir)
        return [(self.t.op("not", a[0][0]), self.zero)]

    def _cond(self, ir):
        t = self.t
        c, a, b = self._args(ir)
        a, b = self._bcast(a, b)
        test = c[0][0]
        return [(t.op("select", test, x[0], y[0]), self._d("select", test, x[1], y[1])) for x, y in zip(a, b)]

    # -- functions --------------------------------------------------------------------------------
    def _unary(self, f: str, x: Pair) -> Pair:
        t = self.t
        v, d = x
        if f in ("floor", "ceil"):
            return t.op("fn", f, v), self.zero
        if f == "sign":
            pos, neg = t.op("fcmp", ">", v, self.zero), t.op("fcmp", "<", v, self.zero)
            inner = t.op("select", neg, t.lit(-1.0), t.lit(0.0))
            return t.op("select", pos, t.lit(1.0), inner), self.zero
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
        nv = t.op("fn", "sqrt", self._sum([t.op("fmul", x[0], x[0]) for x in xs]))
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

    # -- level functions --------------------------------------------------------------------------
    def margin(self, ir: Ir) -> Pair:
        """(value, derivative) of the level function of a condition: positive where it
        holds, negative where it fails; the same rules as compiler.compile_margin."""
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


# ---- the three functions of a mode ---------------------------------------------------------------
def field_code(model, law, layout, running_ir, integral_coords) -> Code:
    """The augmented field dY/dt of a law: out[0:w] (values only).

    ``running_ir`` is the running cost (locked to its branches when it has conditions,
    their ClockRefs reading the lock columns); ``integral_coords`` the coordinates of each
    distance clock the mode integrates.
    """
    sysm = model.system
    tape = Tape()
    em = Emitter(tape, clock_cols=layout.clock_cols, derivs=False).with_law(sysm.inputs, law)
    flows: list[Pair] = []
    for var, ir in zip(sysm.states, sysm.flow):
        vals = em.emit(ir)
        flows.extend(vals * var.size if len(vals) == 1 and var.size > 1 else vals)
    n = layout.n
    outs = [(i, v[0]) for i, v in enumerate(flows)]
    outs.append((n, tape.lit(1.0)))
    for j, coords in enumerate(integral_coords):
        sq = em._sum([tape.op("fmul", flows[i][0], flows[i][0]) for i in coords])
        outs.append((n + 1 + j, tape.op("fn", "sqrt", sq)))
    if layout.cost_col is not None:
        if layout.lock_cols:
            em.clock_cols = layout.lock_cols  # the locked cost's ClockRef i is lock column i
        (run,) = em.emit(running_ir)[:1]
        em.clock_cols = layout.clock_cols
        outs.append((layout.cost_col, run[0]))
        outs.extend((c, tape.lit(0.0)) for c in layout.lock_cols)
    for i, r in outs:
        tape.op("out", i, r)
    return tape.finish()


def level_code(model, law, cond, layout) -> Code:
    """The interrupt's level function, its derivative along dy and its truth: out[0:3]."""
    tape = Tape()
    em = Emitter(tape, clock_cols=layout.clock_cols).with_law(model.system.inputs, law)
    m, dm = em.margin(cond)
    (holds,) = em.emit(cond)
    tape.op("out", 0, m)
    tape.op("out", 1, dm)
    tape.op("out", 2, tape.op("b2f", holds[0]))
    return tape.finish()


def breaks_code(model, law, tests, layout) -> Code:
    """The conditions of the running cost, 1.0 or 0.0 each: out[0:len(tests)]."""
    tape = Tape()
    em = Emitter(tape, clock_cols=layout.clock_cols, derivs=False).with_law(model.system.inputs, law)
    for i, test in enumerate(tests):
        tape.op("out", i, tape.op("b2f", em.emit(test)[0][0]))
    return tape.finish()


__all__ = ["Code", "Emitter", "Tape", "Unsupported", "breaks_code", "field_code", "level_code"]
