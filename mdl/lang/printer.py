"""Syntax tree to canonical MDL text (``mdl fmt``)."""

from __future__ import annotations

from ..base.numbers import exact
from . import ast

INDENT = "  "
WIDTH = 92

# Binding strength of each expression form; higher binds tighter.
_PREC = {"cond": 0, "or": 1, "and": 2, "not": 3, "cmp": 4, "sum": 5, "product": 6, "neg": 7, "pow": 8, "postfix": 9,
         "atom": 10}
_OP_PREC = {"or": 1, "and": 2, "+": 5, "-": 5, "*": 6, "/": 6, "^": 8}
for _op in ast.COMPARISONS:
    _OP_PREC[_op] = 4


# Numbers in MDL text: the shortest form that reads back exactly (base/numbers.py).
format_number = exact


def _prec(e: ast.Expr) -> int:
    if isinstance(e, ast.Cond):
        return _PREC["cond"]
    if isinstance(e, ast.Binary):
        return _OP_PREC[e.op]
    if isinstance(e, ast.Unary):
        return _PREC["not"] if e.op == "not" else _PREC["neg"]
    if isinstance(e, (ast.Index, ast.Attr)):
        return _PREC["postfix"]
    return _PREC["atom"]


def _wrap(e: ast.Expr, min_prec: int) -> str:
    text = expr_text(e)
    return f"({text})" if _prec(e) < min_prec else text


def expr_text(e) -> str:
    """Canonical text of one expression, with the fewest parentheses that parse back."""
    if isinstance(e, ast.Number):
        return format_number(e.value)
    if isinstance(e, ast.Bool):
        return "true" if e.value else "false"
    if isinstance(e, ast.Name):
        return e.id
    if isinstance(e, ast.Call):
        return f"{e.func}({', '.join(expr_text(a) for a in e.args)})"
    if isinstance(e, ast.Vector):
        return f"[{', '.join(expr_text(a) for a in e.items)}]"
    if isinstance(e, ast.Slice):
        return f"{expr_text(e.lo)}..{expr_text(e.hi)}"
    if isinstance(e, ast.Index):
        return f"{_wrap(e.base, _PREC['postfix'])}[{', '.join(expr_text(i) for i in e.items)}]"
    if isinstance(e, ast.Attr):
        return f"{_wrap(e.base, _PREC['postfix'])}.{e.name}"
    if isinstance(e, ast.Unary):
        if e.op == "not":
            return f"not {_wrap(e.operand, _PREC['not'])}"
        return f"-{_wrap(e.operand, _PREC['neg'])}"
    if isinstance(e, ast.Binary):
        p = _OP_PREC[e.op]
        if e.op == "^":
            return f"{_wrap(e.left, _PREC['postfix'])}^{_wrap(e.right, _PREC['neg'])}"
        if e.op in ast.COMPARISONS:
            return f"{_wrap(e.left, p + 1)} {e.op} {_wrap(e.right, p + 1)}"
        return f"{_wrap(e.left, p)} {e.op} {_wrap(e.right, p + 1)}"
    if isinstance(e, ast.Cond):
        return f"if {expr_text(e.test)} then {expr_text(e.then)} else {expr_text(e.orelse)}"
    if isinstance(e, ast.String):
        return f'"{e.value}"'
    raise TypeError(f"not an expression: {e!r}")


def _family(family) -> str:
    if not family:
        return ""
    return "[" + ", ".join(f"{f.name} in {expr_text(f.lo)}..{expr_text(f.hi)}" for f in family) + "]"


def ref_text(r: ast.Ref) -> str:
    if not r.indices:
        return r.name
    return f"{r.name}[{', '.join(expr_text(i) for i in r.indices)}]"


def pair_text(p: ast.Pair) -> str:
    return f"({ref_text(p.law)}, {ref_text(p.interrupt)})"


def prog_item_text(item) -> str:
    if isinstance(item, ast.Pair):
        return pair_text(item)
    if isinstance(item, ast.NamedMode):
        return item.name
    body = " ".join(prog_item_text(i) for i in item.items)
    return f"repeat {expr_text(item.count)} {{ {body} }}" if body else f"repeat {expr_text(item.count)} {{ }}"


def _program_lines(stmt: ast.Program) -> list[str]:
    """``program name = ...`` wrapped at WIDTH, continuation lines indented twice."""
    lines, current, has_word = [], f"program {stmt.name} =", False
    for word in (prog_item_text(i) for i in stmt.items):
        if has_word and len(current) + 1 + len(word) > WIDTH:
            lines.append(current)
            current = INDENT * 2 + word
        else:
            current = f"{current} {word}"
        has_word = True
    lines.append(current)
    return lines


def _wrap_list(head: str, parts: list[str]) -> list[str]:
    """``head part, part, ...`` on one line, or wrapped at WIDTH with indented continuations."""
    lines, current = [], head
    for k, part in enumerate(parts):
        piece = part + ("," if k < len(parts) - 1 else "")
        if current.strip() and current != head and len(current) + 1 + len(piece) > WIDTH:
            lines.append(current)
            current = INDENT + piece
        else:
            current = f"{current} {piece}" if current != INDENT else current + piece
    lines.append(current)
    return lines


def _stmt_lines(stmt) -> list[str]:
    """The lines of one statement without its comments."""
    if isinstance(stmt, ast.Problem):
        return [f"problem {stmt.name}"]
    if isinstance(stmt, ast.Include):
        return [f'include "{stmt.path}"']
    if isinstance(stmt, ast.Const):
        return [f"const {stmt.name} = {expr_text(stmt.expr)}"]
    if isinstance(stmt, ast.Let):
        return [f"let {stmt.name} = {expr_text(stmt.expr)}"]
    if isinstance(stmt, ast.StateDecl):
        size = f"[{expr_text(stmt.size)}]" if stmt.size is not None else ""
        return [f"state {stmt.name}{size} = {expr_text(stmt.init)}"]
    if isinstance(stmt, ast.InputDecl):
        size = f"[{expr_text(stmt.size)}]" if stmt.size is not None else ""
        return [f"input {stmt.name}{size}"]
    if isinstance(stmt, ast.Flow):
        if stmt.discrete:
            return [f"next {stmt.name} = {expr_text(stmt.expr)}"]
        return [f"flow {stmt.name}' = {expr_text(stmt.expr)}"]
    if isinstance(stmt, ast.ClockDecl):
        return [f"clock {stmt.name} = {stmt.func}({', '.join(expr_text(a) for a in stmt.args)})"]
    if isinstance(stmt, ast.System):
        return _block(f"system {stmt.kind}", stmt.items, stmt.footer)
    if isinstance(stmt, ast.Law):
        assigns = ", ".join(f"{a.name} = {expr_text(a.expr)}" for a in stmt.assigns)
        return [f"law {stmt.name}{_family(stmt.family)}: {assigns}"]
    if isinstance(stmt, ast.Interrupt):
        edge = " edge" if stmt.edge else ""
        return [f"interrupt {stmt.name}{_family(stmt.family)}{edge}: {expr_text(stmt.cond)}"]
    if isinstance(stmt, ast.ModeDecl):
        return [f"mode {stmt.name} = {pair_text(stmt.pair)}"]
    if isinstance(stmt, ast.ModesDecl):
        sets = []
        for s in stmt.sets:
            if isinstance(s, ast.Pair):
                sets.append(pair_text(s))
            else:
                laws = ", ".join(ref_text(r) for r in s.laws)
                ints = ", ".join(ref_text(r) for r in s.interrupts)
                sets.append(f"{{{laws}}} * {{{ints}}}")
        return _wrap_list("modes", sets)
    if isinstance(stmt, ast.Program):
        return _program_lines(stmt)
    if isinstance(stmt, ast.CostItem):
        per = f" per {stmt.per}" if stmt.per else ""
        return [f"{stmt.key}: {expr_text(stmt.expr)}{per}"]
    if isinstance(stmt, ast.Cost):
        return _block("cost", stmt.items, stmt.footer)
    if isinstance(stmt, ast.Setting):
        return [f"{stmt.key}: {expr_text(stmt.value)}"]
    if isinstance(stmt, ast.Settings):
        return _block(stmt.kind, stmt.items, stmt.footer)
    if isinstance(stmt, ast.Grid):
        return [f"grid {stmt.name} = ["] + [f'{INDENT}"{row}",' for row in stmt.rows] + ["]"]
    if isinstance(stmt, ast.Obstacle):
        shapes = [f"{s.kind}({', '.join(expr_text(a) for a in s.args)})" for s in stmt.shapes]
        return _wrap_list(f"obstacle {stmt.name} =", shapes)
    raise TypeError(f"not a statement: {stmt!r}")


def statement_text(stmt) -> str:
    """One statement in canonical form, without its comments (the editor's hover)."""
    return "\n".join(_render(_stmt_lines(stmt)))


# A line that ends in a comment is a (code, comment) pair until ``_render`` aligns it.
def _with_comments(stmt: ast.Stmt) -> list:
    lines = list(stmt.comments) + _stmt_lines(stmt)
    if stmt.trailing:
        lines[-1] = (lines[-1], stmt.trailing)
    return lines


def _indent(line):
    if isinstance(line, tuple):
        return (INDENT + line[0], line[1])
    return INDENT + line if line else line


def _block(head: str, items, footer=()) -> list:
    if not items and not footer:
        return [head + " {", "}"]
    lines = [head + " {"]
    for k, item in enumerate(items):
        if k and item.blank_before:
            lines.append("")
        lines.extend(_indent(line) for line in _with_comments(item))
    lines.extend(INDENT + c for c in footer)
    lines.append("}")
    return lines


def _render(lines: list) -> list[str]:
    """Plain lines: the comments at the ends of consecutive lines aligned in one column,
    two spaces past the longest of their code (as gofmt does: a column of comments the
    author lined up stays lined up, and the result is the same however it was spaced)."""
    out, run = [], []

    def flush():
        if run:
            width = max(len(code) for code, _ in run) + 2
            out.extend(f"{code.ljust(width)}{comment}" for code, comment in run)
            run.clear()

    for line in lines:
        if isinstance(line, tuple):
            run.append(line)
        else:
            flush()
            out.append(line)
    flush()
    return out


def format_module(module: ast.Module) -> str:
    """The canonical text of a whole file, ending in one newline."""
    lines: list[str] = []
    for k, item in enumerate(module.items):
        if k and item.blank_before:
            lines.append("")
        lines.extend(_with_comments(item))
    if module.footer:
        if lines:
            lines.append("")
        lines.extend(module.footer)
    return "\n".join(_render(lines)) + "\n" if lines else ""
