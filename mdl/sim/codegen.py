"""Model expressions to scalar straight-line code for the compiled (numba) kernels.

Shapes are static, so every vector and matrix is expanded into scalars and every value
carries its derivative along a tangent (forward mode), which gives L_f g exactly.  The
text produced here is built only from the model tree: generated register names, numbers
printed by ``repr(float)``, and operators and ``math`` functions from fixed tables; no
text of an MDL file ever reaches it.  ``check_source`` enforces that before compiling.
"""

from __future__ import annotations

import io
import keyword
import math
import tokenize

import numpy as np

from ..model.ir import Apply, ClockRef, Const, InputRef, Ir, StateRef


class Unsupported(Exception):
    """The expression uses an operation the compiled kernels do not have (grids, obstacles)."""


def _num(x: float) -> str:
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


class Emitter:
    """Emit assignments for one function body; values are (value, derivative) registers."""

    def __init__(self, y: str = "y", dy: str = "dy", clock_cols: tuple[int, ...] = ()):
        self.lines: list[str] = []
        self.count = 0
        self.y, self.dy = y, dy
        self.clock_cols = clock_cols
        self.inputs: dict[int, list[tuple[str, str]]] = {}
        self.data: list[np.ndarray] = []  # constant tables (polygon edges, grid cells) as D0, D1, ...

    def table(self, array: np.ndarray) -> str:
        self.data.append(np.ascontiguousarray(array, dtype=float))
        return f"D{len(self.data) - 1}"

    def reg(self, expr: str) -> str:
        name = f"v{self.count}"
        self.count += 1
        self.lines.append(f"{name} = {expr}")
        return name

    def pair(self, val: str, der: str) -> tuple[str, str]:
        return self.reg(val), self.reg(der)

    # -- values -------------------------------------------------------------------------
    def emit(self, ir: Ir) -> list[tuple[str, str]]:
        """Flattened (value, derivative) registers of ``ir``, row-major."""
        if isinstance(ir, Const):
            vals = np.asarray(ir.value).ravel()
            if ir.type.kind == "bool":
                return [("True" if v else "False", "0.0") for v in vals]
            return [(_num(v), "0.0") for v in vals]
        if isinstance(ir, StateRef):
            size = ir.type.shape[0] if ir.type.shape else 1
            return [(f"{self.y}[{ir.start + i}]", f"{self.dy}[{ir.start + i}]") for i in range(size)]
        if isinstance(ir, InputRef):
            size = ir.type.shape[0] if ir.type.shape else 1
            return [self.inputs[ir.start + i][0] for i in range(size)]
        if isinstance(ir, ClockRef):
            col = self.clock_cols[ir.index]
            return [(f"{self.y}[{col}]", f"{self.dy}[{col}]")]
        assert isinstance(ir, Apply)
        return getattr(self, "_" + ir.op, self._unsupported)(ir)

    def _unsupported(self, ir: Apply):
        raise Unsupported(ir.op)

    def _polygon_table(self, polygons) -> str:
        rows = []
        for k, poly in enumerate(polygons):
            a = np.asarray(poly, dtype=float)
            b = np.roll(a, -1, axis=0)
            for i in range(len(a)):
                rows.append([a[i, 0], a[i, 1], b[i, 0], b[i, 1], float(k)])
        return self.table(np.array(rows))

    def _sdist(self, ir):
        (p,) = self._args(ir)
        t = self._polygon_table(ir.data)
        val = self.reg(f"_sdist({p[0][0]}, {p[1][0]}, {t})")
        der = self.reg(f"_sdist_rate({p[0][0]}, {p[1][0]}, {p[0][1]}, {p[1][1]}, {t})")
        return val, der

    def _inside(self, ir):
        v, _ = self._sdist(ir)
        return [(self.reg(f"{v} < 0.0"), "0.0")]

    def _clearance(self, ir):
        v, d = self._sdist(ir)
        return [self.pair(f"{v} if {v} > 0.0 else 0.0", f"{d} if {v} > 0.0 else 0.0")]

    def _grid(self, ir):
        (p,) = self._args(ir)
        t = self.table(np.asarray(ir.data, dtype=float))
        return [(self.reg(f"_grid({p[0][0]}, {p[1][0]}, {t})"), "0.0")]

    def _args(self, ir):
        return [self.emit(a) for a in ir.args]

    @staticmethod
    def _bcast(a, b):
        if len(a) == len(b):
            return a, b
        if len(a) == 1:
            return a * len(b), b
        return a, b * len(a)

    def _elementwise(self, ir, fn):
        a, b = self._bcast(*self._args(ir))
        return [fn(x, y) for x, y in zip(a, b)]

    def _add(self, ir):
        return self._elementwise(ir, lambda x, y: self.pair(f"{x[0]} + {y[0]}", f"{x[1]} + {y[1]}"))

    def _sub(self, ir):
        return self._elementwise(ir, lambda x, y: self.pair(f"{x[0]} - {y[0]}", f"{x[1]} - {y[1]}"))

    def _scale(self, ir):
        return self._elementwise(ir, lambda x, y: self.pair(f"{x[0]} * {y[0]}", f"{x[1]} * {y[0]} + {x[0]} * {y[1]}"))

    def _div(self, ir):
        def one(x, y):
            q = self.reg(f"{x[0]} / {y[0]}")
            return q, self.reg(f"({x[1]} - {q} * {y[1]}) / {y[0]}")

        return self._elementwise(ir, one)

    def _pow(self, ir):
        base_ir, exp_ir = ir.args

        def one(x, y):
            v = self.reg(f"{x[0]} ** {y[0]}")
            if isinstance(exp_ir, Const):
                e = float(exp_ir.value)
                d = self.reg(f"{_num(e)} * {x[0]} ** {_num(e - 1)} * {x[1]}" if e != 0 else "0.0")
            else:
                d = self.reg(f"{v} * ({y[1]} * math.log({x[0]}) + {y[0]} * {x[1]} / {x[0]})")
            return v, d

        return self._elementwise(ir, one)

    def _neg(self, ir):
        return [self.pair(f"-{x[0]}", f"-{x[1]}") for x in self.emit(ir.args[0])]

    def _dotsum(self, terms):
        val = " + ".join(f"{a[0]} * {b[0]}" for a, b in terms) or "0.0"
        der = " + ".join(f"{a[1]} * {b[0]} + {a[0]} * {b[1]}" for a, b in terms) or "0.0"
        return self.pair(val, der)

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
        out = []
        for part in self._args(ir):
            out.extend(part)
        return out

    def _index(self, ir):
        (base,) = self._args(ir)
        shape = ir.args[0].type.shape
        ranges = []
        for p in ir.data:
            ranges.append(list(range(p[0], p[1])) if isinstance(p, tuple) else [p])
        ranges.extend(list(range(s)) for s in shape[len(ir.data):])
        strides = [int(np.prod(shape[i + 1:])) for i in range(len(shape))]
        out = []

        def walk(level, offset):
            if level == len(ranges):
                out.append(base[offset])
                return
            for i in ranges[level]:
                walk(level + 1, offset + i * strides[level])

        walk(0, 0)
        return out

    # -- conditions ------------------------------------------------------------------------
    def _cmp(self, ir):
        a, b = self._bcast(*self._args(ir))
        op = ir.data
        if ir.args[0].type.kind == "bool":
            op = "==" if op == "==" else "!="
            return [(self.reg(f"({a[0][0]}) {op} ({b[0][0]})"), "0.0")]
        if op in ("==", "!="):
            parts = " and ".join(f"({x[0]} == {y[0]})" for x, y in zip(a, b))
            expr = parts if op == "==" else f"not ({parts})"
            return [(self.reg(expr), "0.0")]
        return [(self.reg(f"{a[0][0]} {op} {b[0][0]}"), "0.0")]

    def _and(self, ir):
        a, b = self._args(ir)
        return [(self.reg(f"({a[0][0]}) and ({b[0][0]})"), "0.0")]

    def _or(self, ir):
        a, b = self._args(ir)
        return [(self.reg(f"({a[0][0]}) or ({b[0][0]})"), "0.0")]

    def _not(self, ir):
        (a,) = self._args(ir)
        return [(self.reg(f"not ({a[0][0]})"), "0.0")]

    def _cond(self, ir):
        t, a, b = self._args(ir)
        a, b = self._bcast(a, b)
        test = t[0][0]
        return [self.pair(f"{x[0]} if {test} else {y[0]}", f"{x[1]} if {test} else {y[1]}") for x, y in zip(a, b)]

    # -- functions ---------------------------------------------------------------------------
    _UNARY = {
        "sin": ("math.sin({x})", "math.cos({x}) * {d}"),
        "cos": ("math.cos({x})", "-math.sin({x}) * {d}"),
        "tan": ("math.tan({x})", "{d} / math.cos({x}) ** 2"),
        "exp": ("math.exp({x})", "math.exp({x}) * {d}"),
        "log": ("math.log({x})", "{d} / {x}"),
        "sqrt": ("math.sqrt({x})", "0.5 * {d} / math.sqrt({x})"),
        "tanh": ("math.tanh({x})", "(1.0 - math.tanh({x}) ** 2) * {d}"),
        "abs": ("abs({x})", "({d} if {x} >= 0.0 else -{d})"),
        "sign": ("(1.0 if {x} > 0.0 else (-1.0 if {x} < 0.0 else 0.0))", "0.0"),
        "floor": ("math.floor({x})", "0.0"),
        "ceil": ("math.ceil({x})", "0.0"),
    }

    def _call(self, ir):
        f = ir.data
        args = self._args(ir)
        if f in self._UNARY:
            val, der = self._UNARY[f]
            return [self.pair(val.format(x=x[0], d=x[1]), der.format(x=x[0], d=x[1])) for x in args[0]]
        if f == "atan2":
            y, x = self._bcast(*args)
            out = []
            for a, b in zip(y, x):
                r = self.reg(f"{b[0]} * {b[0]} + {a[0]} * {a[0]}")
                out.append(self.pair(f"math.atan2({a[0]}, {b[0]})", f"({b[0]} * {a[1]} - {a[0]} * {b[1]}) / {r}"))
            return out
        if f in ("min", "max"):
            cmp = "<" if f == "min" else ">"
            if len(args) == 1:
                items = [[x] for x in args[0]]
            else:
                items = args
            acc = items[0]
            for nxt in items[1:]:
                acc, nxt = self._bcast(acc, nxt)
                acc = [self.pair(f"{b[0]} if {b[0]} {cmp} {a[0]} else {a[0]}", f"{b[1]} if {b[0]} {cmp} {a[0]} else {a[1]}")
                       for a, b in zip(acc, nxt)]
            return acc
        if f == "norm":
            sq = self.reg(" + ".join(f"{x[0]} * {x[0]}" for x in args[0]))
            nv = self.reg(f"math.sqrt({sq})")
            dot = " + ".join(f"{x[0]} * {x[1]}" for x in args[0])
            return [(nv, self.reg(f"({dot}) / {nv} if {nv} > 0.0 else 0.0"))]
        if f == "dot":
            return [self._dotsum(list(zip(args[0], args[1])))]
        if f == "sum":
            return [self.pair(" + ".join(x[0] for x in args[0]), " + ".join(x[1] for x in args[0]))]
        if f == "clamp":
            x, lo, hi = args
            n = max(len(x), len(lo), len(hi))
            x, lo, hi = (v * n if len(v) == 1 else v for v in (x, lo, hi))
            out = []
            for a, l, h in zip(x, lo, hi):
                out.append(self.pair(f"{l[0]} if {a[0]} < {l[0]} else ({h[0]} if {a[0]} > {h[0]} else {a[0]})",
                                     f"{l[1]} if {a[0]} < {l[0]} else ({h[1]} if {a[0]} > {h[0]} else {a[1]})"))
            return out
        raise Unsupported(f)

    # -- level functions -------------------------------------------------------------------
    def margin(self, ir: Ir) -> tuple[str, str]:
        """(value, derivative) of the level function of a condition (see compile_margin)."""
        if isinstance(ir, Const):
            return ("1.0" if bool(ir.value) else "-1.0"), "0.0"
        assert isinstance(ir, Apply)
        if ir.op == "cmp" and ir.args[0].type.kind == "num":
            a, b = self._bcast(self.emit(ir.args[0]), self.emit(ir.args[1]))
            op = ir.data
            if op in ("<", "<="):
                return self.pair(f"{b[0][0]} - {a[0][0]}", f"{b[0][1]} - {a[0][1]}")
            if op in (">", ">="):
                return self.pair(f"{a[0][0]} - {b[0][0]}", f"{a[0][1]} - {b[0][1]}")
            sq = self.reg(" + ".join(f"({x[0]} - {y[0]}) ** 2" for x, y in zip(a, b)))
            nv = self.reg(f"math.sqrt({sq})")
            dd = self.reg(" + ".join(f"({x[0]} - {y[0]}) * ({x[1]} - {y[1]})" for x, y in zip(a, b)))
            d = self.reg(f"{dd} / {nv} if {nv} > 0.0 else 0.0")
            return (self.pair(f"-{nv}", f"-{d}") if op == "==" else (nv, d))
        if ir.op in ("and", "or"):
            (m1, d1), (m2, d2) = self.margin(ir.args[0]), self.margin(ir.args[1])
            cmp = "<" if ir.op == "and" else ">"
            return self.pair(f"{m1} if {m1} {cmp} {m2} else {m2}", f"{d1} if {m1} {cmp} {m2} else {d2}")
        if ir.op == "not":
            m, d = self.margin(ir.args[0])
            return self.pair(f"-{m}", f"-{d}")
        if ir.op == "cond":
            t = self.emit(ir.args[0])[0][0]
            (m1, d1), (m2, d2) = self.margin(ir.args[1]), self.margin(ir.args[2])
            return self.pair(f"{m1} if {t} else {m2}", f"{d1} if {t} else {d2}")
        if ir.op == "inside":
            v, d = self._sdist(ir)
            return self.pair(f"-{v}", f"-{d}")
        # A boolean-valued operation with no distance: only its sign is known.
        v = self.emit(ir)[0][0]
        return self.pair(f"1.0 if {v} else -1.0", "0.0")


ALLOWED_NAMES = {
    "math", "sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "floor", "ceil", "atan2",
    "abs", "nan", "inf", "True", "False", "y", "dy", "out", "k", "if", "else", "and", "or", "not",
}


def check_source(src: str, extra: set[str]) -> None:
    """Every name in generated code is a register (v123) or from the fixed tables."""
    allowed = ALLOWED_NAMES | extra | {"_sdist", "_sdist_rate", "_grid"}
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.NAME and not keyword.iskeyword(tok.string):
            if tok.string not in allowed and not (tok.string[:1] in "vD" and tok.string[1:].isdigit()):
                raise ValueError(f"generated code contains an unexpected name {tok.string!r}")
        elif tok.type == tokenize.STRING:
            raise ValueError("generated code contains a string literal")
