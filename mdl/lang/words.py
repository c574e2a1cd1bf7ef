"""The language's words, written once: the statement keywords (where a statement starts:
the parser's hints, the recovering parser, the editor) and every keyword of the grammar
(a name may not be spelt like one). ``tests/test_textmate.py`` and its kin check them
against grammars/mdl.lark."""

from __future__ import annotations

STATEMENTS = ("problem", "include", "const", "let", "system", "law", "interrupt", "mode", "modes", "program", "cost",
              "learn", "simulate", "grid", "obstacle")
# The grammar's keywords: the contextual lexer lets some through as names, but a name
# spelled like a keyword could never be used everywhere, so it is refused.
KEYWORDS = frozenset(STATEMENTS) | frozenset(
    "continuous discrete state input flow next clock edge repeat per if then else or and not true false in".split())

__all__ = ["KEYWORDS", "STATEMENTS"]
