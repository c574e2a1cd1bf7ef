"""Edits the server proposes: quick fixes for the diagnostics that say their fix, and
formatting (``mdl fmt``), the document outline and its folds."""

from __future__ import annotations

import re

from lsprotocol import types

from .. import MdlError, parse
from .. import format as format_module
from ..lang import ast
from .analysis import Analysis
from .symbols import DECLARATIONS

_SUGGESTION = re.compile(r"^undefined [a-z]+ '(\w+)'; did you mean (?:the clock )?'(\w+)'")


def _fix(d: types.Diagnostic) -> tuple[str, types.Range, str] | None:
    """(title, range, new text) of the one edit a diagnostic suggests, if it says one."""
    r = d.range
    m = _SUGGESTION.match(d.message)
    if m:
        old, new = m.groups()
        end = types.Position(line=r.start.line, character=r.start.character + len(old))
        return f"Change '{old}' to '{new}'", types.Range(r.start, end), new
    if d.message.startswith("'**' is not an operator"):
        return "Write the power as ^", r, "^"
    if d.message.startswith("unexpected '=': to compare, use `==`"):
        return "Compare with ==", r, "=="
    return None


def code_actions(a: Analysis, wanted: list[types.Diagnostic]) -> list[types.CodeAction]:
    """Quick fixes for the diagnostics the client names that suggest their own fix."""
    out = []
    for d in wanted:
        fix = _fix(d) if d.source == "mdl" else None
        if fix is not None:
            title, r, text = fix
            edit = types.WorkspaceEdit(changes={a.uri: [types.TextEdit(range=r, new_text=text)]})
            out.append(types.CodeAction(title=title, kind=types.CodeActionKind.QuickFix, diagnostics=[d],
                                        is_preferred=True, edit=edit))
    return out


def formatting(text: str, file: str) -> list[types.TextEdit]:
    """``mdl fmt``: one edit replacing the whole text, none when it is canonical or does
    not parse (an editor then keeps what the user typed)."""
    try:
        new = format_module(parse(text, file))
    except MdlError:
        return []
    if new == text:
        return []
    lines = text.split("\n")
    end = types.Position(line=len(lines), character=0)
    return [types.TextEdit(range=types.Range(types.Position(line=0, character=0), end), new_text=new)]


# ---- the outline and its folds ------------------------------------------------------------------
_SYMBOL_KINDS = {
    ast.System: types.SymbolKind.Class, ast.Law: types.SymbolKind.Function, ast.Interrupt: types.SymbolKind.Event,
    ast.ModeDecl: types.SymbolKind.EnumMember, ast.ModesDecl: types.SymbolKind.Enum,
    ast.Program: types.SymbolKind.Module, ast.Cost: types.SymbolKind.Object, ast.Settings: types.SymbolKind.Namespace,
    ast.Const: types.SymbolKind.Constant, ast.Let: types.SymbolKind.Variable,
    ast.Grid: types.SymbolKind.Struct, ast.Obstacle: types.SymbolKind.Struct,
    ast.StateDecl: types.SymbolKind.Variable, ast.InputDecl: types.SymbolKind.Variable,
    ast.ClockDecl: types.SymbolKind.Variable, ast.Flow: types.SymbolKind.Property,
    ast.Problem: types.SymbolKind.File, ast.Include: types.SymbolKind.File,
}
# How the outline names a statement that has no name of its own (others: their name), and
# the word it shows beside each (a declaration: what it declares).
_UNNAMED = {
    ast.System: lambda n: f"system {n.kind}", ast.ModesDecl: lambda n: "modes", ast.Cost: lambda n: "cost",
    ast.Settings: lambda n: n.kind, ast.Include: lambda n: f'include "{n.path}"',
    ast.Flow: lambda n: f"{'next' if n.discrete else 'flow'} {n.name}",
}
_DETAIL = {ast.System: "system", ast.ModesDecl: "modes", ast.Cost: "cost", ast.Settings: "settings",
           ast.Include: "include", ast.Problem: "problem", ast.Flow: "equation", **DECLARATIONS}


def _symbol(a: Analysis, node, children=None) -> types.DocumentSymbol:
    name = _UNNAMED.get(type(node))
    decl = a.index.declarations.get(getattr(node, "name", None))
    whole = a.range(node.span)
    # The name is what the client selects; a statement without one: its first word.
    pick = a.range(decl.span) if decl is not None and decl.node is node else types.Range(
        whole.start, types.Position(whole.start.line, whole.start.character + len(_DETAIL[type(node)].split()[0])))
    return types.DocumentSymbol(name=name(node) if name is not None else node.name, kind=_SYMBOL_KINDS[type(node)],
                                range=whole, selection_range=pick, detail=_DETAIL[type(node)],
                                children=children or None)


def document_symbols(a: Analysis) -> list[types.DocumentSymbol]:
    loaded = a.diagnosis.parsed
    if loaded is None:
        return []
    out = []
    for item in loaded.module.items:
        if type(item) not in _SYMBOL_KINDS or item.span.line <= 0:
            continue
        children = [_symbol(a, c) for c in getattr(item, "items", ()) if isinstance(item, ast.System)
                    and type(c) in _SYMBOL_KINDS]
        out.append(_symbol(a, item, children))
    return out


def folding_ranges(a: Analysis) -> list[types.FoldingRange]:
    """A fold for each statement of more than one line, and for each run of comment lines."""
    out = []
    loaded = a.diagnosis.parsed
    for item in loaded.module.items if loaded is not None else ():
        if item.span.line > 0 and item.span.end_line > item.span.line:
            out.append(types.FoldingRange(start_line=item.span.line - 1, end_line=item.span.end_line - 1,
                                          kind=types.FoldingRangeKind.Region))
    run = None
    for k, line in enumerate(a.lines + [""]):
        if line.lstrip().startswith("//"):
            run = k if run is None else run
        elif run is not None:
            if k - 1 > run:
                out.append(types.FoldingRange(start_line=run, end_line=k - 1, kind=types.FoldingRangeKind.Comment))
            run = None
    return sorted(out, key=lambda f: (f.start_line, f.end_line))


__all__ = ["code_actions", "document_symbols", "folding_ranges", "formatting"]
