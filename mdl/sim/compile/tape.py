"""Model expressions to tapes: one function body per mode's field, level function, breaks.

The structure of a mode's compiled functions is a tape (tape_base.py: the instruction set);
its numbers are a constant vector.  The Emitter walks a model expression and writes its
values and forward-mode derivatives onto a tape, the arithmetic of each operation fixed
here once (tape_functions.py for calls, obstacles and grids; the level functions of
conditions are expressions too, mdl/model/margins.py).  tests/test_tape.py checks it against the numpy closures of
mdl/sim/compile/closures.py op by op.  Nothing of an MDL file's text reaches a tape: only numbers.
"""

from __future__ import annotations

import numpy as np

from ...model.ir import Apply, ClockRef, Const, InputRef, Ir, StateRef
from ...model.margins import margin
from .tape_base import Code, Pair, Tape, Unsupported
from .tape_functions import Functions


class Emitter(Functions):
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
        self.dy_regs: dict[int, int] | None = None
        self.y_regs: dict[int, int] | None = None

    # -- helpers --------------------------------------------------------------------------------
    def _dy(self, col: int) -> int:
        """The tangent of column ``col``: loaded from dy, or a register of the same tape
        (the field, in a function that computes the field and then the level function)."""
        if self.dy_regs is not None:
            return self.dy_regs[col] if self.derivs else self.zero
        return self._d("dy", col)

    def _y(self, col: int) -> int:
        """Column ``col`` of the state: loaded from y, or a register of the same tape (the
        state a discrete step lands on, where its interrupt is judged)."""
        return self.t.op("y", col) if self.y_regs is None else self.y_regs[col]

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
            return [(self._y(ir.start + i), self._dy(ir.start + i)) for i in range(size)]
        if isinstance(ir, InputRef):
            size = ir.type.shape[0] if ir.type.shape else 1
            return [self.inputs[ir.start + i] for i in range(size)]
        if isinstance(ir, ClockRef):
            col = self.clock_cols[ir.index]
            return [(self._y(col), self._dy(col))]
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
    def margin(self, ir: Ir) -> Pair:
        """(value, derivative) of the level function of a condition (mdl/model/margins.py)."""
        return self.emit(margin(ir))[0]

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


# ---- the three functions of a mode ---------------------------------------------------------------
def state_equations(em: Emitter, sysm) -> list[Pair]:
    """The right-hand sides of the system's ``flow`` (or ``next``) equations on ``em``'s tape,
    one pair per state component (a scalar for a vector state broadcasts)."""
    out: list[Pair] = []
    for var, ir in zip(sysm.states, sysm.flow):
        vals = em.emit(ir)
        out.extend(vals * var.size if len(vals) == 1 and var.size > 1 else vals)
    return out


def discounted(tape: Tape, model, cost: int, t: int) -> int:
    """The register of a cost paid at time ``t`` of the mode (a register): gamma^t times
    ``cost`` under a discount per time (CostModel.log_rate), else ``cost`` itself."""
    rate = model.cost.log_rate
    if rate is None:
        return cost
    return tape.op("fmul", cost, tape.op("fn", "exp", tape.op("fmul", tape.lit(rate), t)))


def _field(tape: Tape, model, law, layout, running_ir) -> list[tuple[int, int]]:
    """The augmented field dY/dt of a law on ``tape``: (column, register) for every column
    of ``layout.columns``."""
    sysm = model.system
    em = Emitter(tape, clock_cols=layout.clock_cols, derivs=False).with_law(sysm.inputs, law)
    flows = state_equations(em, sysm)
    outs = []
    for col, (kind, i) in enumerate(layout.columns):
        if kind == "state":
            outs.append((col, flows[i][0]))
        elif kind == "time":
            outs.append((col, tape.lit(1.0)))
        elif kind == "distance":
            sq = em._sum([tape.op("fmul", flows[c][0], flows[c][0]) for c in sysm.clocks[i].coords])
            outs.append((col, tape.op("fn", "sqrt", sq)))
        elif kind == "cost":
            if layout.lock_cols:
                em.clock_cols = layout.lock_cols  # the locked cost's ClockRef i is lock column i
            (run,) = em.emit(running_ir)[:1]
            em.clock_cols = layout.clock_cols
            outs.append((col, discounted(tape, model, run[0], tape.op("y", layout.n))))
        else:  # a lock column: constant inside a step
            outs.append((col, tape.lit(0.0)))
    return outs


def field_code(model, law, layout, running_ir) -> Code:
    """The augmented field dY/dt of a law: out[0:w] (values only).

    ``running_ir`` is the running cost (locked to its branches when it has conditions,
    their ClockRefs reading the lock columns).
    """
    tape = Tape()
    for i, r in _field(tape, model, law, layout, running_ir):
        tape.op("out", i, r)
    return tape.finish()


def field_level_code(model, law, cond, layout, running_ir) -> Code:
    """The field and the level function along it, in one function: the field into dy[0:w],
    then (g, L_f g, holds) into out[0:3].  The core needs the two together at every probe
    of an event; one call instead of two, and the law computed once."""
    tape = Tape()
    outs = _field(tape, model, law, layout, running_ir)
    for i, r in outs:
        tape.op("outdy", i, r)
    _level(tape, model, law, cond, layout, dict(outs))
    return tape.finish()


def _level(tape: Tape, model, law, cond, layout, dy_regs: dict[int, int] | None = None) -> None:
    """(g, the derivative of g along dy, holds) of an interrupt into out[0:3]; the tangent
    from ``dy_regs`` (registers of the same tape) when given, else loaded from dy."""
    em = Emitter(tape, clock_cols=layout.clock_cols)
    em.dy_regs = dy_regs
    em.with_law(model.system.inputs, law)
    m, dm = em.margin(cond)
    (holds,) = em.emit(cond)
    tape.op("out", 0, m)
    tape.op("out", 1, dm)
    tape.op("out", 2, tape.op("b2f", holds[0]))


def level_code(model, law, cond, layout) -> Code:
    """The interrupt's level function, its derivative along dy and its truth: out[0:3]."""
    tape = Tape()
    _level(tape, model, law, cond, layout)
    return tape.finish()


def breaks_code(model, law, tests, layout) -> Code:
    """The conditions of the running cost, 1.0 or 0.0 each: out[0:len(tests)]."""
    tape = Tape()
    em = Emitter(tape, clock_cols=layout.clock_cols, derivs=False).with_law(model.system.inputs, law)
    for i, test in enumerate(tests):
        tape.op("out", i, tape.op("b2f", em.emit(test)[0][0]))
    return tape.finish()


__all__ = ["Code", "Emitter", "Tape", "Unsupported", "breaks_code", "discounted", "field_code", "field_level_code",
           "level_code", "state_equations"]
