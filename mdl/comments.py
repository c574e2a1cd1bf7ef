"""Attach the comments of a source file to the statements of its syntax tree.

A comment at the end of a line belongs to the innermost statement or block item that ends
on that line; any other comment leads the next statement or block item; what is left after
the last statement is the module's footer.  This is what lets ``mdl fmt`` keep comments.
"""

from __future__ import annotations

import dataclasses

from . import ast


def _children(stmt: ast.Stmt) -> tuple[ast.Stmt, ...]:
    if isinstance(stmt, (ast.System, ast.Cost, ast.Settings)):
        return stmt.items
    return ()


def _preorder(items) -> list[ast.Stmt]:
    out: list[ast.Stmt] = []
    for item in items:
        out.append(item)
        out.extend(_preorder(_children(item)))
    return out


def attach(module: ast.Module, comments: list[tuple[int, int, str]], text: str = "") -> ast.Module:
    """Return ``module`` with ``comments`` ((line, column, text) triples) attached."""
    nodes = _preorder(module.items)
    leading: dict[int, list[str]] = {}
    trailing: dict[int, str] = {}
    footer: list[str] = []
    first_line: dict[int, int] = {}
    for line, col, body in comments:
        ends_here = [n for n in nodes if n.span.end_line == line and n.span.end_column <= col]
        if ends_here:
            trailing[id(ends_here[-1])] = body
            continue
        after = next((n for n in nodes if n.span.line > line), None)
        if after is None:
            footer.append(body)
        else:
            leading.setdefault(id(after), []).append(body)
            first_line.setdefault(id(after), line)

    lines = text.splitlines()

    def blank_above(node: ast.Stmt) -> bool:
        top = first_line.get(id(node), node.span.line)
        if id(node) not in first_line and lines[top - 1][: node.span.column - 1].strip():
            return False  # not the first thing on its line
        return 2 <= top <= len(lines) + 1 and lines[top - 2].strip() == ""

    def rebuild(node: ast.Stmt) -> ast.Stmt:
        changes = {}
        if isinstance(node, (ast.System, ast.Cost, ast.Settings)):
            changes["items"] = tuple(rebuild(c) for c in node.items)
        if id(node) in leading:
            changes["comments"] = tuple(leading[id(node)])
        if id(node) in trailing:
            changes["trailing"] = trailing[id(node)]
        if lines and blank_above(node):
            changes["blank_before"] = True
        return dataclasses.replace(node, **changes) if changes else node

    items = tuple(rebuild(item) for item in module.items)
    return ast.Module(items, tuple(footer), module.source, span=module.span)
