"""Source spans, the one error hierarchy of mdl, and the exit codes of the command."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from .shown import printable


class ExitCode(enum.IntEnum):
    """Exit codes of the ``mdl`` command (documented in docs/commands.md)."""

    OK = 0
    BAD_INPUT = 1
    USAGE = 2
    RUNTIME = 3
    INTERRUPTED = 130


@dataclass(frozen=True)
class Span:
    """A region of a source file: 1-based line and column, end exclusive."""

    file: str
    line: int
    column: int
    end_line: int
    end_column: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


NO_SPAN = Span("<generated>", 0, 0, 0, 0)
SHOWN_WIDTH = 120  # characters of a long source line shown under a diagnostic


class MdlError(Exception):
    """Base of every error mdl reports to a user.

    Parameters
    ----------
    message : str
        One line, lower case, no trailing period.
    span : Span, optional
        Where in the source the problem is.
    source : str, optional
        The text of ``span.file``, to print the offending line with a caret.
    related : tuple of (str, Span), optional
        Other places the message speaks of (a declaration), for an editor.
    """

    exit_code = ExitCode.BAD_INPUT

    def __init__(self, message: str, span: Span | None = None, source: str | None = None,
                 related: tuple[tuple[str, Span], ...] = ()):
        super().__init__(message)
        self.message = message
        self.span = span
        self.source = source
        self.related = related  # other places the message speaks of, with words (an editor shows them)

    def with_source(self, source: str) -> "MdlError":
        if self.source is None:
            self.source = source
        return self

    def render(self) -> str:
        """``file:line:col: error: message``, then the source line and a caret: a file's
        name and the message as a terminal can show them (``shown.printable``: a newline
        or an escape sequence in a name is written, not obeyed)."""
        span = self.span
        message = printable(self.message)
        if span is None or span.line <= 0:
            where = f"{printable(span.file)}: " if span is not None and span.file != NO_SPAN.file else ""
            return f"{where}error: {message}"
        head = f"{printable(span.file)}:{span.line}:{span.column}: error: {message}"
        if self.source is None:
            return head
        lines = self.source.split("\n")  # as the lexer counts lines
        if not 1 <= span.line <= len(lines):
            return head
        text = lines[span.line - 1].rstrip("\r").expandtabs(1)
        width = 1
        if span.end_line == span.line and span.end_column > span.column:
            width = span.end_column - span.column
        col = span.column
        if len(text) > SHOWN_WIDTH:
            # A window of the line around the caret: a 2 MB line is not echoed whole.
            start = max(0, min(col - 1 - SHOWN_WIDTH // 2, len(text) - SHOWN_WIDTH))
            left = "..." if start > 0 else ""
            right = "..." if start + SHOWN_WIDTH < len(text) else ""
            text = left + text[start:start + SHOWN_WIDTH] + right
            col = col - start + len(left)
            width = min(width, SHOWN_WIDTH)
        caret = " " * (col - 1) + "^" * max(1, min(width, len(text) - col + 1))
        if not text.isprintable():  # each such character shown as one, so the caret stays under its place
            text = "".join(c if c.isprintable() else "\ufffd" for c in text)
        return f"{head}\n    {text}\n    {caret}"

    def __str__(self) -> str:
        return self.render()


@dataclass(frozen=True)
class Diagnostic:
    """One error or warning at its span; ``related`` are other places it names, with words."""

    severity: str  # "error" | "warning"
    message: str
    span: Span
    source: str | None = None
    related: tuple[tuple[str, Span], ...] = ()
    # The whole diagnostic where it really is, when it is shown elsewhere (an included
    # file's error at the include line): what the command line prints.
    detail: str | None = None
    code: str = ""  # what kind of problem it is, for an editor (mdl/model/diagnose.py)

    def render(self) -> str:
        """``file:line:col: error: message`` (or ``warning:``), the source line and a caret."""
        text = MdlError(self.message, self.span, self.source).render()
        if self.severity == "warning":
            # "file:line:col: error: ...", "file: error: ..." (no line) or "error: ..." (no file)
            text = "warning: " + text[7:] if text.startswith("error: ") else text.replace(": error: ", ": warning: ", 1)
        return text


class MdlSyntaxError(MdlError):
    """The text does not follow the grammar."""


class LimitError(MdlSyntaxError):
    """The text is past a size limit (MDL_MAX_*): refused whole, before it is parsed."""


class CheckError(MdlError):
    """The text parses but does not describe a valid problem."""


class MdlRuntimeError(MdlError):
    """A run, exploration or learning step failed or could not complete."""

    exit_code = ExitCode.RUNTIME


class UsageError(MdlError):
    """A request that does not fit the problem: a program it does not have, none chosen
    among several, an argument out of range (the command line's usage error, exit 2)."""

    exit_code = ExitCode.USAGE
