"""The syntax tree of an MDL file: frozen dataclasses with source spans.

Spans and blank-line hints never take part in equality, so a tree parsed from the
canonical text of another tree compares equal to it.  Comments do: the formatter must
keep them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union

from ..base.errors import NO_SPAN, Span


@dataclass(frozen=True)
class Node:
    span: Span = field(default=NO_SPAN, compare=False, repr=False, kw_only=True)


@dataclass(frozen=True)
class Stmt(Node):
    """A statement or a block item: the unit comments attach to."""

    comments: tuple[str, ...] = field(default=(), kw_only=True)
    trailing: str | None = field(default=None, kw_only=True)
    blank_before: bool = field(default=False, compare=False, repr=False, kw_only=True)


# ---- expressions ------------------------------------------------------------------------


@dataclass(frozen=True)
class Number(Node):
    value: float


@dataclass(frozen=True)
class Bool(Node):
    value: bool


@dataclass(frozen=True)
class Name(Node):
    id: str


@dataclass(frozen=True)
class Call(Node):
    func: str
    args: tuple["Expr", ...]


@dataclass(frozen=True)
class Vector(Node):
    items: tuple["Expr", ...]


@dataclass(frozen=True)
class Slice(Node):
    """``lo..hi`` inside an index: both ends included, 1-based."""

    lo: "Expr"
    hi: "Expr"


@dataclass(frozen=True)
class Index(Node):
    base: "Expr"
    items: tuple[Union["Expr", Slice], ...]


@dataclass(frozen=True)
class Attr(Node):
    base: "Expr"
    name: str


@dataclass(frozen=True)
class Unary(Node):
    op: str  # "-" or "not"
    operand: "Expr"


@dataclass(frozen=True)
class Binary(Node):
    op: str  # + - * / ^ < <= > >= == != and or
    left: "Expr"
    right: "Expr"


@dataclass(frozen=True)
class Cond(Node):
    test: "Expr"
    then: "Expr"
    orelse: "Expr"


Expr = Union[Number, Bool, Name, Call, Vector, Index, Attr, Unary, Binary, Cond]

ARITHMETIC = ("+", "-", "*", "/", "^")
COMPARISONS = ("<", "<=", ">", ">=", "==", "!=")
LOGICAL = ("and", "or")


# ---- the system ----------------------------------------------------------------------------


@dataclass(frozen=True)
class StateDecl(Stmt):
    name: str
    size: Expr | None
    init: Expr


@dataclass(frozen=True)
class InputDecl(Stmt):
    name: str
    size: Expr | None


@dataclass(frozen=True)
class Flow(Stmt):
    """``flow x' = f`` (continuous) or ``next x = f`` (discrete)."""

    name: str
    expr: Expr
    discrete: bool = False


@dataclass(frozen=True)
class ClockDecl(Stmt):
    name: str
    func: str
    args: tuple[Expr, ...]


SysItem = Union[StateDecl, InputDecl, Flow, ClockDecl]


@dataclass(frozen=True)
class System(Stmt):
    kind: str  # "continuous" | "discrete"
    items: tuple[SysItem, ...]
    footer: tuple[str, ...] = field(default=(), kw_only=True)  # comments before the closing brace


# ---- laws, interrupts, modes, programs -------------------------------------------------------


@dataclass(frozen=True)
class FamilyIndex(Node):
    name: str
    lo: Expr
    hi: Expr


@dataclass(frozen=True)
class Assign(Node):
    name: str
    expr: Expr


@dataclass(frozen=True)
class Law(Stmt):
    name: str
    family: tuple[FamilyIndex, ...]
    assigns: tuple[Assign, ...]


@dataclass(frozen=True)
class Interrupt(Stmt):
    name: str
    family: tuple[FamilyIndex, ...]
    edge: bool
    cond: Expr


@dataclass(frozen=True)
class Ref(Node):
    """A law or interrupt named in a mode: ``xi1[3]``, or ``xi1[1..5]`` in a family."""

    name: str
    indices: tuple[Union[Expr, Slice], ...] = ()


@dataclass(frozen=True)
class Pair(Node):
    law: Ref
    interrupt: Ref


@dataclass(frozen=True)
class Product(Node):
    laws: tuple[Ref, ...]
    interrupts: tuple[Ref, ...]


@dataclass(frozen=True)
class ModeDecl(Stmt):
    name: str
    pair: Pair


@dataclass(frozen=True)
class ModesDecl(Stmt):
    sets: tuple[Union[Pair, Product], ...]


@dataclass(frozen=True)
class NamedMode(Node):
    name: str


@dataclass(frozen=True)
class Repeat(Node):
    count: Expr
    items: tuple["ProgItem", ...]


ProgItem = Union[Pair, NamedMode, Repeat]


@dataclass(frozen=True)
class Program(Stmt):
    name: str
    items: tuple[ProgItem, ...]


# ---- cost, settings, worlds -----------------------------------------------------------------


@dataclass(frozen=True)
class CostItem(Stmt):
    key: str
    expr: Expr
    per: str | None = None


@dataclass(frozen=True)
class Cost(Stmt):
    items: tuple[CostItem, ...]
    footer: tuple[str, ...] = field(default=(), kw_only=True)


@dataclass(frozen=True)
class String(Node):
    value: str


@dataclass(frozen=True)
class Setting(Stmt):
    key: str
    value: Union[Expr, String]


@dataclass(frozen=True)
class Settings(Stmt):
    kind: str  # "learn" | "simulate"
    items: tuple[Setting, ...]
    footer: tuple[str, ...] = field(default=(), kw_only=True)


@dataclass(frozen=True)
class Grid(Stmt):
    name: str
    rows: tuple[str, ...]


@dataclass(frozen=True)
class Shape(Node):
    kind: str
    args: tuple[Expr, ...]


@dataclass(frozen=True)
class Obstacle(Stmt):
    name: str
    shapes: tuple[Shape, ...]


@dataclass(frozen=True)
class Problem(Stmt):
    name: str


@dataclass(frozen=True)
class Include(Stmt):
    path: str


@dataclass(frozen=True)
class Const(Stmt):
    name: str
    expr: Expr


@dataclass(frozen=True)
class Let(Stmt):
    """A named expression of the state (``let E = 0.5 * om^2``), usable wherever its
    parts are: laws, interrupts, costs and other lets."""

    name: str
    expr: Expr


Item = Union[
    Problem, Include, Const, Let, System, Law, Interrupt, ModeDecl, ModesDecl, Program, Cost,
    Settings, Grid, Obstacle,
]


@dataclass(frozen=True)
class Module(Node):
    items: tuple[Item, ...]
    footer: tuple[str, ...] = ()
    source: str = field(default="", compare=False, repr=False)

    @property
    def file(self) -> str:
        return self.span.file
