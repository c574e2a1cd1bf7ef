"""mdl's spans as the protocol's ranges, and files as URIs.

mdl counts 1-based lines and columns in characters; the protocol 0-based lines and
UTF-16 code units (its default encoding, which every client supports), so a column past
a character outside the Basic Multilingual Plane counts two.
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import unquote, urlparse

from lsprotocol import types

from ..base.errors import Diagnostic, Span

SOURCE = "mdl"


def _units(line: str, column: int) -> int:
    """UTF-16 code units of the first ``column - 1`` characters of ``line``."""
    head = line[:max(0, column - 1)]
    return len(head.encode("utf-16-le")) // 2 + max(0, column - 1 - len(head))


def position(lines: list[str], line: int, column: int) -> types.Position:
    text = lines[line - 1] if 1 <= line <= len(lines) else ""
    return types.Position(line=max(0, line - 1), character=_units(text, column))


def to_range(span: Span, source: str | None) -> types.Range:
    """The range of a span in its file's text (``source``)."""
    lines = (source or "").split("\n")
    if span.line <= 0:
        return types.Range(types.Position(line=0, character=0), types.Position(line=0, character=1))
    start = position(lines, span.line, span.column)
    end = position(lines, span.end_line or span.line, span.end_column or span.column + 1)
    if (end.line, end.character) <= (start.line, start.character):
        end = types.Position(line=start.line, character=start.character + 1)
    return types.Range(start, end)


def to_column(lines: list[str], pos: types.Position) -> tuple[int, int]:
    """A protocol position as mdl's 1-based (line, column) in characters."""
    text = lines[pos.line] if 0 <= pos.line < len(lines) else ""
    units, col = 0, 0
    while col < len(text) and units < pos.character:
        units += 2 if ord(text[col]) > 0xFFFF else 1
        col += 1
    return pos.line + 1, col + 1


def uri_of(file: str) -> str:
    return Path(file).resolve().as_uri() if file and not file.startswith("<") else file


def file_of(uri: str) -> str:
    """The path a ``file:`` URI names (other schemes: the URI itself, a name only)."""
    parsed = urlparse(uri)
    return unquote(parsed.path) if parsed.scheme == "file" else uri


def diagnostic(d: Diagnostic, sources: dict[str, str]) -> types.Diagnostic:
    """One of mdl's diagnostics as the protocol's, its other places as related information."""
    related = [types.DiagnosticRelatedInformation(
        location=types.Location(uri=uri_of(span.file), range=to_range(span, sources.get(span.file))), message=text)
        for text, span in d.related if span.line > 0]
    severity = types.DiagnosticSeverity.Error if d.severity == "error" else types.DiagnosticSeverity.Warning
    return types.Diagnostic(range=to_range(d.span, d.source), message=d.message, severity=severity, source=SOURCE,
                            related_information=related or None)


__all__ = ["diagnostic", "file_of", "position", "to_column", "to_range", "uri_of"]
