"""Completion by what the grammar expects at the cursor, and signature help for built-ins.

The context is read from the document's current text (the words before the cursor); the
names offered come from the last analysis (analysis.py), which may be a version behind
while a new one is made.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from lsprotocol import types

from ..lang.recover import STATEMENT_KEYWORDS, statement_starts
from ..model.checker import COST_KEYS
from .analysis import Analysis, folder, in_comment_or_string
from .convert import to_column
from .hover import CLOCK_DOCS, FUNCTION_DOCS, SHAPE_DOCS, builtin_doc, schema_keys, setting_doc
from .symbols import DECLARATIONS

MAX_FILES = 200  # offered after include "
_INCLUDE = re.compile(r'\binclude\s+"([^"]*)$')


_KINDS = {
    "law": types.CompletionItemKind.Function, "interrupt": types.CompletionItemKind.Event,
    "mode": types.CompletionItemKind.EnumMember, "program": types.CompletionItemKind.Module,
    "const": types.CompletionItemKind.Constant, "let": types.CompletionItemKind.Variable,
    "state": types.CompletionItemKind.Variable,
    "input": types.CompletionItemKind.Variable, "clock": types.CompletionItemKind.Variable,
    "grid": types.CompletionItemKind.Struct, "obstacle": types.CompletionItemKind.Struct,
}
# What an expression may name, by the statement it is in (the checker's scopes).
_SCOPES = {
    "law": ("const", "let", "state"), "interrupt": ("const", "let", "state", "input", "clock"),
    "system": ("const", "state", "input"), "cost": ("const", "let", "state", "input"),
    "let": ("const", "let", "state", "input"),
}


def _declared(a: Analysis, *kinds: str) -> list[types.CompletionItem]:
    out = []
    for key, occ in a.index.declarations.items():
        kind = DECLARATIONS.get(type(occ.node))
        if isinstance(key, str) and kind in kinds:
            out.append(types.CompletionItem(label=key, kind=_KINDS[kind], detail=kind))
    return out


def _words(words, kind, detail=None) -> list[types.CompletionItem]:
    return [types.CompletionItem(label=w, kind=kind, detail=detail(w) if detail else None) for w in words]


def completion_context(text: str) -> str:
    """What the grammar expects at the end of ``text`` (the document up to the cursor):
    law, interrupt, mode, learn, simulate, cost, system, statement, or "expression" and the
    statement's keyword (which says what an expression there may use)."""
    starts = statement_starts(text)
    stmt = text[starts[-1]:] if starts else text
    word = re.match(r"[A-Za-z_]\w*", stmt)
    keyword = word.group() if word else ""
    open_block = stmt.count("{") > stmt.count("}")
    line = text.rsplit("\n", 1)[-1]
    if keyword in ("learn", "simulate", "cost") and open_block:
        last = re.split(r"[\n,{]", stmt[stmt.rfind("{") + 1:])[-1]
        # A key where an item starts: nothing typed but a word, or a word after a value.
        if ":" not in last or re.search(r":\s*[^\s:]+\s+[A-Za-z_]*$", last):
            return keyword
        return "expression" if keyword != "cost" else "expression cost"
    if keyword in ("modes", "mode", "program"):
        paren = stmt.rfind("(")
        if stmt.rfind("[") > max(stmt.rfind("]"), paren, stmt.rfind("{")):
            return "expression index"  # xi1[: the index of a family member, a constant expression
        if paren > stmt.rfind(")"):
            return "interrupt" if "," in stmt[paren:] else "law"
        brace = stmt.rfind("{")
        if keyword == "modes" and brace > stmt.rfind("}"):
            return "interrupt" if stmt[:brace].rstrip().endswith("*") else "law"
        if keyword == "program" and "=" in stmt:
            return "mode"
    if re.fullmatch(r"\s*[A-Za-z_]*", line):
        before = text[:len(text) - len(line)].rstrip()
        if keyword == "system" and open_block:
            return "system" if before.endswith(("{", "}")) or not before.endswith(_CONTINUES) else "expression system"
        if not before or not before.endswith(_CONTINUES):
            return "statement"
    return f"expression {keyword}".rstrip()


_CONTINUES = tuple("=,:(+-*/^<>[{") + ("and", "or", "not", "then", "else", "if")
_SYSTEM_WORDS = ("state", "input", "flow", "next", "clock")


def completion(a: Analysis, pos: types.Position, text: str | None = None) -> types.CompletionList:
    """The items for the cursor at ``pos`` of ``text`` (the document now; default the
    analysed text): none inside a comment or a string but an include's, where the files."""
    lines = (a.text if text is None else text).split("\n")
    line, col = to_column(lines, pos, a.encoding)
    current = lines[line - 1][:col - 1] if line <= len(lines) else ""
    include = _INCLUDE.search(current)
    if include is not None:
        return types.CompletionList(is_incomplete=False, items=include_files(a, include.group(1)))
    if in_comment_or_string(current, len(current)):
        return types.CompletionList(is_incomplete=False, items=[])
    context = completion_context("\n".join(lines[:line - 1] + [current]))
    if context in ("law", "interrupt"):
        items = _declared(a, context)
    elif context == "mode":
        items = _declared(a, "mode") + [types.CompletionItem(label="repeat", kind=types.CompletionItemKind.Keyword)]
    elif context in ("learn", "simulate"):
        items = _words(schema_keys(context), types.CompletionItemKind.Property, setting_doc)
    elif context == "cost":
        items = _words(COST_KEYS, types.CompletionItemKind.Property, lambda w: f"cost: {w}")
    elif context == "statement":
        items = _words(sorted(STATEMENT_KEYWORDS), types.CompletionItemKind.Keyword)
    elif context == "system":
        items = _words(_SYSTEM_WORDS, types.CompletionItemKind.Keyword)
    elif context == "expression index":
        items = _declared(a, "const")
    else:
        where = context.removeprefix("expression").strip()
        kinds = _SCOPES.get(where, ("const",))
        items = (_declared(a, *kinds, "grid", "obstacle")
                 + _words(sorted(FUNCTION_DOCS), types.CompletionItemKind.Function, lambda w: FUNCTION_DOCS[w][0])
                 + (_words(sorted(CLOCK_DOCS), types.CompletionItemKind.Variable, builtin_doc) if "clock" in kinds
                    else []))
    return types.CompletionList(is_incomplete=False, items=items)


def include_files(a: Analysis, typed: str) -> list[types.CompletionItem]:
    """The .mdl files and folders in the folder an include's path typed so far names."""
    head = typed.rsplit("/", 1)[0] + "/" if "/" in typed else ""
    where = (folder(a) / head) if not head.startswith("/") else Path(head)
    items = []
    try:
        with os.scandir(where) as entries:
            for e in entries:
                if len(items) >= MAX_FILES or e.name.startswith("."):
                    continue
                if e.is_dir():
                    items.append(types.CompletionItem(label=e.name + "/", kind=types.CompletionItemKind.Folder,
                                                      insert_text=e.name + "/"))
                elif e.name.endswith(".mdl") and os.path.join(where, e.name) != a.file:
                    items.append(types.CompletionItem(label=e.name, kind=types.CompletionItemKind.File))
    except (OSError, ValueError):  # no such folder, not readable, a NUL in the path
        return []
    return sorted(items, key=lambda i: i.label)


def signature_help(a: Analysis, pos: types.Position, text: str | None = None) -> types.SignatureHelp | None:
    """The signature of the built-in function whose parentheses hold the cursor, and the
    argument the cursor is at."""
    lines = (a.text if text is None else text).split("\n")
    line, col = to_column(lines, pos, a.encoding)
    current = lines[line - 1][:col - 1] if line <= len(lines) else ""
    depth, commas = 0, 0
    for k in range(len(current) - 1, -1, -1):
        c = current[k]
        if c in ")]":
            depth += 1
        elif c in "([" and depth:
            depth -= 1
        elif c == "," and not depth:
            commas += 1
        elif c == "(":
            name = re.search(r"([A-Za-z_]\w*)\s*$", current[:k])
            doc = (FUNCTION_DOCS.get(name.group(1)) or SHAPE_DOCS.get(name.group(1))) if name else None
            if doc is None or in_comment_or_string(current, k):
                return None
            params = doc[0][doc[0].index("(") + 1:-1].split(", ")
            sig = types.SignatureInformation(label=doc[0], documentation=doc[1],
                                             parameters=[types.ParameterInformation(label=p) for p in params])
            active = min(commas, len(params) - 1)
            return types.SignatureHelp(signatures=[sig], active_signature=0, active_parameter=active)
        elif c == "[":
            return None
    return None


__all__ = ["completion", "completion_context", "include_files", "signature_help"]
