"""The editor grammar (editors/vscode/syntaxes/mdl.tmLanguage.json) against the Lark grammar.

Every terminal of grammars/mdl.lark is classified: each keyword as a keyword, each operator
as an operator or punctuation, numbers, strings and comments as themselves, and names never
as keywords.  A keyword added to the Lark grammar and not to the TextMate grammar fails
``test_every_keyword_of_the_lark_grammar_is_a_keyword``.  The shipped programs are lexed by
Lark and tokenized by the TextMate grammar, and every Lark token must get its class.
"""

from __future__ import annotations

import functools
import json
import re
import sys
from pathlib import Path

import pytest
from lark import Lark

from mdl.lang.parser import grammar_path, lark_parser

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "editors"))
import textmate  # noqa: E402

EXTENSION = ROOT / "editors" / "vscode"
PROGRAMS = sorted((ROOT / "programs").glob("*.mdl")) + sorted((ROOT / "tests" / "cases" / "format").glob("*.mdl"))
KEYWORD_SCOPES = ("storage.type", "storage.modifier", "keyword.control", "keyword.operator.word", "constant.language")
OPERATOR_SCOPES = ("keyword.operator", "punctuation")


@functools.lru_cache(maxsize=1)
def lark_words() -> tuple[set[str], set[str]]:
    """The keywords and the operators of the Lark grammar, from its terminals."""
    keywords, operators = set(), set()
    for term in lark_parser().terminals:
        p = term.pattern
        if p.type == "str":
            (keywords if p.value.isalpha() else operators).add(p.value)
        elif m := re.fullmatch(r"\(\?:([a-z|]+)\)", p.value):  # "continuous" | "discrete"
            keywords.update(m.group(1).split("|"))
    return keywords, operators


def scope_of(text: str) -> str | None:
    tokens = textmate.tokenize(text)
    assert len(tokens) == 1, tokens
    return tokens[0].scope


def test_the_grammar_is_of_match_rules_that_python_reads():
    grammar = textmate.load()
    assert grammar["scopeName"] == "source.mdl"
    for rule in textmate.rules(grammar):
        re.compile(rule["match"])


def test_every_keyword_of_the_lark_grammar_is_a_keyword():
    keywords, _ = lark_words()
    assert {"law", "interrupt", "modes", "repeat", "continuous", "learn", "edge", "true"} <= keywords
    wrong = {k: scope_of(k) for k in sorted(keywords) if not (scope_of(k) or "").startswith(KEYWORD_SCOPES)}
    assert not wrong, f"keywords of grammars/mdl.lark the TextMate grammar does not classify: {wrong}"


def test_the_checkers_reserved_words_are_keywords_too():
    from mdl.model.typecheck import KEYWORDS

    assert KEYWORDS == lark_words()[0]


def test_every_operator_is_an_operator_or_punctuation():
    _, operators = lark_words()
    wrong = {}
    for op in sorted(operators):
        # `.` only ever stands before a field name, `'` after a state's name.
        text = {".": "m.start", "'": "x'"}.get(op, op)
        col = text.index(op)
        scope = textmate.scope_at(textmate.tokenize(text), 0, col)
        if not (scope or "").startswith(OPERATOR_SCOPES):
            wrong[op] = scope
    assert not wrong, f"operators of grammars/mdl.lark the TextMate grammar does not classify: {wrong}"


_FOUND: list = []


@functools.lru_cache(maxsize=1)
def _recording_parser() -> Lark:
    names = [t.name for t in lark_parser().terminals if not t.name.startswith("__IGNORE")]
    callbacks = {n: (lambda tok: _FOUND.append(tok) or tok) for n in names}
    return Lark(grammar_path().read_text(), parser="lalr", lexer="contextual", lexer_callbacks=callbacks)


def _lark_tokens(text: str) -> list:
    """Lark's own tokens of a file (comments included), as the parser lexes it."""
    _FOUND.clear()
    _recording_parser().parse(text)
    return list(_FOUND)


def _expected(tok, text_after: str) -> tuple[str, ...]:
    if tok.type == "COMMENT":
        return ("comment",)
    if tok.type == "STRING":
        return ("string",)
    if tok.type == "NUMBER":
        return ("constant.numeric",)
    if tok.type == "NAME":
        # A word the lexer lets through as a name where no keyword fits (`per mode`) may
        # look like the keyword it is.
        keyword = KEYWORD_SCOPES if str(tok) in lark_words()[0] else ()
        return ("variable", "entity", "support.function", None) + keyword
    if str(tok).isalpha():
        # `mode: 1` in a cost block is a key, as a setting's name is
        return KEYWORD_SCOPES + (("variable.other.property",) if text_after.lstrip().startswith(":") else ())
    return OPERATOR_SCOPES


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.name)
def test_the_shipped_programs_every_token_classified(path):
    text = path.read_text(encoding="utf-8")
    tokens = textmate.tokenize(text)
    lines = text.split("\n")
    wrong = []
    for tok in _lark_tokens(text):
        scope = textmate.scope_at(tokens, tok.line - 1, tok.column - 1)
        want = _expected(tok, lines[tok.line - 1][tok.end_column - 1:])
        ok = scope is None and None in want or scope is not None and scope.startswith(tuple(w for w in want if w))
        if not ok:
            wrong.append(f"{tok.line}:{tok.column} {tok.type} {str(tok)!r}: {scope}")
    assert not wrong, "\n".join(wrong[:20])


def test_declared_names_are_entities():
    tokens = textmate.tokenize("law push[j in 1..3]: u = j * x\n"
                               "interrupt near edge: norm(x) < 0.1\n"
                               "mode N1 = (push[1], near)")
    scopes = {}
    for t in tokens:
        scopes.setdefault(t.text, t.scope)  # where each is first written
    assert scopes["push"] == "entity.name.function.law.mdl"
    assert scopes["near"] == "entity.name.function.interrupt.mdl"
    assert scopes["N1"] == "entity.name.type.mdl"
    assert scopes["edge"] == "storage.modifier.mdl"
    assert scopes["norm"] == "support.function.builtin.mdl"


def test_the_extension_folder():
    package = json.loads((EXTENSION / "package.json").read_text())
    language = package["contributes"]["languages"][0]
    assert language["extensions"] == [".mdl"] and (EXTENSION / language["configuration"]).is_file()
    grammar = package["contributes"]["grammars"][0]
    assert (EXTENSION / grammar["path"]).resolve() == textmate.GRAMMAR and grammar["scopeName"] == "source.mdl"
    assert (EXTENSION / package["main"]).is_file()
    assert '["mdl", "lsp"]' in (EXTENSION / "extension.js").read_text()
    config = json.loads((EXTENSION / "language-configuration.json").read_text())
    assert config["comments"]["lineComment"] == "//"
    assert ["(", ")"] in config["brackets"] and ["{", "}"] in config["brackets"]


def test_the_readme_picture_is_drawn_from_the_grammar_and_the_server(tmp_path):
    pytest.importorskip("lsprotocol")
    import screenshot

    out = tmp_path / "editor.png"
    screenshot.draw(screenshot.SAMPLE, out)
    assert out.stat().st_size > 10_000
    from mdl.lsp import analysis

    shown = analysis.diagnostics(analysis.analyse(screenshot.SAMPLE, str(ROOT / "programs" / "planar.mdl")))
    assert [d.message.split(":")[0] for d in shown] == ["'**' is not an operator",
                                                        "undefined interrupt 'xi3'; did you mean 'xi2'?"]
    assert (ROOT / "docs" / "editor.png").is_file()
