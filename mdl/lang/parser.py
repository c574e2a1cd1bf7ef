"""Text to syntax tree: the Lark grammar, the tree-to-AST transformer, and syntax errors."""

from __future__ import annotations

import functools
import math
import re
from pathlib import Path

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken, VisitError

from . import ast
from ..base.errors import MdlError, MdlSyntaxError, Span
from ..base.limits import limit, limit_hint



def grammar_path() -> Path:
    """Where ``mdl.lark`` is: inside the package in a wheel, at the top of a checkout."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "grammars" / "mdl.lark", here.parent.parent / "grammars" / "mdl.lark"):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError("grammars/mdl.lark is missing from the installation")


@functools.lru_cache(maxsize=1)
def _parser() -> Lark:
    return Lark(
        grammar_path().read_text(encoding="utf-8"),
        parser="lalr",
        lexer="contextual",
        propagate_positions=True,
        maybe_placeholders=False,
    )


def _span(meta, file: str) -> Span:
    if getattr(meta, "empty", False) or not hasattr(meta, "line"):
        return Span(file, 0, 0, 0, 0)
    return Span(file, meta.line, meta.column, meta.end_line, meta.end_column)


def _tok_span(tok: Token, file: str) -> Span:
    return Span(file, tok.line, tok.column, tok.end_line or tok.line, tok.end_column or tok.column + 1)


@v_args(meta=True)
class _ToAst(Transformer):
    """One method per grammar rule; positions come from lark's ``meta``."""

    def __init__(self, file: str):
        super().__init__()
        self.file = file

    def _s(self, meta) -> Span:
        return _span(meta, self.file)

    # -- expressions
    def number(self, meta, c):
        value = float(c[0])
        if not math.isfinite(value):
            text = str(c[0])
            if len(text) > 24:  # the caret shows it; a message of a million digits helps no one
                text = f"{text[:12]}... ({len(text)} characters)"
            raise MdlSyntaxError(f"number {text} is too large to represent", _tok_span(c[0], self.file))
        return ast.Number(value, span=self._s(meta))

    def true(self, meta, c):
        return ast.Bool(True, span=self._s(meta))

    def false(self, meta, c):
        return ast.Bool(False, span=self._s(meta))

    def name(self, meta, c):
        return ast.Name(str(c[0]), span=self._s(meta))

    def call(self, meta, c):
        args = c[1] if len(c) > 1 else ()
        return ast.Call(str(c[0]), args, span=self._s(meta))

    def args(self, meta, c):
        return tuple(c)

    def vector(self, meta, c):
        return ast.Vector(c[0] if c else (), span=self._s(meta))

    def index(self, meta, c):
        return ast.Index(c[0], tuple(c[1:]), span=self._s(meta))

    def slice(self, meta, c):
        return ast.Slice(c[0], c[1], span=self._s(meta))

    def attr(self, meta, c):
        return ast.Attr(c[0], str(c[1]), span=self._s(meta))

    def neg(self, meta, c):
        return ast.Unary("-", c[0], span=self._s(meta))

    def not_(self, meta, c):
        return ast.Unary("not", c[0], span=self._s(meta))

    def cond(self, meta, c):
        return ast.Cond(c[0], c[1], c[2], span=self._s(meta))

    def _bin(op):  # noqa: N805 - a method factory, evaluated in the class body
        def method(self, meta, c):
            return ast.Binary(op, c[0], c[1], span=self._s(meta))

        return method

    add, sub, mul, div, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("^")
    lt, le, gt, ge, eq, ne = _bin("<"), _bin("<="), _bin(">"), _bin(">="), _bin("=="), _bin("!=")
    and_, or_ = _bin("and"), _bin("or")
    del _bin

    # -- statements
    def start(self, meta, c):
        return ast.Module(tuple(c), span=Span(self.file, 1, 1, 1, 1))

    def problem(self, meta, c):
        return ast.Problem(str(c[0]), span=self._s(meta))

    def include(self, meta, c):
        return ast.Include(str(c[0])[1:-1], span=self._s(meta))

    def const_decl(self, meta, c):
        return ast.Const(str(c[0]), c[1], span=self._s(meta))

    def system(self, meta, c):
        return ast.System(str(c[0]), tuple(c[1:]), span=self._s(meta))

    def size(self, meta, c):
        return c[0]

    def state_decl(self, meta, c):
        size = c[1] if len(c) == 3 else None
        return ast.StateDecl(str(c[0]), size, c[-1], span=self._s(meta))

    def input_decl(self, meta, c):
        return ast.InputDecl(str(c[0]), c[1] if len(c) > 1 else None, span=self._s(meta))

    def flow_decl(self, meta, c):
        return ast.Flow(str(c[0]), c[1], False, span=self._s(meta))

    def next_decl(self, meta, c):
        return ast.Flow(str(c[0]), c[1], True, span=self._s(meta))

    def clock_decl(self, meta, c):
        return ast.ClockDecl(str(c[0]), str(c[1]), c[2], span=self._s(meta))

    def family(self, meta, c):
        return tuple(c)

    def family_index(self, meta, c):
        return ast.FamilyIndex(str(c[0]), c[1], c[2], span=self._s(meta))

    def assign(self, meta, c):
        return ast.Assign(str(c[0]), c[1], span=self._s(meta))

    def law(self, meta, c):
        family = c[1] if len(c) > 1 and isinstance(c[1], tuple) else ()
        assigns = tuple(x for x in c[1:] if isinstance(x, ast.Assign))
        return ast.Law(str(c[0]), family, assigns, span=self._s(meta))

    def interrupt(self, meta, c):
        family = next((x for x in c[1:] if isinstance(x, tuple)), ())
        edge = any(isinstance(x, Token) and x.type == "EDGE" for x in c[1:])
        return ast.Interrupt(str(c[0]), family, edge, c[-1], span=self._s(meta))

    def ref(self, meta, c):
        return ast.Ref(str(c[0]), tuple(c[1:]), span=self._s(meta))

    def ref_range(self, meta, c):
        return ast.Slice(c[0], c[1], span=self._s(meta))

    def refs(self, meta, c):
        return tuple(c)

    def pair(self, meta, c):
        return ast.Pair(c[0], c[1], span=self._s(meta))

    def product(self, meta, c):
        return ast.Product(c[0], c[1], span=self._s(meta))

    def mode_decl(self, meta, c):
        return ast.ModeDecl(str(c[0]), c[1], span=self._s(meta))

    def modes_decl(self, meta, c):
        return ast.ModesDecl(tuple(c), span=self._s(meta))

    def named_mode(self, meta, c):
        return ast.NamedMode(str(c[0]), span=self._s(meta))

    def repeat(self, meta, c):
        return ast.Repeat(c[0], tuple(c[1:]), span=self._s(meta))

    def program(self, meta, c):
        return ast.Program(str(c[0]), tuple(c[1:]), span=self._s(meta))

    def cost_key(self, meta, c):
        return str(c[0])

    def cost_item(self, meta, c):
        per = str(c[2]) if len(c) > 2 else None
        return ast.CostItem(c[0], c[1], per, span=self._s(meta))

    def cost(self, meta, c):
        return ast.Cost(tuple(c), span=self._s(meta))

    def setting(self, meta, c):
        value = c[1]
        if isinstance(value, Token):
            value = ast.String(str(value)[1:-1], span=_tok_span(value, self.file))
        return ast.Setting(str(c[0]), value, span=self._s(meta))

    def settings(self, meta, c):
        return ast.Settings(str(c[0]), tuple(c[1:]), span=self._s(meta))

    def grid(self, meta, c):
        return ast.Grid(str(c[0]), tuple(str(r)[1:-1] for r in c[1:]), span=self._s(meta))

    def shape(self, meta, c):
        return ast.Shape(str(c[0]), c[1], span=self._s(meta))

    def obstacle(self, meta, c):
        return ast.Obstacle(str(c[0]), tuple(c[1:]), span=self._s(meta))


# Readable names for the grammar's terminals, used in "expected ..." messages.
_TERMINAL_NAMES = {
    "NAME": "a name",
    "NUMBER": "a number",
    "STRING": "a string",
    "SYSKIND": "'continuous' or 'discrete'",
    "SETTINGS_KIND": "'learn' or 'simulate'",
    "EDGE": "'edge'",
    "$END": "end of file",
}


@functools.lru_cache(maxsize=1)
def _terminal_display() -> dict[str, str]:
    names = dict(_TERMINAL_NAMES)
    for term in _parser().terminals:
        if term.name not in names and term.pattern.type == "str":
            names[term.name] = f"'{term.pattern.value}'"
    return names


def _expected(names) -> str:
    display = _terminal_display()
    shown = sorted({display.get(n, n) for n in names if not n.startswith("__")})
    if not shown:
        return ""
    if len(shown) > 8:
        return ""
    return ", expected " + (shown[0] if len(shown) == 1 else "one of " + ", ".join(shown))


def _describe(tok: Token) -> str:
    if tok.type == "$END":
        return "end of file"
    text = str(tok)
    return f"'{text}'" if len(text) <= 30 else f"'{text[:27]}...'"


def _syntax_error(err: UnexpectedInput, file: str, text: str) -> MdlSyntaxError:
    if isinstance(err, UnexpectedCharacters):
        ch = text[err.pos_in_stream] if err.pos_in_stream < len(text) else ""
        if ch == '"':
            msg = "unterminated string (strings end on the same line)"
        elif ch == "'":
            msg = "unexpected \"'\" (a derivative is written only as `flow x' = ...`)"
        else:
            msg = f"unexpected character {ch!r}"
        span = Span(file, err.line, err.column, err.line, err.column + 1)
        return MdlSyntaxError(msg, span, text)
    if isinstance(err, UnexpectedEOF) or (isinstance(err, UnexpectedToken) and err.token.type == "$END"):
        lines = text.rstrip().split("\n")  # the end of the last line with text on it
        line = len(lines)
        col = len(lines[-1]) + 1
        expected = getattr(err, "expected", None) or getattr(err, "accepts", None) or ()
        span = Span(file, line, col, line, col + 1)
        return MdlSyntaxError("unexpected end of file" + _expected(expected), span, text)
    assert isinstance(err, UnexpectedToken)
    tok = err.token
    span = _tok_span(tok, file)
    if str(tok) == "'":
        return MdlSyntaxError("unexpected \"'\" (a derivative is written only as `flow x' = ...`)", span, text)
    return MdlSyntaxError(f"unexpected {_describe(tok)}{_expected(err.accepts or err.expected)}", span, text)


def _decode(data: bytes, file: str) -> str:
    def at(pos: int) -> Span:
        line = data.count(b"\n", 0, pos) + 1
        start = data.rfind(b"\n", 0, pos) + 1
        col = len(data[start:pos].decode("utf-8", "replace")) + 1
        return Span(file, line, col, line, col + 1)

    shown = data.decode("utf-8", "replace").replace("\x00", " ")  # for the source line only
    if b"\x00" in data:
        raise MdlSyntaxError("this is a binary file, not MDL text (NUL byte)", at(data.index(b"\x00")), shown)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise MdlSyntaxError(f"invalid UTF-8 byte 0x{data[err.start]:02x}", at(err.start), shown) from None


def parse(text: str | bytes, file: str = "<string>") -> ast.Module:
    """Parse MDL text into a syntax tree.

    Parameters
    ----------
    text : str or bytes
        The source; bytes must be UTF-8.
    file : str
        The name used in diagnostics.

    Raises
    ------
    MdlSyntaxError
        With the span of the first offending token.
    """
    size = limit("source_bytes")
    if isinstance(text, bytes):
        if len(text) > size:
            raise MdlSyntaxError(f"file is larger than {size} bytes; {limit_hint('source_bytes')}",
                                 Span(file, 0, 0, 0, 0))
        text = _decode(text, file)
    if len(text) > size:
        raise MdlSyntaxError(f"file is larger than {size} bytes; {limit_hint('source_bytes')}", Span(file, 0, 0, 0, 0))
    if text.startswith("\ufeff"):
        text = text[1:]
    _check_tokens(text, file)
    try:
        tree = _parser().parse(text)
        _check_depth(tree, file, text)
        module = _ToAst(file).transform(tree)
    except UnexpectedInput as err:
        raise _syntax_error(err, file, text) from None
    except VisitError as err:
        if isinstance(err.orig_exc, MdlError):
            raise err.orig_exc.with_source(text) from None
        raise
    except RecursionError:
        raise MdlSyntaxError("expression nested too deeply", Span(file, 1, 1, 1, 2), text) from None
    from .comments import attach

    module = attach(module, _scan_comments(text), text)
    return ast.Module(module.items, module.footer, text, span=module.span)


# A token, as the lexer would cut it, or a comment (not counted); only the count matters.
_TOKEN = re.compile(r'//[^\n]*|"[^"\n]*"|[0-9]+(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?|\w+|[^\s\w]')


def _check_tokens(text: str, file: str) -> None:
    """Refuse a file of more tokens than the limit before the parser sees it: a
    10^6-element literal would otherwise take minutes to parse before being refused."""
    most = limit("tokens")
    if len(text) <= most:  # fewer characters than the limit: fewer tokens too
        return
    count = 0
    for m in _TOKEN.finditer(text):
        if not m.group().startswith("//"):
            count += 1
            if count > most:
                line = text.count("\n", 0, m.start()) + 1
                col = m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1
                raise MdlSyntaxError(f"more than {most} tokens in one file (a huge literal?); {limit_hint('tokens')}",
                                     Span(file, line, col, line, col + len(m.group())), text)


def _check_depth(tree, file: str, text: str) -> None:
    """Refuse trees nested deeper than the limit, found without recursion; the error
    points at the start of the outermost expression of the statement."""
    most = limit("nesting")
    stack = [(tree, 1, tree)]
    while stack:
        node, depth, top = stack.pop()
        if depth > most:
            meta = top.meta
            span = Span(file, getattr(meta, "line", 1), getattr(meta, "column", 1),
                        getattr(meta, "line", 1), getattr(meta, "column", 1) + 1)
            raise MdlSyntaxError(f"expression nested too deeply (more than {most} levels); {limit_hint('nesting')}",
                                 span, text)
        for c in node.children:
            if hasattr(c, "children"):
                stack.append((c, depth + 1, c if depth <= 2 and depth + 1 == 3 else top))


def _scan_comments(text: str) -> list[tuple[int, int, str]]:
    """(line, column, text) of every ``//`` comment outside a string.

    A plain scan rather than a lexer callback: the parser is cached and shared, and a
    callback would have to carry per-parse state.
    """
    found = []
    # Lines are counted at "\n" only, as the lexer counts them.
    for lineno, line in enumerate(text.split("\n"), start=1):
        in_string = False
        for col, ch in enumerate(line):
            if ch == '"':
                in_string = not in_string
            elif not in_string and line.startswith("//", col):
                found.append((lineno, col + 1, line[col:].rstrip()))
                break
    return found


def parse_file(path: str | Path) -> ast.Module:
    """Read and parse one file; OS errors become :class:`MdlError`."""
    p = Path(path)
    size = limit("source_bytes")
    try:
        # Read at most one byte past the limit: a 10 GB file (or a device) is not loaded whole.
        with p.open("rb") as fh:
            data = fh.read(size + 1)
    except OSError as err:
        raise MdlError(f"cannot read {path}: {err.strerror or err}", Span(str(path), 0, 0, 0, 0)) from None
    return parse(data, str(path))


__all__ = ["parse", "parse_file", "grammar_path"]
