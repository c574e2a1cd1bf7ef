"""MDL for Pygments: the lexer behind MDL code in notebooks, docs and rendered results.

Registered as the ``pygments.lexers`` entry point ``mdl`` (pyproject.toml), so that
``pygmentize -l mdl`` and Sphinx's and MkDocs' code blocks tagged ``mdl`` find it by name
once mdl is installed; mdl's own notebook results highlight their MDL text with
``highlight_html``.  The classes are those of the editor grammar
(editors/vscode/syntaxes/mdl.tmLanguage.json): statement words are declarations, the
word operators operators, ``true``/``false`` constants, a declared name after its keyword
a function (law, interrupt) or class (mode, program) name, a settings key an attribute.
``tests/test_lexer.py`` keeps the word lists in step with grammars/mdl.lark and the
checker's built-ins.
"""

from __future__ import annotations

from pygments.lexer import RegexLexer, bygroups, words
from pygments.token import Comment, Keyword, Name, Number, Operator, Punctuation, String, Text, Whitespace

DECLARATIONS = ("problem", "include", "const", "let", "system", "state", "input", "flow", "next", "clock", "law",
                "interrupt", "mode", "modes", "program", "cost", "learn", "simulate", "grid", "obstacle")
MODIFIERS = ("continuous", "discrete", "edge")
CONTROL = ("if", "then", "else", "repeat")
WORD_OPERATORS = ("and", "or", "not", "in", "per")
CONSTANTS = ("true", "false")
KEYWORDS = DECLARATIONS + MODIFIERS + CONTROL + WORD_OPERATORS + CONSTANTS
FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "abs", "sign", "floor", "ceil", "atan2", "min",
             "max", "norm", "dot", "clamp", "sum", "inside", "clearance", "distance", "rect", "polygon", "circle")
CLOCKS = ("t", "steps", "dist")
_NAME = r"[A-Za-z_][A-Za-z0-9_]*"


class MdlLexer(RegexLexer):
    """MDL, the language of multi-modal control problems and programs (``.mdl`` files)."""

    name = "MDL"
    aliases = ["mdl"]
    filenames = ["*.mdl"]
    mimetypes = ["text/x-mdl"]

    tokens = {
        "root": [
            (r"\s+", Whitespace),
            (r"//[^\n]*", Comment.Single),
            (r'"[^"\n]*"', String.Double),
            (r'"[^"\n]*', String.Double),  # unterminated: to the end of the line, as the editor shows it
            # A declared name right after its keyword.
            (rf"\b(law|interrupt)(\s+)({_NAME})", bygroups(Keyword.Declaration, Whitespace, Name.Function)),
            (rf"\b(mode|program)(\s+)({_NAME})(?=\s*=)", bygroups(Keyword.Declaration, Whitespace, Name.Class)),
            (rf"\b(const|let|state|input|clock|flow|next|grid|obstacle|problem)(\s+)({_NAME})",
             bygroups(Keyword.Declaration, Whitespace, Name.Variable)),
            (words(CONSTANTS, suffix=r"\b"), Keyword.Constant),
            (words(WORD_OPERATORS, suffix=r"\b"), Operator.Word),
            (words(CONTROL, suffix=r"\b"), Keyword),
            (words(MODIFIERS, suffix=r"\b"), Keyword.Type),
            # A key of a settings or cost block (`horizon: 5`, `mode: 1`) before the keywords:
            # `mode` there is a key.  Not a `name:` inside an expression, which has none.
            (rf"({_NAME})(\s*)(?=:)", bygroups(Name.Attribute, Whitespace)),
            (words(DECLARATIONS, suffix=r"\b"), Keyword.Declaration),
            (words(FUNCTIONS, suffix=r"\b(?=\s*\()"), Name.Builtin),
            (words(CLOCKS, suffix=r"\b"), Name.Builtin.Pseudo),
            (r"[0-9]+(\.[0-9]+)?([eE][+-]?[0-9]+)?", Number.Float),
            (r"\.\.", Operator),
            (r"==|!=|<=|>=|[<>=+\-*/^']", Operator),
            (r"\.(?=[A-Za-z_])", Punctuation),
            (r"[()\[\]{},:]", Punctuation),
            (_NAME, Name),
            (r".", Text),  # anything else (a stray character) is shown as it is, never an error token
        ],
    }


def highlight_html(text: str) -> str:
    """MDL ``text`` as highlighted HTML with inline colours (no style sheet needed)."""
    from pygments import highlight
    from pygments.formatters import HtmlFormatter

    formatter = HtmlFormatter(noclasses=True, nowrap=True, style="default")
    return highlight(text, MdlLexer(), formatter).rstrip("\n")


__all__ = ["KEYWORDS", "MdlLexer", "highlight_html"]
