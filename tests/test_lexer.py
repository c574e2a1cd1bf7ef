"""The Pygments lexer (mdl/lang/lexer.py) against the Lark grammar and the checker.

The keywords are derived from grammars/mdl.lark's terminals (as tests/test_textmate.py does
for the editor grammar): a keyword added to the grammar and not to the lexer fails here.
Every token Lark lexes in the shipped programs and the format cases must get its class;
the built-in names are the checker's; the lexer is found by name and by file name through
its entry point; the MDL blocks of the README and docs/ are lexed with it.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pygments.lexers import find_lexer_class_for_filename, get_lexer_by_name
from pygments.token import Comment, Keyword, Name, Number, Operator, Punctuation, String, Text, Whitespace
from test_textmate import PROGRAMS, _lark_tokens, lark_words

from mdl.lang import lexer
from mdl.lang.lexer import MdlLexer, highlight_html
from mdl.model.typecheck import BUILTINS

ROOT = Path(__file__).resolve().parent.parent


def tokens(text: str) -> list[tuple]:
    return [(t, v) for t, v in MdlLexer().get_tokens(text) if v.strip()]


def test_every_keyword_of_the_lark_grammar_is_a_keyword_and_no_other_word_is():
    keywords, _ = lark_words()
    assert {"law", "interrupt", "modes", "repeat", "continuous", "learn", "edge", "true", "per"} <= keywords
    assert set(lexer.KEYWORDS) == keywords
    wrong = {k: t for k in sorted(keywords) for t, _ in tokens(k) if not (t in Keyword or t in Operator.Word)}
    assert not wrong, f"keywords of grammars/mdl.lark the lexer does not classify as keywords: {wrong}"


def test_the_built_in_names_are_the_checkers():
    assert set(lexer.FUNCTIONS) | set(lexer.CLOCKS) | set(lexer.CONSTANTS) == BUILTINS
    assert tokens("norm(x)")[0] == (Name.Builtin, "norm")
    assert tokens("norm + 1")[0] == (Name, "norm")  # a name spelled like a function, not called
    assert tokens("t > 1")[0] == (Name.Builtin.Pseudo, "t")


def test_comments_numbers_strings_operators():
    assert tokens("// a comment: law k1") == [(Comment.Single, "// a comment: law k1")]
    assert tokens("1.5e-3") == [(Number.Float, "1.5e-3")]
    assert tokens('include "programs/planar.mdl"') == [(Keyword.Declaration, "include"),
                                                       (String.Double, '"programs/planar.mdl"')]
    assert [t for t, _ in tokens("x[1..3] <= 2 ^ j")] == [Name, Punctuation, Number.Float, Operator, Number.Float,
                                                          Punctuation, Operator, Number.Float, Operator, Name]
    assert tokens("flow x' = u")[2] == (Operator, "'")


def test_declared_names_and_keys():
    found = {}
    for t, v in tokens("law push[j in 1..3]: u = j * x\ninterrupt near edge: norm(x) < 0.1\n"
                       "mode N1 = (push[1], near)\ncost { mode: 1 }\nlearn { horizon: 5 }"):
        found.setdefault(v, t)  # where each is first written
    assert found["push"] == Name.Function and found["near"] == Name.Function
    assert found["N1"] == Name.Class and found["edge"] == Keyword.Type
    assert found["horizon"] == Name.Attribute and found["learn"] == Keyword.Declaration
    assert found["mode"] == Keyword.Declaration  # `mode N1 = ...` is seen first; the key is below
    assert tokens("cost { mode: 1 }")[2] == (Name.Attribute, "mode")


def _expected(tok, text_after: str) -> tuple:
    if tok.type == "COMMENT":
        return (Comment,)
    if tok.type == "STRING":
        return (String,)
    if tok.type == "NUMBER":
        return (Number,)
    if tok.type == "NAME":
        # a word the contextual lexer lets through as a name where no keyword fits (`per mode`)
        return (Name,) + ((Keyword,) if str(tok) in lark_words()[0] else ())
    if str(tok).isalpha():
        return (Keyword, Operator.Word) + ((Name.Attribute,) if text_after.lstrip().startswith(":") else ())
    return (Operator, Punctuation)


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.name)
def test_the_shipped_programs_every_token_classified(path):
    text = path.read_text(encoding="utf-8")
    at = {i: t for i, t, v in MdlLexer().get_tokens_unprocessed(text)}
    wrong = []
    for tok in _lark_tokens(text):
        got = at.get(tok.start_pos)
        if not any(got in want for want in _expected(tok, text[tok.end_pos:])):
            wrong.append(f"{tok.line}:{tok.column} {tok.type} {str(tok)!r}: {got}")
    assert not wrong, "\n".join(wrong[:20])
    assert not [v for t, v in MdlLexer().get_tokens(text) if t is Text and v.strip()]  # no stray characters


def test_found_by_name_and_by_file_name_through_the_entry_point():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="pygments.lexers") if e.name == "mdl"]
    assert ep.load() is MdlLexer
    assert isinstance(get_lexer_by_name("mdl"), MdlLexer)
    assert find_lexer_class_for_filename("best.mdl") is MdlLexer


def test_html_is_escaped_and_styled_inline():
    out = highlight_html("interrupt near: x < 1 // a & b")
    assert "&lt;" in out and "&amp;" in out and "<span style=" in out and "class=" not in out
    assert re.sub(r"<[^>]+>", "", out).replace("&lt;", "<").replace("&amp;", "&") == \
        "interrupt near: x < 1 // a & b"


def test_the_docs_mdl_blocks_are_tagged_and_lex_cleanly():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    blocks = [b for page in pages for b in re.findall(r"```mdl\n(.*?)```", page.read_text(encoding="utf-8"), re.S)]
    assert len(blocks) >= 4
    for block in blocks:
        kinds = [t for t, v in MdlLexer().get_tokens(block) if v.strip()]
        assert Keyword.Declaration in kinds and Text not in kinds and Whitespace not in kinds, block
