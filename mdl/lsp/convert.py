"""mdl's spans as the protocol's ranges, and files as URIs.

mdl counts 1-based lines and columns in characters; the protocol 0-based lines and columns
in the code units of the encoding the client and the server agreed on at ``initialize``:
UTF-16 (the default, which every client supports: a character outside the Basic
Multilingual Plane counts two), UTF-8 (bytes: Neovim 0.11 offers it first) or UTF-32
(characters: Emacs's eglot offers it first).  Every conversion takes that encoding.
"""

from __future__ import annotations

import os
from pathlib import Path
from urllib.parse import unquote, urlparse

from lsprotocol import types

from ..base.errors import Diagnostic, Span

SOURCE = "mdl"
UTF8, UTF16, UTF32 = "utf-8", "utf-16", "utf-32"
# Longer names than these are refused by the system (ENAMETOOLONG): not files to look at.
_NAME_BYTES, _PATH_BYTES = 255, 4000


def units(text: str, encoding: str = UTF16) -> int:
    """The length of ``text`` in code units of ``encoding``."""
    if encoding == UTF32 or text.isascii():
        return len(text)
    if encoding == UTF8:
        return len(text.encode("utf-8", "surrogatepass"))
    return len(text) + sum(1 for c in text if ord(c) > 0xFFFF)


def position(lines: list[str], line: int, column: int, encoding: str = UTF16) -> types.Position:
    """The position of mdl's 1-based (line, column) in ``lines``."""
    text = lines[line - 1] if 1 <= line <= len(lines) else ""
    k = max(0, column - 1)
    return types.Position(line=max(0, line - 1), character=units(text[:k], encoding) + max(0, k - len(text)))


def to_range(span: Span, source: str | None, encoding: str = UTF16) -> types.Range:
    """The range of a span in its file's text (``source``)."""
    lines = (source or "").split("\n")
    if span.line <= 0:
        return types.Range(types.Position(line=0, character=0), types.Position(line=0, character=1))
    start = position(lines, span.line, span.column, encoding)
    end = position(lines, span.end_line or span.line, span.end_column or span.column + 1, encoding)
    if (end.line, end.character) <= (start.line, start.character):
        end = types.Position(line=start.line, character=start.character + 1)
    return types.Range(start, end)


def column_of(text: str, character: int, encoding: str = UTF16) -> int:
    """The 0-based character index of a protocol column in one line (past its end: the end;
    inside a character's code units: that character)."""
    if encoding == UTF32 or text.isascii():
        return min(len(text), max(0, character))
    count = 0
    for k, c in enumerate(text):
        if count >= character:
            return k
        count += (len(c.encode("utf-8", "surrogatepass")) if encoding == UTF8 else 1 + (ord(c) > 0xFFFF))
    return len(text)


def to_column(lines: list[str], pos: types.Position, encoding: str = UTF16) -> tuple[int, int]:
    """A protocol position as mdl's 1-based (line, column) in characters."""
    text = lines[pos.line] if 0 <= pos.line < len(lines) else ""
    return pos.line + 1, column_of(text, pos.character, encoding) + 1


def usable(path: str) -> bool:
    """Whether ``path`` can name a file at all: no NUL byte, no name longer than the system
    takes (such a URI is a name only, never looked up)."""
    try:
        data = os.fsencode(path)
    except UnicodeError:
        return False
    return b"\x00" not in data and len(data) <= _PATH_BYTES and all(len(p) <= _NAME_BYTES for p in data.split(b"/"))


def uri_of(file: str) -> str:
    """The URI of a file mdl names (a name that is no path, such as ``<stdin>``: itself)."""
    if not file or file.startswith("<") or not usable(file):
        return file
    return Path(file).resolve().as_uri() if Path(file).is_absolute() else file


def file_of(uri: str) -> str:
    """The path a ``file:`` URI names; for any other URI, or one that cannot name a file (a
    NUL byte, a name too long), a name that is not a path: ``<`` the URI ``>``, cut short."""
    parsed = urlparse(uri)
    if parsed.scheme == "file":
        path = unquote(parsed.path)
        if path.startswith("/") and usable(path):
            return path
    return f"<{uri[:100]}>"


def diagnostic(d: Diagnostic, sources: dict[str, str], encoding: str = UTF16, uri=uri_of) -> types.Diagnostic:
    """One of mdl's diagnostics as the protocol's, its other places as related information
    (``uri``: a file's URI, the document's own for its file)."""
    related = [types.DiagnosticRelatedInformation(
        location=types.Location(uri=uri(span.file), range=to_range(span, sources.get(span.file), encoding)),
        message=text) for text, span in d.related if span.line > 0]
    severity = types.DiagnosticSeverity.Error if d.severity == "error" else types.DiagnosticSeverity.Warning
    return types.Diagnostic(range=to_range(d.span, d.source, encoding), message=d.message, severity=severity,
                            source=SOURCE, code=d.code or None, related_information=related or None)


__all__ = ["UTF16", "UTF32", "UTF8", "column_of", "diagnostic", "file_of", "position", "to_column", "to_range",
           "units", "uri_of", "usable"]
