"""Lark's parse tree to mdl's syntax tree (mdl/lang/ast.py): one method per grammar rule.

A separate pass over a tree parsed with ``propagate_positions``, so every node keeps its
source span; errors raised here reach the parser's one error boundary as ``VisitError``.
"""

from __future__ import annotations

import math

from lark import Token, Transformer, v_args

from ..base.errors import MdlSyntaxError, Span
from . import ast


def _span(meta, file: str) -> Span:
    if getattr(meta, "empty", False) or not hasattr(meta, "line"):
        return Span(file, 0, 0, 0, 0)
    return Span(file, meta.line, meta.column, meta.end_line, meta.end_column)


def tok_span(tok: Token, file: str) -> Span:
    return Span(file, tok.line, tok.column, tok.end_line or tok.line, tok.end_column or tok.column + 1)


@v_args(meta=True)
class ToAst(Transformer):
    """One method per grammar rule; positions come from lark's ``meta``."""

    def __init__(self, file: str):
        super().__init__()
        self.file = file

    def _s(self, meta) -> Span:
        return _span(meta, self.file)

    # -- expressions
    def number(self, meta, c):
        value = float(c[0])
        if not math.isfinite(value):
            text = str(c[0])
            if len(text) > 24:  # the caret shows it; a message of a million digits helps no one
                text = f"{text[:12]}... ({len(text)} characters)"
            raise MdlSyntaxError(f"number {text} is too large to represent", tok_span(c[0], self.file))
        return ast.Number(value, span=self._s(meta))

    def true(self, meta, c):
        return ast.Bool(True, span=self._s(meta))

    def false(self, meta, c):
        return ast.Bool(False, span=self._s(meta))

    def name(self, meta, c):
        return ast.Name(str(c[0]), span=self._s(meta))

    def call(self, meta, c):
        args = c[1] if len(c) > 1 else ()
        return ast.Call(str(c[0]), args, span=self._s(meta))

    def args(self, meta, c):
        return tuple(c)

    def vector(self, meta, c):
        return ast.Vector(c[0] if c else (), span=self._s(meta))

    def index(self, meta, c):
        return ast.Index(c[0], tuple(c[1:]), span=self._s(meta))

    def slice(self, meta, c):
        return ast.Slice(c[0], c[1], span=self._s(meta))

    def attr(self, meta, c):
        return ast.Attr(c[0], str(c[1]), span=self._s(meta))

    def neg(self, meta, c):
        return ast.Unary("-", c[0], span=self._s(meta))

    def not_(self, meta, c):
        return ast.Unary("not", c[0], span=self._s(meta))

    def cond(self, meta, c):
        return ast.Cond(c[0], c[1], c[2], span=self._s(meta))

    def _bin(op):  # noqa: N805 - a method factory, evaluated in the class body
        def method(self, meta, c):
            return ast.Binary(op, c[0], c[1], span=self._s(meta))

        return method

    add, sub, mul, div, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("^")
    lt, le, gt, ge, eq, ne = _bin("<"), _bin("<="), _bin(">"), _bin(">="), _bin("=="), _bin("!=")
    and_, or_ = _bin("and"), _bin("or")
    del _bin

    # -- statements
    def start(self, meta, c):
        return ast.Module(tuple(c), span=Span(self.file, 1, 1, 1, 1))

    def problem(self, meta, c):
        return ast.Problem(str(c[0]), span=self._s(meta))

    def include(self, meta, c):
        return ast.Include(str(c[0])[1:-1], span=self._s(meta))

    def const_decl(self, meta, c):
        return ast.Const(str(c[0]), c[1], span=self._s(meta))

    def let_decl(self, meta, c):
        return ast.Let(str(c[0]), c[1], span=self._s(meta))

    def system(self, meta, c):
        return ast.System(str(c[0]), tuple(c[1:]), span=self._s(meta))

    def size(self, meta, c):
        return c[0]

    def state_decl(self, meta, c):
        size = c[1] if len(c) == 3 else None
        return ast.StateDecl(str(c[0]), size, c[-1], span=self._s(meta))

    def input_decl(self, meta, c):
        return ast.InputDecl(str(c[0]), c[1] if len(c) > 1 else None, span=self._s(meta))

    def flow_decl(self, meta, c):
        return ast.Flow(str(c[0]), c[1], False, span=self._s(meta))

    def next_decl(self, meta, c):
        return ast.Flow(str(c[0]), c[1], True, span=self._s(meta))

    def clock_decl(self, meta, c):
        return ast.ClockDecl(str(c[0]), str(c[1]), c[2], span=self._s(meta))

    def family(self, meta, c):
        return tuple(c)

    def family_index(self, meta, c):
        return ast.FamilyIndex(str(c[0]), c[1], c[2], span=self._s(meta))

    def assign(self, meta, c):
        return ast.Assign(str(c[0]), c[1], span=self._s(meta))

    def law(self, meta, c):
        family = c[1] if len(c) > 1 and isinstance(c[1], tuple) else ()
        assigns = tuple(x for x in c[1:] if isinstance(x, ast.Assign))
        return ast.Law(str(c[0]), family, assigns, span=self._s(meta))

    def interrupt(self, meta, c):
        family = next((x for x in c[1:] if isinstance(x, tuple)), ())
        edge = any(isinstance(x, Token) and x.type == "EDGE" for x in c[1:])
        return ast.Interrupt(str(c[0]), family, edge, c[-1], span=self._s(meta))

    def ref(self, meta, c):
        return ast.Ref(str(c[0]), tuple(c[1:]), span=self._s(meta))

    def ref_range(self, meta, c):
        return ast.Slice(c[0], c[1], span=self._s(meta))

    def refs(self, meta, c):
        return tuple(c)

    def pair(self, meta, c):
        return ast.Pair(c[0], c[1], span=self._s(meta))

    def product(self, meta, c):
        return ast.Product(c[0], c[1], span=self._s(meta))

    def mode_decl(self, meta, c):
        return ast.ModeDecl(str(c[0]), c[1], span=self._s(meta))

    def modes_decl(self, meta, c):
        return ast.ModesDecl(tuple(c), span=self._s(meta))

    def named_mode(self, meta, c):
        return ast.NamedMode(str(c[0]), span=self._s(meta))

    def repeat(self, meta, c):
        return ast.Repeat(c[0], tuple(c[1:]), span=self._s(meta))

    def program(self, meta, c):
        return ast.Program(str(c[0]), tuple(c[1:]), span=self._s(meta))

    def cost_key(self, meta, c):
        return str(c[0])

    def cost_item(self, meta, c):
        per = str(c[2]) if len(c) > 2 else None
        return ast.CostItem(c[0], c[1], per, span=self._s(meta))

    def cost(self, meta, c):
        return ast.Cost(tuple(c), span=self._s(meta))

    def setting(self, meta, c):
        value = c[1]
        if isinstance(value, Token):
            value = ast.String(str(value)[1:-1], span=tok_span(value, self.file))
        return ast.Setting(str(c[0]), value, span=self._s(meta))

    def settings(self, meta, c):
        return ast.Settings(str(c[0]), tuple(c[1:]), span=self._s(meta))

    def grid(self, meta, c):
        return ast.Grid(str(c[0]), tuple(str(r)[1:-1] for r in c[1:]), span=self._s(meta))

    def shape(self, meta, c):
        return ast.Shape(str(c[0]), c[1], span=self._s(meta))

    def obstacle(self, meta, c):
        return ast.Obstacle(str(c[0]), tuple(c[1:]), span=self._s(meta))
