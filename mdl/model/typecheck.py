"""Expression syntax to typed model expressions: name resolution, shapes, constant folding."""

from __future__ import annotations

import difflib
from dataclasses import dataclass

import numpy as np

from ..base.errors import CheckError
from ..base.limits import limit, limit_hint
from ..lang import ast
from ..lang.words import KEYWORDS  # noqa: F401 (the checker and the editor read it here)
from . import ops
from .ir import BOOL, NUM, Apply, ClockRef, Const, InputRef, Ir, StateRef, Type
from .lets import LetSlot, lower_let
from .optable import FUNCTIONS

CLOCKS = {"t": "continuous", "steps": "discrete", "dist": None}
# The functions of the language and their arity, from the operation table.
ARITY = {name: op.arity for name, op in FUNCTIONS.items()}
BUILTINS = frozenset(ARITY) | frozenset(CLOCKS) | {"true", "false", "distance", "rect", "polygon", "circle"}


@dataclass(frozen=True)
class Entry:
    """What a name stands for: kind is const, index, state, input, clock, grid, obstacle, or
    a declaration kind (law, interrupt, mode, program) that is not a value."""

    kind: str
    value: object = None


class Scope:
    """The names visible in one expression and which kinds of them may appear there."""

    def __init__(self, names: dict[str, Entry], allow: frozenset[str], where: str, system_kind: str | None,
                 later: dict[str, str] | None = None):
        self.names = names
        self.allow = allow
        self.where = where
        self.system_kind = system_kind
        # Names declared further on (a state, read by a constant checked before the
        # system): said as what they are, not as undefined.
        self.later = later or {}

    def with_names(self, extra: dict[str, Entry]) -> "Scope":
        return Scope({**self.names, **extra}, self.allow, self.where, self.system_kind, self.later)


NOUNS = {"state": "the state", "input": "the input", "clock": "a clock", "let": "a named expression (let)"}


def suggest(name: str, known) -> str | None:
    """The known name a misspelt one most likely means: difflib's closest, or for short
    names (``k3`` for ``k1``, where difflib's ratio is too low) one edit away."""
    hint = difflib.get_close_matches(name, list(known), n=1)
    if hint:
        return hint[0]
    near = sorted(k for k in known if len(k) == len(name) and len(name) <= 4
                  and sum(a != b for a, b in zip(k, name)) == 1)
    return near[0] if near else None


def _err(message: str, node) -> CheckError:
    return CheckError(message, node.span)


def const(value, kind: str = "num") -> Const:
    arr = np.asarray(value, dtype=bool if kind == "bool" else float)
    return Const(arr, Type(kind, arr.shape))


def _fold(ir: Apply, node) -> Ir:
    """Evaluate an operation whose operands are all constants."""
    if not all(isinstance(a, Const) for a in ir.args):
        return ir
    with np.errstate(all="ignore"):
        out = ops.apply(ir.op, [a.value[None] for a in ir.args], ir.data)[0]
    if ir.type.kind == "num" and not np.all(np.isfinite(out)):
        raise _err("this constant expression has no finite value (overflow past 1.8e308, "
                   "division by zero or a domain error)", node)
    return Const(np.asarray(out, dtype=bool if ir.type.kind == "bool" else float), ir.type)


def _expect_num(ir: Ir, node, what: str = "a number") -> None:
    if ir.type.kind != "num":
        raise _err(f"expected {what}, got a condition", node)


def _expect_bool(ir: Ir, node) -> None:
    if ir.type.kind != "bool":
        raise _err(f"expected a condition, got {ir.type}", node)


def _static_int(ir: Ir, node, what: str) -> int:
    if not isinstance(ir, Const):
        raise _err(f"{what} must be a constant", node)
    if ir.type != NUM or float(ir.value) != int(ir.value):
        raise _err(f"{what} must be a whole number, got {ir.value.tolist()}", node)
    return int(ir.value)


def static_int(expr, scope: Scope, what: str) -> int:
    return _static_int(lower(expr, scope), expr, what)


def lower(e, scope: Scope) -> Ir:
    """Type-check one expression and return its model form.

    Raises
    ------
    CheckError
        At the span of the smallest offending subexpression.
    """
    if isinstance(e, ast.Number):
        return const(e.value)
    if isinstance(e, ast.Bool):
        return const(e.value, "bool")
    if isinstance(e, ast.Name):
        return _name(e, scope)
    if isinstance(e, ast.Unary):
        operand = lower(e.operand, scope)
        if e.op == "not":
            _expect_bool(operand, e.operand)
            return _fold(Apply("not", (operand,), BOOL), e)
        _expect_num(operand, e.operand)
        return _fold(Apply("neg", (operand,), operand.type), e)
    if isinstance(e, ast.Binary):
        return _binary(e, scope)
    if isinstance(e, ast.Cond):
        test = lower(e.test, scope)
        _expect_bool(test, e.test)
        a, b = lower(e.then, scope), lower(e.orelse, scope)
        if a.type.kind != b.type.kind:
            raise _err(f"the branches of 'if' differ: {a.type} and {b.type}", e)
        shape = _broadcast(a.type, b.type, e, "combine the branches of 'if':")
        return _fold(Apply("cond", (test, a, b), Type(a.type.kind, shape)), e)
    if isinstance(e, ast.Vector):
        return _vector(e, scope)
    if isinstance(e, ast.Index):
        return _index(e, scope)
    if isinstance(e, ast.Attr):
        return _attr(e, scope)
    if isinstance(e, ast.Call):
        return _call(e, scope)
    if isinstance(e, ast.Slice):
        raise _err("a range 'a..b' is only allowed inside an index", e)
    raise _err(f"unsupported expression {type(e).__name__}", e)


def _let(e: ast.Name, slot: LetSlot, scope: Scope) -> Ir:
    if slot.busy:
        raise _err(f"'{e.id}' is defined in terms of itself: a cycle of lets", e)
    ir = lower_let(slot, lower)
    for kind in sorted(slot.reads - scope.allow):
        at = slot.stmt.span
        raise _err(f"'{e.id}' reads {NOUNS[kind]} "
                   f"(its let is at {at if at.file != e.span.file else f'line {at.line}'}) "
                   f"and cannot be used {scope.where}", e)
    return ir


def _name(e: ast.Name, scope: Scope) -> Ir:
    entry = scope.names.get(e.id)
    if entry is None:
        if e.id in CLOCKS:
            needs = CLOCKS[e.id]
            if scope.system_kind is not None and needs is not None and needs != scope.system_kind:
                have = "t and dist" if scope.system_kind == "continuous" else "steps and dist"
                raise _err(f"clock '{e.id}' does not exist in a {scope.system_kind} system (it has {have})", e)
            raise _err(f"clock '{e.id}' can only be used in an interrupt, not {scope.where}", e)
        if e.id.lower() in ("time", "tau"):
            # The clock is what a newcomer means; a similar name (`tim`) would mislead.
            clock = "steps" if scope.system_kind == "discrete" else "t"
            meaning = "the steps taken in the mode" if clock == "steps" else "the time in the mode"
            raise _err(f"undefined name '{e.id}'; did you mean the clock '{clock}' ({meaning}, in interrupts)?", e)
        if e.id in scope.later:
            kind = scope.later[e.id]
            why = ""
            if "constant" in scope.where:
                why = ": a constant is a number fixed before anything runs" + (
                    "; to name an expression of the state, write `let NAME = ...` (usable in laws, interrupts and "
                    "costs)" if kind != "let" else "")
            raise _err(f"'{e.id}' is {NOUNS[kind]} and cannot be used {scope.where}{why}", e)
        # Not a name still being defined: `const gain = gainn` does not mean gain itself.
        hint = suggest(e.id, [k for k, v in scope.names.items() if v.kind != "pending"
                              and not (v.kind == "let" and v.value.busy)])
        extra = f"; did you mean '{hint}'?" if hint else ""
        raise _err(f"undefined name '{e.id}'{extra}", e)
    kind = entry.kind
    if kind == "pending":
        raise _err(f"'{e.id}' is used before it is defined", e)
    if kind == "let":
        return _let(e, entry.value, scope)
    if kind in ("const", "index"):
        # Keep the kind: `const flag = true` is a condition, and const() would make it 1.0.
        return const(entry.value, "bool" if np.asarray(entry.value).dtype == bool else "num")
    if kind in ("state", "input", "clock") and kind not in scope.allow:
        raise _err(f"'{e.id}' is {NOUNS[kind]} and cannot be used {scope.where}", e)
    if kind == "state":
        var = entry.value
        return StateRef(var.start, Type("num", var.shape))
    if kind == "input":
        var = entry.value
        return InputRef(var.start, Type("num", var.shape))
    if kind == "clock":
        return ClockRef(entry.value)
    if kind in ("grid", "obstacle"):
        use = "name[p]" if kind == "grid" else "inside(p, name)"
        raise _err(f"'{e.id}' is {'a grid' if kind == 'grid' else 'an obstacle'}; use it as {use}", e)
    article = "an" if kind[0] in "aeiou" else "a"
    raise _err(f"'{e.id}' is {article} {kind}, not a value", e)


def _broadcast(a: Type, b: Type, node, verb: str) -> tuple[int, ...]:
    if a.shape == b.shape or not b.shape:
        return a.shape
    if not a.shape:
        return b.shape
    raise _err(f"cannot {verb} {a} and {b}", node)


def _binary(e: ast.Binary, scope: Scope) -> Ir:
    a, b = lower(e.left, scope), lower(e.right, scope)
    op = e.op
    if op in ("and", "or"):
        _expect_bool(a, e.left)
        _expect_bool(b, e.right)
        return _fold(Apply(op, (a, b), BOOL), e)
    if op in ("==", "!=") and a.type.kind == "bool" and b.type.kind == "bool":
        return _fold(Apply("cmp", (a, b), BOOL, op), e)
    _expect_num(a, e.left)
    _expect_num(b, e.right)
    if op in ast.COMPARISONS:
        if op in ("==", "!="):
            if a.type.shape != b.type.shape and a.type.shape and b.type.shape:
                raise _err(f"cannot compare {a.type} with {b.type}", e)
        elif a.type.shape or b.type.shape:
            bad = a if a.type.shape else b
            raise _err(f"'{op}' compares numbers, got {bad.type}", e.left if bad is a else e.right)
        return _fold(Apply("cmp", (a, b), BOOL, op), e)
    if op in ("+", "-"):
        verb = "add" if op == "+" else "subtract"
        shape = _broadcast(a.type, b.type, e, verb)
        return _fold(Apply("add" if op == "+" else "sub", (a, b), Type("num", shape)), e)
    if op == "/":
        if b.type.shape:
            raise _err(f"cannot divide by {b.type}", e.right)
        return _fold(Apply("div", (a, b), a.type), e)
    if op == "^":
        if b.type.shape:
            raise _err(f"the exponent must be a number, got {b.type}", e.right)
        return _fold(Apply("pow", (a, b), a.type), e)
    return _multiply(e, a, b)


def _multiply(e: ast.Binary, a: Ir, b: Ir) -> Ir:
    sa, sb = a.type.shape, b.type.shape
    if not sa or not sb:
        return _fold(Apply("scale", (a, b), Type("num", sa or sb)), e)
    if len(sa) == 2 and len(sb) == 1:
        if sa[1] != sb[0]:
            raise _err(f"cannot multiply {a.type} by {b.type}", e)
        return _fold(Apply("matvec", (a, b), Type("num", (sa[0],))), e)
    if len(sa) == 2 and len(sb) == 2:
        if sa[1] != sb[0]:
            raise _err(f"cannot multiply {a.type} by {b.type}", e)
        return _fold(Apply("matmat", (a, b), Type("num", (sa[0], sb[1]))), e)
    if len(sa) == 1 and len(sb) == 1:
        raise _err("cannot multiply two vectors with '*'; use dot(a, b)", e)
    raise _err(f"cannot multiply {a.type} by {b.type}", e)


def _vector(e: ast.Vector, scope: Scope) -> Ir:
    if not e.items:
        raise _err("empty vector", e)
    items = [lower(i, scope) for i in e.items]
    for ir, node in zip(items, e.items):
        _expect_num(ir, node, "a number or a vector")
    first = items[0].type.shape
    if len(first) > 1:
        raise _err("a matrix literal cannot contain matrices", e.items[0])
    for ir, node in zip(items[1:], e.items[1:]):
        if ir.type.shape != first:
            raise _err(f"rows of a matrix must agree: {items[0].type} and {ir.type}", node)
    shape = (len(items),) + first
    if int(np.prod(shape)) > limit("elements"):
        raise _err(f"literal has {int(np.prod(shape))} elements; {limit_hint('elements')}", e)
    return _fold(Apply("stack", tuple(items), Type("num", shape)), e)


def _position(item, scope: Scope, size: int, base_name: str):
    if isinstance(item, ast.Slice):
        lo = static_int(item.lo, scope, "a slice bound")
        hi = static_int(item.hi, scope, "a slice bound")
        if not 1 <= lo <= hi <= size:
            raise _err(f"slice {lo}..{hi} is out of range 1..{size} of {base_name}", item)
        return (lo - 1, hi)
    k = static_int(item, scope, "an index")
    if not 1 <= k <= size:
        raise _err(f"index {k} is out of range 1..{size} of {base_name}", item)
    return k - 1


def _index(e: ast.Index, scope: Scope) -> Ir:
    if isinstance(e.base, ast.Name) and getattr(scope.names.get(e.base.id), "kind", None) == "grid":
        grid = scope.names[e.base.id].value
        if len(e.items) != 1 or isinstance(e.items[0], ast.Slice):
            raise _err(f"index a grid with one 2-vector of cell coordinates: {e.base.id}[p]", e)
        p = lower(e.items[0], scope)
        if p.type != Type("num", (2,)):
            raise _err(f"a grid cell is a 2-vector, got {p.type}", e.items[0])
        return _fold(Apply("grid", (p,), BOOL, grid.cells), e)
    base = lower(e.base, scope)
    _expect_num(base, e.base, "a vector or a matrix")
    shape = base.type.shape
    if not shape:
        entry = scope.names.get(e.base.id) if isinstance(e.base, ast.Name) else None
        if entry is not None and entry.kind in ("state", "input"):
            # The fix is at the declaration, so point there too.
            raise CheckError(f"cannot index '{e.base.id}': it is a scalar {entry.kind} (declared at "
                             f"{entry.value.span}; give it a size, as {entry.kind} {e.base.id}[2], or use it without "
                             f"an index)", e.span, related=((f"'{e.base.id}' is declared a scalar here",
                                                               entry.value.span),))
        raise _err("cannot index a number", e)
    if len(e.items) > len(shape):
        raise _err(f"too many indices for {base.type}", e)
    name = e.base.id if isinstance(e.base, ast.Name) else "the value"
    positions = tuple(_position(i, scope, n, name) for i, n in zip(e.items, shape))
    out = []
    for p in positions:
        if isinstance(p, tuple):
            out.append(p[1] - p[0])
    out.extend(shape[len(positions):])
    return _fold(Apply("index", (base,), Type("num", tuple(out)), positions), e)


def _attr(e: ast.Attr, scope: Scope) -> Ir:
    entry = scope.names.get(e.base.id) if isinstance(e.base, ast.Name) else None
    if entry is None or entry.kind != "grid":
        raise _err("only grids have fields (start, goal, width, height)", e)
    grid = entry.value
    if e.name in ("start", "goal"):
        cell = getattr(grid, e.name)
        if cell is None:
            letter = "S" if e.name == "start" else "G"
            raise _err(f"grid '{grid.name}' has no {e.name} cell (mark one with '{letter}')", e)
        return const(cell)
    if e.name == "width":
        return const(grid.cells.shape[0])
    if e.name == "height":
        return const(grid.cells.shape[1])
    raise _err(f"grid has no field '{e.name}' (it has start, goal, width, height)", e)


def _call(e: ast.Call, scope: Scope) -> Ir:
    if e.func not in ARITY:
        hint = difflib.get_close_matches(e.func, list(ARITY), n=1)
        extra = f"; did you mean '{hint[0]}'?" if hint else ""
        raise _err(f"unknown function '{e.func}'{extra}", e)
    lo, hi = ARITY[e.func]
    if len(e.args) < lo or (hi is not None and len(e.args) > hi):
        want = str(lo) if lo == hi else (f"at least {lo}" if hi is None else f"{lo} to {hi}")
        raise _err(f"{e.func}() takes {want} argument{'s' if want != '1' else ''}, got {len(e.args)}", e)
    if e.func in ("inside", "clearance"):
        return _obstacle_call(e, scope)
    args = [lower(a, scope) for a in e.args]
    for ir, node in zip(args, e.args):
        _expect_num(ir, node)
    shapes = [a.type.shape for a in args]
    if e.func in ("norm", "sum"):
        out = ()
    elif e.func == "dot":
        if len(shapes[0]) != 1 or shapes[0] != shapes[1]:
            raise _err(f"dot() takes two vectors of one size, got {args[0].type} and {args[1].type}", e)
        out = ()
    elif e.func in ("min", "max") and len(args) == 1:
        if len(shapes[0]) != 1:
            raise _err(f"{e.func}() of one argument takes a vector, got {args[0].type}", e.args[0])
        out = ()
    else:
        out = ()
        for ir, node in zip(args, e.args):
            out = _broadcast(Type("num", out), ir.type, node, f"combine the arguments of {e.func}():")
    return _fold(Apply("call", tuple(args), Type("num", out), e.func), e)


def _obstacle_call(e: ast.Call, scope: Scope) -> Ir:
    p = lower(e.args[0], scope)
    if p.type != Type("num", (2,)):
        raise _err(f"{e.func}() takes a 2-vector point first, got {p.type}", e.args[0])
    ob = e.args[1]
    entry = scope.names.get(ob.id) if isinstance(ob, ast.Name) else None
    if entry is None or entry.kind != "obstacle":
        raise _err(f"{e.func}() takes an obstacle name second", ob)
    kind = BOOL if e.func == "inside" else NUM
    return _fold(Apply(e.func, (p,), kind, entry.value.polygons), e)
