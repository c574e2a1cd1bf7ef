"""Text to syntax tree: the parser of grammars/mdl.lark and its one error boundary.

The grammar lives in its own file (grammars/mdl.lark, package data of a wheel); the
transformer to mdl's syntax tree in transform.py.  Every failure of lark (and of the
transformer, wrapped by lark as ``VisitError``) is translated here, once, into an
``MdlSyntaxError`` with a position, the source line and a caret.
"""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path

import lark
from lark import Lark, Token
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken, VisitError

from ..base import caches
from ..base.errors import LimitError, MdlError, MdlSyntaxError, Span
from ..base.limits import limit, limit_hint
from . import ast
from .transform import ToAst, tok_span
from .words import STATEMENTS


def grammar_path() -> Path:
    """Where ``mdl.lark`` is: inside the package in a wheel, at the top of a checkout."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "grammars" / "mdl.lark", here.parent.parent / "grammars" / "mdl.lark"):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError("grammars/mdl.lark is missing from the installation")


def _tables_folder() -> Path:
    return Path(__file__).resolve().parent / "__pycache__"


def _tables_file() -> str | bool:
    """Where lark keeps the parse tables it builds from the grammar (a fifth of a second
    at every start otherwise): beside the package's bytecode, as Python keeps its own, and
    nowhere else (the tables are a pickle: a folder others can write would run their code,
    base/caches.py); False (no cache) where that folder cannot be written or trusted.
    lark stores the grammar's hash with the tables and builds them again if it changed."""
    folder = _tables_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    if not os.access(folder, os.W_OK) or caches.folder_problem(folder):
        return False
    return str(folder / f"mdl-grammar.lark-{lark.__version__}.tables")


@functools.lru_cache(maxsize=1)
def lark_parser() -> Lark:
    """The LALR parser of grammars/mdl.lark, built once (its tables cached on disk)."""
    return Lark(
        grammar_path().read_text(encoding="utf-8"),
        parser="lalr",
        lexer="contextual",
        propagate_positions=True,
        maybe_placeholders=False,
        cache=_tables_file(),
    )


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
    for term in lark_parser().terminals:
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
        empty = _EMPTY_LAW.search(text.rstrip())
        if empty:
            return MdlSyntaxError(_empty_law(empty), _law_span(empty, text, file), text)
        return MdlSyntaxError("unexpected end of file" + _expected(expected), span, text)
    assert isinstance(err, UnexpectedToken)
    tok = err.token
    span = tok_span(tok, file)
    if str(tok) == "'":
        return MdlSyntaxError("unexpected \"'\" (a derivative is written only as `flow x' = ...`)", span, text)
    hint = _newcomer_hint(err, text, file)
    if hint is not None:
        return hint
    return MdlSyntaxError(f"unexpected {_describe(tok)}{_expected(err.accepts or err.expected)}", span, text)


# `law coast:` with nothing after the colon, at the end of the text or before the next
# statement (whose keyword the lexer then reads as the name of an input).
_EMPTY_LAW = re.compile(r"\blaw\s+([A-Za-z_]\w*)\s*(\[[^\]]*\])?\s*:\s*$")
_STATEMENT_WORDS = STATEMENTS


def _empty_law(m: re.Match) -> str:
    return f"law '{m.group(1)}' assigns no input: write `law {m.group(1)}: u = ...`, one assignment per input"


def _newcomer_hint(err: UnexpectedToken, text: str, file: str) -> MdlSyntaxError | None:
    """Friendlier words for the mistakes people coming from other languages make."""
    tok = err.token
    pos = tok.start_pos if tok.start_pos is not None else -1
    if str(tok) == "*" and pos > 0 and text[pos - 1] == "*":
        span = Span(file, tok.line, tok.column - 1, tok.line, tok.column + 1)
        return MdlSyntaxError("'**' is not an operator: power is written `^`, as in x^2", span, text)
    if str(tok) == "=" and tok.type != "$END":
        words = text[:pos].split()
        if len(words) >= 2 and words[-2] == "flow":  # `flow x = u`: the derivative's ' forgotten
            return MdlSyntaxError(f"a flow gives a derivative: write `flow {words[-1]}' = ...` (in a discrete "
                                  f"system, `next {words[-1]} = ...`)", tok_span(tok, file), text)
        return MdlSyntaxError("unexpected '=': to compare, use `==` (`=` only gives a value, as in const, law "
                              "and state)", tok_span(tok, file), text)
    if tok.type == "NAME" and pos > 0:
        before = text[:pos].rstrip()
        words = before.split()
        if words and words[-1] in _STATEMENT_WORDS:
            m = _EMPTY_LAW.search(before[:len(before) - len(words[-1])].rstrip())
            if m:
                return MdlSyntaxError(_empty_law(m), _law_span(m, text, file), text)
    return None


def _law_span(m: re.Match, text: str, file: str) -> Span:
    """The keyword of the law an ``_EMPTY_LAW`` match found: where the statement is."""
    line = text.count("\n", 0, m.start()) + 1
    col = m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1
    return Span(file, line, col, line, col + 3)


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
    if "\r" in text:
        # Line ends as Windows (CR LF) and old Macs (CR alone) write them: a lone CR is a
        # line end too, or a // comment would run to the end of the file.
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    _check_tokens(text, file)
    try:
        tree = lark_parser().parse(text)
        _check_depth(tree, file, text)
        module = ToAst(file).transform(tree)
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
                raise LimitError(f"more than {most} tokens in one file (a huge literal?); {limit_hint('tokens')}",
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
    where = Span(str(path), 0, 0, 0, 0)
    try:
        # Only a regular file: a FIFO would block the read forever, a device never end.
        if p.exists() and not p.is_file():
            raise MdlError(f"cannot read {path}: not a regular file", where)
        # Read at most one byte past the limit: a 10 GB file is not loaded whole.
        with p.open("rb") as fh:
            data = fh.read(size + 1)
    except (OSError, RuntimeError) as err:  # RuntimeError: a symlink loop (Python < 3.13)
        raise MdlError(f"cannot read {path}: {getattr(err, 'strerror', None) or err}", where) from None
    return parse(data, str(path))


__all__ = ["grammar_path", "lark_parser", "parse", "parse_file"]
