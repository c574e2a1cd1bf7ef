"""Semantic tokens: every word, number, string, comment and operator of a document with the
protocol's standard token types, so that any client highlights from the server's parse.

The document's current text is lexed here (the language's tokens are few: the Lark
grammar's terminals); a name gets the type of what it names from the analysis: its
occurrence at that place when the analysis is of this very text, else the kind its name
is declared as (a version behind, while the next analysis is made).
"""

from __future__ import annotations

import re

from lsprotocol import types

from ..model.typecheck import CLOCKS, KEYWORDS
from .analysis import Analysis
from .convert import units
from .hover import FUNCTION_DOCS, SHAPE_DOCS
from .symbols import DECLARATIONS

TOKEN_TYPES = ["keyword", "function", "event", "enumMember", "namespace", "variable", "parameter", "struct",
               "property", "number", "string", "comment", "operator"]
TOKEN_MODIFIERS = ["declaration", "readonly", "defaultLibrary"]
LEGEND = types.SemanticTokensLegend(token_types=TOKEN_TYPES, token_modifiers=TOKEN_MODIFIERS)
# What each kind of declaration is shown as: (type, modifiers).
KIND_TOKENS = {
    "law": ("function", ()), "interrupt": ("event", ()), "mode": ("enumMember", ()), "program": ("namespace", ()),
    "const": ("variable", ("readonly",)), "let": ("variable", ("readonly",)), "state": ("variable", ()),
    "input": ("parameter", ()),
    "clock": ("variable", ("readonly",)), "grid": ("struct", ()), "obstacle": ("struct", ()),
    "index": ("parameter", ()),
}
_LEX = re.compile(r'(?P<comment>//[^\n]*)|(?P<string>"[^"\n]*"?)|(?P<number>[0-9]+(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?)'
                  r"|(?P<word>[A-Za-z_]\w*)|(?P<operator>==|!=|<=|>=|\.\.|[-+*/^<>=!'])")
_DECLARING = frozenset(DECLARATIONS.values())  # the keyword before a declared name
_PREVIOUS = re.compile(r"\b([a-z]+)\s+$")


def _mods(*names: str) -> int:
    return sum(1 << TOKEN_MODIFIERS.index(n) for n in names)


def line_map(old: list[str], new: list[str]) -> dict[int, int]:
    """0-based line of ``new`` -> the same line of ``old``, for the lines before and after the
    part that changed (an analysis a version behind still knows them)."""
    head = 0
    while head < min(len(old), len(new)) and old[head] == new[head]:
        head += 1
    tail = 0
    while tail < min(len(old), len(new)) - head and old[-1 - tail] == new[-1 - tail]:
        tail += 1
    shift = len(new) - len(old)
    return {**{k: k for k in range(head)}, **{k: k - shift for k in range(len(new) - tail, len(new))}}


def _name(a: Analysis, mapped: int | None, kinds: dict, line: int, col: int, word: str, before: str, after: str):
    """(type, modifiers) of a name at 1-based (line, col), or None (unclassified);
    ``mapped``: the 0-based line of the analysed text that ``line`` is, if known."""
    if mapped is not None:
        occ = a.index.at(a.file, mapped + 1, col)
        if occ is not None and occ.span.column == col:
            if occ.role in ("setting", "cost"):
                return "property", 0
            kind = "index" if isinstance(occ.key, tuple) else kinds.get(occ.key)
            if kind is not None:
                t, mods = KIND_TOKENS[kind]
                return t, _mods(*mods, *(("declaration",) if occ.role == "declaration" else ()))
    prev = _PREVIOUS.search(before)
    if prev is not None and prev.group(1) in _DECLARING:  # law NAME, state NAME, ...: what it declares
        t, mods = KIND_TOKENS[prev.group(1)]
        return t, _mods(*mods, "declaration")
    if word not in kinds and after.lstrip().startswith(":"):
        return "property", 0  # a key of a settings or cost block
    if word in kinds:
        t, mods = KIND_TOKENS[kinds[word]]
        return t, _mods(*mods)
    if word in FUNCTION_DOCS or word in SHAPE_DOCS:
        return "function", _mods("defaultLibrary")
    if word in CLOCKS:
        return "variable", _mods("readonly", "defaultLibrary")
    return None


def tokens(a: Analysis, text: str | None = None) -> list[int]:
    """The protocol's token data (five integers per token) of ``text`` (default: the
    analysed text), in the analysis's position encoding."""
    text = a.text if text is None else text.replace("\r\n", "\n")
    lines = text.split("\n")
    mapping = line_map(a.lines, lines) if text != a.text else None
    kinds = a.index.kinds()
    data: list[int] = []
    last_line = last_start = 0
    for lineno, line in enumerate(lines):
        ascii_ = line.isascii()
        for m in _LEX.finditer(line):
            group = m.lastgroup
            if group == "word":
                word = m.group()
                if word in KEYWORDS and not line[m.end():].lstrip().startswith(":"):
                    found = ("keyword", 0)
                else:
                    mapped = lineno if mapping is None else mapping.get(lineno)
                    found = _name(a, mapped, kinds, lineno + 1, m.start() + 1, word, line[:m.start()], line[m.end():])
                if found is None:
                    continue
                kind, mods = found
            else:
                kind, mods = group, 0
            start = m.start() if ascii_ else units(line[:m.start()], a.encoding)
            length = len(m.group()) if ascii_ else units(m.group(), a.encoding)
            delta_line = lineno - last_line
            data += [delta_line, start - (last_start if delta_line == 0 else 0), length, TOKEN_TYPES.index(kind), mods]
            last_line, last_start = lineno, start
    return data


def delta(old: list[int], new: list[int]) -> list[types.SemanticTokensEdit]:
    """One edit that turns ``old`` into ``new`` (their common start and end kept)."""
    if old == new:
        return []
    head = 0
    limit = min(len(old), len(new))
    while head < limit and old[head] == new[head]:
        head += 1
    tail = 0
    while tail < limit - head and old[len(old) - 1 - tail] == new[len(new) - 1 - tail]:
        tail += 1
    return [types.SemanticTokensEdit(start=head, delete_count=len(old) - head - tail,
                                     data=new[head:len(new) - tail])]


__all__ = ["KIND_TOKENS", "LEGEND", "TOKEN_MODIFIERS", "TOKEN_TYPES", "delta", "line_map", "tokens"]
