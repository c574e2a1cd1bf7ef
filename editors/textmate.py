"""A TextMate tokenizer for grammars of match rules only, such as vscode/syntaxes/mdl.tmLanguage.json.

For a grammar without begin/end rules TextMate's rule is simple: at each position of a
line, the rule whose regular expression matches earliest wins, the first listed on a tie;
its captures name parts of the match.  This is that rule, so that the tests
(tests/test_textmate.py) and the picture of docs/editors.md (editors/screenshot.py) see the tokens
an editor shows.  The grammar's expressions are in the part of Oniguruma's syntax that
Python's ``re`` reads the same.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

GRAMMAR = Path(__file__).resolve().parent / "vscode" / "syntaxes" / "mdl.tmLanguage.json"


@dataclass(frozen=True)
class Token:
    """``text`` at 0-based ``line`` and ``column``, and its scope (None: not classified)."""

    line: int
    column: int
    text: str
    scope: str | None


def load(path: Path = GRAMMAR) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def rules(grammar: dict) -> list[dict]:
    """The grammar's rules in order, includes of its repository expanded."""
    out: list[dict] = []

    def add(patterns):
        for p in patterns:
            if "include" in p:
                entry = grammar["repository"][p["include"].removeprefix("#")]
                add(entry["patterns"] if "patterns" in entry else [entry])
            elif "match" in p:
                out.append(p)
            else:
                raise ValueError(f"not a match rule: {sorted(p)} (this tokenizer reads match rules only)")

    add(grammar["patterns"])
    return out


def tokenize(text: str, grammar: dict | None = None) -> list[Token]:
    """Every classified token of ``text``, and unclassified runs of non-space text."""
    compiled = [(re.compile(r["match"]), r) for r in rules(grammar or load())]
    tokens: list[Token] = []
    for lineno, line in enumerate(text.split("\n")):
        pos = 0
        while pos < len(line):
            best = None
            for rx, rule in compiled:
                m = rx.search(line, pos)
                if m and m.end() > m.start() and (best is None or m.start() < best[0].start()):
                    best = (m, rule)
            if best is None:
                _plain(tokens, lineno, pos, line[pos:])
                break
            m, rule = best
            _plain(tokens, lineno, pos, line[pos:m.start()])
            tokens.extend(_parts(lineno, m, rule))
            pos = m.end()
    return tokens


def _plain(tokens: list[Token], line: int, column: int, text: str) -> None:
    for m in re.finditer(r"\S+", text):
        tokens.append(Token(line, column + m.start(), m.group(), None))


def _parts(line: int, m: re.Match, rule: dict) -> list[Token]:
    if "captures" not in rule:
        return [Token(line, m.start(), m.group(), rule.get("name"))]
    out, pos = [], m.start()
    for group in sorted(rule["captures"], key=int):
        g = int(group)
        if m.group(g) is None:
            continue
        if m.start(g) > pos and m.string[pos:m.start(g)].strip():
            out.append(Token(line, pos, m.string[pos:m.start(g)].strip(), rule.get("name")))
        out.append(Token(line, m.start(g), m.group(g), rule["captures"][group]["name"]))
        pos = m.end(g)
    return out


def scope_at(tokens: list[Token], line: int, column: int) -> str | None:
    """The scope of the token that covers 0-based (line, column)."""
    for t in tokens:
        if t.line == line and t.column <= column < t.column + len(t.text):
            return t.scope
    return None
