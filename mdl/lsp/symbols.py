"""The names of a file and its includes: where each is declared, where it is used.

Built from every statement that parsed (``Diagnosis.parsed``: a statement the checker set
aside for an error keeps its names), so lookups work in a file that has errors too; an
occurrence is kept only where the source says that name (a recovery stand-in's body is
not the text).  A name is a key: the name itself for what a file declares, the statement
and the name for a family index (``j`` of ``law push[j in 1..3]``), which is visible only
in its own statement.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

from ..base.errors import Span
from ..lang import ast
from ..model.typecheck import BUILTINS, CLOCKS

DECLARATIONS = {
    ast.Const: "const", ast.Let: "let", ast.StateDecl: "state", ast.InputDecl: "input", ast.ClockDecl: "clock",
    ast.Law: "law", ast.Interrupt: "interrupt", ast.ModeDecl: "mode", ast.Program: "program",
    ast.Grid: "grid", ast.Obstacle: "obstacle",
}


@dataclass(frozen=True)
class Occurrence:
    """One place a name is written: its span (the name alone), key, and what it is there."""

    span: Span
    key: object  # str, or (statement span, name) for a family index
    name: str
    role: str  # "declaration", "use", "setting", "cost"
    node: object = None  # the declaring statement (declarations), the block kind (settings)


@dataclass(frozen=True)
class Index:
    """Every occurrence of a name in a set of files, by file, and the declarations by key."""

    occurrences: tuple[Occurrence, ...]
    declarations: dict
    by_line: dict = dataclasses.field(default_factory=dict)  # (file, line) -> its occurrences

    def at(self, file: str, line: int, column: int) -> Occurrence | None:
        """The occurrence under a 1-based (line, column) of ``file`` (its end counts too)."""
        for occ in self.by_line.get((file, line), ()):
            if occ.span.column <= column <= occ.span.end_column:
                return occ
        return None

    def uses(self, key) -> list[Occurrence]:
        return [o for o in self.occurrences if o.key == key]

    def kinds(self) -> dict[str, str]:
        """What each name the files declare is (law, interrupt, ...: ``DECLARATIONS``)."""
        return {k: DECLARATIONS[type(o.node)] for k, o in self.declarations.items()
                if isinstance(k, str) and type(o.node) in DECLARATIONS}


def name_at(source: str, span: Span, name: str, skip: int = 0) -> Span:
    """The span of ``name`` as written in a statement that starts at ``span`` (after its
    first ``skip`` characters: the keyword)."""
    lines = source.split("\n")
    for lineno in range(span.line, min(span.end_line, span.line + 50) + 1):
        if not 1 <= lineno <= len(lines):
            break
        start = span.column - 1 + skip if lineno == span.line else 0
        m = re.compile(rf"(?<![\w]){re.escape(name)}(?![\w])").search(lines[lineno - 1], start)
        if m:
            return Span(span.file, lineno, m.start() + 1, lineno, m.end() + 1)
    return Span(span.file, span.line, span.column, span.line, span.column + len(name))


def _head(span: Span, name: str) -> Span:
    """A name written at the very start of a node's span (a Ref, a call, an assignment)."""
    return Span(span.file, span.line, span.column, span.line, span.column + len(name))


def build(items, sources: dict[str, str]) -> Index:
    """The index of a list of statements (a file's and its includes')."""
    found: list[Occurrence] = []
    declared: dict = {}
    for item in items:
        source = sources.get(item.span.file, "")
        nodes = item.items if isinstance(item, ast.System) else (item,)
        for node in nodes:
            kind = DECLARATIONS.get(type(node))
            if kind is not None:
                occ = Occurrence(name_at(source, node.span, node.name, len(kind)), node.name, node.name,
                                 "declaration", node)
                found.append(occ)
                declared.setdefault(node.name, occ)
            local = {}
            for f in getattr(node, "family", ()) or ():
                key = (node.span, f.name)
                occ = Occurrence(_head(f.span, f.name), key, f.name, "declaration", f)
                local[f.name] = key
                found.append(occ)
                declared[key] = occ
            _walk(node, source, local, found)
    lines = {file: text.split("\n") for file, text in sources.items()}
    kept = tuple(o for o in found if _written(lines.get(o.span.file), o))
    by_line: dict = {}
    for o in kept:
        by_line.setdefault((o.span.file, o.span.line), []).append(o)
    ids = {id(o) for o in kept}
    return Index(kept, {k: o for k, o in declared.items() if id(o) in ids}, by_line)


def _written(lines: list[str] | None, occ: Occurrence) -> bool:
    """Whether the source says ``occ.name`` at ``occ.span`` (a stand-in's body does not)."""
    s = occ.span
    if lines is None or not 1 <= s.line <= len(lines):
        return False
    return lines[s.line - 1][s.column - 1:s.column - 1 + len(occ.name)] == occ.name


def _walk(root, source: str, local: dict, found: list) -> None:
    """Every use of a name inside one statement, without recursion (trees can be deep)."""
    stack = [root]
    while stack:
        node = stack.pop()
        span = getattr(node, "span", None)
        if isinstance(node, ast.Name):
            found.append(Occurrence(span, local.get(node.id, node.id), node.id, "use"))
        elif isinstance(node, (ast.Ref, ast.NamedMode)):
            found.append(Occurrence(_head(span, node.name), node.name, node.name, "use"))
        elif isinstance(node, ast.Call):
            found.append(Occurrence(_head(span, node.func), node.func, node.func, "use"))
        elif isinstance(node, ast.Shape):  # rect(...), polygon(...), circle(...) of an obstacle
            found.append(Occurrence(_head(span, node.kind), node.kind, node.kind, "use"))
        elif isinstance(node, ast.Assign):
            found.append(Occurrence(_head(span, node.name), node.name, node.name, "use"))
        elif isinstance(node, ast.Flow):
            found.append(Occurrence(name_at(source, span, node.name, 4), node.name, node.name, "use"))
        elif isinstance(node, ast.ClockDecl):
            found.append(Occurrence(name_at(source, span, node.func, len("clock " + node.name)), node.func,
                                    node.func, "use"))
        elif isinstance(node, ast.Setting):  # its value is a word of the schema, not a name
            found.append(Occurrence(_head(span, node.key), ("setting", node.key), node.key, "setting"))
            continue
        elif isinstance(node, ast.CostItem):
            found.append(Occurrence(_head(span, node.key), ("cost", node.key), node.key, "cost"))
        if dataclasses.is_dataclass(node):
            for f in dataclasses.fields(node):
                value = getattr(node, f.name)
                if f.name in ("span", "comments", "trailing", "family"):
                    continue
                if isinstance(value, tuple):
                    stack.extend(v for v in value if dataclasses.is_dataclass(v))
                elif dataclasses.is_dataclass(value):
                    stack.append(value)
        # the range bounds of a family are expressions too
        for f in getattr(node, "family", ()) or ():
            stack.extend((f.lo, f.hi))


def builtin(name: str) -> bool:
    return name in BUILTINS or name in CLOCKS


__all__ = ["Index", "Occurrence", "build", "builtin", "name_at"]
