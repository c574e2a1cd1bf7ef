"""Attach the comments of a source file to the statements of its syntax tree.

A comment at the end of a line belongs to the innermost statement or block item that ends
on that line.  Any other comment leads the next statement or block item; one inside a
block after its last item stays in the block (its footer); one on an inner line of a
multi-line statement (a grid row, a wrapped expression) is hoisted above that statement;
what follows the last statement is the module's footer.  This is what lets ``mdl fmt``
keep every comment, idempotently.
"""

from __future__ import annotations

import dataclasses

from . import ast

BLOCKS = (ast.System, ast.Cost, ast.Settings)


def _children(stmt: ast.Stmt) -> tuple[ast.Stmt, ...]:
    return stmt.items if isinstance(stmt, BLOCKS) else ()


def _preorder(items, depth=0) -> list[tuple[ast.Stmt, int]]:
    out: list[tuple[ast.Stmt, int]] = []
    for item in items:
        out.append((item, depth))
        out.extend(_preorder(_children(item), depth + 1))
    return out


def attach(module: ast.Module, comments: list[tuple[int, int, str]], text: str = "") -> ast.Module:
    """Return ``module`` with ``comments`` ((line, column, text) triples) attached."""
    nodes = _preorder(module.items)
    leading: dict[int, list[str]] = {}
    trailing: dict[int, str] = {}
    inner_footer: dict[int, list[str]] = {}
    footer: list[str] = []
    first_line: dict[int, int] = {}

    def lead(node, line, body):
        leading.setdefault(id(node), []).append(body)
        first_line.setdefault(id(node), line)

    for line, col, body in comments:
        ends_here = [n for n, _ in nodes if n.span.end_line == line and n.span.end_column <= col]
        if ends_here:
            trailing[id(max(ends_here, key=lambda n: n.span.line))] = body
            continue
        around = [(n, d) for n, d in nodes if n.span.line <= line <= n.span.end_line]
        if around:
            node, _ = max(around, key=lambda nd: nd[1])
            if isinstance(node, BLOCKS):
                after = next((c for c in node.items if c.span.line > line), None)
                if after is not None:
                    lead(after, line, body)
                else:
                    inner_footer.setdefault(id(node), []).append(body)
            else:
                lead(node, line, body)  # hoisted above its own statement
            continue
        after = next((n for n, d in nodes if d == 0 and n.span.line > line), None)
        if after is None:
            footer.append(body)
        else:
            lead(after, line, body)

    lines = text.split("\n")

    def blank_above(node: ast.Stmt) -> bool:
        top = first_line.get(id(node), node.span.line)
        if top > node.span.line:  # a hoisted comment: judge by the statement itself
            top = node.span.line
        if id(node) not in first_line and lines[top - 1][: node.span.column - 1].strip():
            return False  # not the first thing on its line
        return 2 <= top <= len(lines) and lines[top - 2].strip() == ""

    def rebuild(node: ast.Stmt) -> ast.Stmt:
        changes = {}
        if isinstance(node, BLOCKS):
            changes["items"] = tuple(rebuild(c) for c in node.items)
            if id(node) in inner_footer:
                changes["footer"] = tuple(inner_footer[id(node)])
        if id(node) in leading:
            changes["comments"] = tuple(leading[id(node)])
        if id(node) in trailing:
            changes["trailing"] = trailing[id(node)]
        if text and blank_above(node):
            changes["blank_before"] = True
        return dataclasses.replace(node, **changes) if changes else node

    items = tuple(rebuild(item) for item in module.items)
    return ast.Module(items, tuple(footer), module.source, span=module.span)
