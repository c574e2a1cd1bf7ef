"""Every syntax error of a file in one pass: the parser resynchronised at statement boundaries.

Every MDL statement starts with a keyword, so a file is a run of statements that can be
cut apart without parsing.  On an error the statement holding it is blanked out (spaces,
newlines kept, so every later position stays where it was) and the rest parsed again:
each error is the parser's own message, and the statements that parse are kept for the
checker, the outline and the editor's lookups.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..base.errors import LimitError, MdlSyntaxError, Span
from . import ast
from .parser import parse
from .words import STATEMENTS

# Words that start a statement (the `item` rule of grammars/mdl.lark).
STATEMENT_KEYWORDS = frozenset(STATEMENTS)
# What a blanked statement declared: its name disappears, and errors about it would be echoes.
DECLARES = re.compile(r"\b(?:law|interrupt|mode|program|const|let|grid|obstacle|state|input|clock)\s+([A-Za-z_]\w*)")
_WORD = re.compile(r'//[^\n]*|"[^"\n]*"|[A-Za-z_]\w*|[(\[{]|[)\]}]')
MAX_ERRORS = 100  # a file of garbage stops being read here


@dataclass(frozen=True)
class Recovered:
    """What could be parsed of a file, and every syntax error found on the way.

    Attributes
    ----------
    module : Module or None
        The statements that parse (``None``: nothing could be read, e.g. a binary file).
    errors : tuple of MdlSyntaxError
        In the order of the file.
    lost : frozenset of str
        Names declared by the statements left out.
    text : str
        The source with the statements left out blanked.
    left_out : tuple of (str, int, int)
        Each statement left out: its text and its first and last offset in ``text``.
    """

    module: ast.Module | None
    errors: tuple[MdlSyntaxError, ...]
    lost: frozenset[str]
    text: str
    left_out: tuple[tuple[str, int, int], ...] = ()


def statement_starts(text: str) -> list[int]:
    """Offsets where a statement starts: a statement keyword outside brackets, or at the
    start of a line (an unclosed bracket then does not swallow the rest of the file)."""
    starts, depth = [], 0
    for m in _WORD.finditer(text):
        word = m.group()
        if word in "([{":
            depth += 1
        elif word in ")]}":
            depth = max(0, depth - 1)
        elif word in STATEMENT_KEYWORDS:
            at_line_start = m.start() == 0 or text[m.start() - 1] == "\n"
            key = text[m.end():m.end() + 40].lstrip().startswith(":")  # `mode: 1` in a cost block
            if (depth == 0 or at_line_start) and not key:
                starts.append(m.start())
                depth = 0
    return starts


def offset(text: str, line: int, column: int) -> int:
    """The offset of a 1-based (line, column) of ``text``, lines ending at ``\\n``."""
    pos = 0
    for _ in range(line - 1):
        nl = text.find("\n", pos)
        if nl < 0:
            return len(text)
        pos = nl + 1
    return min(len(text), pos + column - 1)


def _blank(text: str, lo: int, hi: int) -> str:
    return text[:lo] + re.sub(r"[^\n]", " ", text[lo:hi]) + text[hi:]


def parse_recovering(text: str, file: str = "<string>") -> Recovered:
    """Parse ``text``, leaving out each statement with a syntax error; see ``Recovered``.

    The whole file first (one parse when it is right); else each statement alone (at its
    column, its lines then counted from its first line), then the file without the
    statements that failed.
    """
    # As the parser reads it, so that offsets and the parser's positions agree.
    text = text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")
    try:
        return Recovered(parse(text, file), (), frozenset(), text)
    except MdlSyntaxError as err:
        first = err
    if first.span is None or first.span.line <= 0 or "\x00" in text or isinstance(first, LimitError):
        return Recovered(None, (first.with_source(text),), frozenset(), text)
    starts = statement_starts(text)
    if not starts or starts[0] > 0 and text[:starts[0]].strip() and not _only_comments(text[:starts[0]]):
        starts = [0] + starts
    bounds = list(zip(starts, starts[1:] + [len(text)]))
    at_first = offset(text, first.span.line, first.span.column)
    k = next((i for i, (lo, hi) in enumerate(bounds) if lo <= at_first < hi), len(bounds) - 1)
    # The parser read the statements before the error's: they parse, but for the one or
    # two before it, where a keyword read as a name can have run on into the next.
    found = _statements(text, file, first, bounds, max(0, k - 2))
    if found.module is None and k > 2:
        found = _statements(text, file, first, bounds, 0)
    return found


def _statements(text: str, file: str, first: MdlSyntaxError, bounds, skip: int) -> Recovered:
    """Each statement from ``bounds[skip]`` on parsed alone, then the file without the failed."""
    errors: list[MdlSyntaxError] = []
    lost: set[str] = set()
    left_out: list[tuple[str, int, int]] = []
    current = text
    at_first = offset(text, first.span.line, first.span.column)
    for lo, hi in bounds[skip:]:
        if len(errors) >= MAX_ERRORS:
            current = _blank(current, lo, len(text))
            break
        # The statement alone, at its column; its lines are counted from its first.
        line = text.count("\n", 0, lo)
        column = lo - (text.rfind("\n", 0, lo) + 1)
        try:
            parse(" " * column + text[lo:hi], file)
        except MdlSyntaxError as caught:
            if not errors and lo <= at_first <= hi:
                err = first  # the file's own first error, as mdl.check reports it
            else:
                err = caught
                sp = err.span
                err.span = Span(sp.file, sp.line + line, sp.column, sp.end_line + line, sp.end_column)
            err.source = text
            errors.append(_in_statement(err, hi < len(text)))
            lost.update(DECLARES.findall(text[lo:hi]))
            left_out.append((text[lo:hi], lo, hi))
            current = _blank(current, lo, hi)
    try:
        module = parse(current, file)
    except MdlSyntaxError as err:  # the statements parse alone but not together
        return Recovered(None, _ordered(errors or [err.with_source(text)]), frozenset(lost), current)
    if not errors:  # the file fails but no statement alone does: report the file's error
        return Recovered(None, (first.with_source(text),), frozenset(lost), current)
    return Recovered(module, _ordered(errors), frozenset(lost), current, tuple(left_out))


def _only_comments(text: str) -> bool:
    return all(not line.strip() or line.strip().startswith("//") for line in text.split("\n"))


def _in_statement(err: MdlSyntaxError, more: bool) -> MdlSyntaxError:
    """The end of one statement is not the end of the file."""
    if more and err.message.startswith("unexpected end of file"):
        err.message = "incomplete statement" + err.message.removeprefix("unexpected end of file")
    return err


def _ordered(errors: list[MdlSyntaxError]) -> tuple[MdlSyntaxError, ...]:
    return tuple(sorted(errors, key=lambda e: (e.span.line, e.span.column) if e.span else (0, 0)))


__all__ = ["Recovered", "STATEMENT_KEYWORDS", "parse_recovering", "statement_starts", "offset"]
