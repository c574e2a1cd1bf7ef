"""Names across files: hover, definition, references, highlights, include links, rename.

Each answer is made from an analysis (analysis.py) and, for references and rename, the
other open documents' analyses (``others``): a document that includes this one, or shares
an included file with it, names the same declarations.
"""

from __future__ import annotations

import re

from lsprotocol import types

from ..base.errors import UsageError
from ..lang import ast
from ..model.typecheck import KEYWORDS
from .analysis import Analysis, includes
from .hover import describe, place
from .symbols import DECLARATIONS, builtin

NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_RENAMED = (ast.Const, ast.Let, ast.StateDecl, ast.InputDecl, ast.ClockDecl, ast.Law, ast.Interrupt, ast.ModeDecl,
            ast.Program, ast.Grid, ast.Obstacle, ast.FamilyIndex)


def hover(a: Analysis, pos: types.Position) -> types.Hover | None:
    occ = a.occurrence(pos)
    if occ is None:
        return None
    text = describe(occ, a.index, a.diagnosis.model, a.sources, a.file)
    if text is None:
        return None
    return types.Hover(contents=types.MarkupContent(kind=types.MarkupKind.Markdown, value=text),
                       range=a.range(occ.span))


def definition(a: Analysis, pos: types.Position) -> list[types.Location]:
    """Where the name under the cursor is declared; on an include, the included file."""
    occ = a.occurrence(pos)
    decl = a.index.declarations.get(occ.key) if occ is not None else None
    if decl is not None:
        return [a.location(decl.span)]
    line, col = a.column(pos)
    for span, target in includes(a):
        if span.line == line and span.column <= col <= span.end_column:
            return [types.Location(uri=a.uri_of(str(target)), range=types.Range(types.Position(0, 0),
                                                                                 types.Position(0, 0)))]
    return []


def _sharing(a: Analysis, key, others) -> list[Analysis]:
    """``a`` and the other analyses that see the declaration of ``key``."""
    decl = a.index.declarations.get(key)
    file = decl.span.file if decl is not None else a.file
    return [a] + [o for o in others if o.uri != a.uri and file in o.sources and o.index.declarations.get(key)]


def _places(a: Analysis, key, others, with_declaration: bool = True) -> dict:
    """(file, line, column) -> (the analysis that shows it best, occurrence), for every
    place ``key`` is written: an open document's own analysis for its own text."""
    found: dict = {}
    for b in _sharing(a, key, others):
        for o in b.index.uses(key):
            if with_declaration or o.role != "declaration":
                where = (o.span.file, o.span.line, o.span.column)
                if where not in found or o.span.file == b.file:
                    found[where] = (b, o)
    return found


def references(a: Analysis, pos: types.Position, with_declaration: bool, others=()) -> list[types.Location]:
    """Every place the name under the cursor is written: in this file and its includes, and
    in the other open files that see the same declaration (``others``: their analyses)."""
    occ = a.occurrence(pos)
    if occ is None or occ.role in ("setting", "cost") or occ.key not in a.index.declarations:
        return []
    return [b.location(o.span) for b, o in _places(a, occ.key, others, with_declaration).values()]


def highlights(a: Analysis, pos: types.Position) -> list[types.DocumentHighlight]:
    """The places in this document of the name under the cursor (its declaration: written)."""
    occ = a.occurrence(pos)
    if occ is None or occ.role in ("setting", "cost"):
        return []
    kinds = {"declaration": types.DocumentHighlightKind.Write}
    return [types.DocumentHighlight(range=a.range(o.span), kind=kinds.get(o.role, types.DocumentHighlightKind.Read))
            for o in a.index.uses(occ.key) if o.span.file == a.file]


def document_links(a: Analysis) -> list[types.DocumentLink]:
    """Each include's path, a link to the file it names (when ``mdl check`` reads it)."""
    return [types.DocumentLink(range=a.range(span), target=a.uri_of(str(target))) for span, target in includes(a)]


def _renamed(a: Analysis, pos: types.Position):
    """The occurrence under the cursor, if rename can take it; else UsageError saying why."""
    occ = a.occurrence(pos)
    decl = a.index.declarations.get(occ.key) if occ is not None and occ.role in ("declaration", "use") else None
    if decl is None or not isinstance(decl.node, _RENAMED) or a.index.at(a.file, *a.column(pos)) is None:
        raise UsageError("no name of the file here: laws, interrupts, modes, programs, constants, states, inputs, "
                         "clocks, grids, obstacles and family indices can be renamed")
    if any(d.code in ("syntax", "limit") for d in a.diagnosis.diagnostics):
        # A statement left out of the parse may use the name: it would keep the old one.
        raise UsageError("the file has syntax errors: fix them first (a statement that does not parse may use "
                         "the name)")
    return occ


def prepare_rename(a: Analysis, pos: types.Position) -> types.PrepareRenamePlaceholder:
    occ = _renamed(a, pos)
    return types.PrepareRenamePlaceholder(range=a.range(occ.span), placeholder=occ.name)


def rename(a: Analysis, pos: types.Position, new: str, others=()) -> types.WorkspaceEdit:
    """Every place of the name under the cursor written ``new``, in this file, its includes
    and the open files that see the declaration; refused (UsageError) when ``new`` is not a
    name, is a keyword or a built-in, or is taken."""
    occ = _renamed(a, pos)
    if not NAME.fullmatch(new):
        raise UsageError(f"'{new[:40]}' is not a name (a letter or _, then letters, digits or _)")
    if new in KEYWORDS or builtin(new):
        raise UsageError(f"'{new}' is a keyword or a built-in of mdl")
    sharing = _sharing(a, occ.key, others)
    local = occ.key if isinstance(occ.key, tuple) else None
    for b in sharing:
        if new != occ.name and (new in b.index.declarations or local and (local[0], new) in b.index.declarations):
            raise UsageError(f"'{new}' is taken: {_taken(a, b, new, local)}")
    changes: dict[str, list[types.TextEdit]] = {}
    for b, o in _places(a, occ.key, others).values():
        changes.setdefault(b.uri_of(o.span.file), []).append(types.TextEdit(range=b.range(o.span), new_text=new))
    return types.WorkspaceEdit(changes=changes)


def _taken(a: Analysis, b: Analysis, new: str, local) -> str:
    decl = b.index.declarations.get(new) or b.index.declarations.get((local[0], new) if local else None)
    return (f"a {DECLARATIONS.get(type(decl.node), 'family index')} of that name is declared at "
            f"{place(decl.span, a.file)}")


__all__ = ["definition", "document_links", "highlights", "hover", "prepare_rename", "references", "rename"]
