"""One analysis of a document: what ``mdl check`` says of it, and the index of its names.

Every answer of the server is made from an analysis (navigate.py, complete.py, edits.py,
tokens.py, lenses.py); nothing here imports pygls, so they can be tested on text alone.
The files it shows are those ``mdl check`` reads: the document, and the includes the
loader's rule accepts (``resolve_include``: a regular file whose real name, links
followed, ends in ``.mdl``).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

from lsprotocol import types

from ..base.errors import CheckError, Span
from ..base.limits import limit
from ..lang import ast
from ..lang.loader import resolve_include
from ..model.diagnose import Diagnosis, diagnose
from .convert import UTF16, diagnostic, file_of, to_column, to_range, uri_of, usable
from .symbols import Index, Occurrence, build, builtin

# The checker's rounds at each change, past which the errors found so far are shown (a
# note says so; mdl check finds them all): a 66 kB file of a hundred errors took 11 s.
DIAGNOSE_SECONDS = 1.5
_WORD = re.compile(r"[A-Za-z_]\w*")


@dataclass(frozen=True)
class Analysis:
    """One version of a document: what ``mdl check`` says of it and its names.

    ``encoding`` is the position encoding agreed with the client (convert.py);
    ``version`` the document's version analysed (None: read from disk).
    """

    file: str
    uri: str
    text: str
    diagnosis: Diagnosis
    index: Index
    sources: dict[str, str]
    encoding: str = UTF16
    version: int | None = None

    @functools.cached_property
    def lines(self) -> list[str]:
        return self.text.split("\n")

    def uri_of(self, file: str) -> str:
        """The URI of a file the analysis names: the document's own for its file."""
        return self.uri if file == self.file else uri_of(file)

    def range(self, span: Span) -> types.Range:
        return to_range(span, self.sources.get(span.file), self.encoding)

    def location(self, span: Span) -> types.Location:
        return types.Location(uri=self.uri_of(span.file), range=self.range(span))

    def column(self, pos: types.Position) -> tuple[int, int]:
        """A protocol position of the document as mdl's 1-based (line, column)."""
        return to_column(self.lines, pos, self.encoding)

    def occurrence(self, pos: types.Position) -> Occurrence | None:
        """The name under the cursor: from the index, or, in a statement that did not parse,
        a word that names a declaration or a built-in (outside comments and strings)."""
        line, col = self.column(pos)
        found = self.index.at(self.file, line, col)
        if found is not None or not 1 <= line <= len(self.lines):
            return found
        text = self.lines[line - 1]
        for m in _WORD.finditer(text):
            if m.start() < col <= m.end() + 1 and not in_comment_or_string(text, m.start()):
                name = m.group()
                if name in self.index.declarations or builtin(name):
                    return Occurrence(Span(self.file, line, m.start() + 1, line, m.end() + 1), name, name, "use")
        return None


def in_comment_or_string(line: str, k: int) -> bool:
    """Whether offset ``k`` of one line is inside a ``//`` comment or a string."""
    quoted = False
    for i, c in enumerate(line[:k]):
        if c == '"':
            quoted = not quoted
        elif c == "/" and not quoted and line[i + 1:i + 2] == "/":
            return True
    return quoted


def analyse(text: str, file: str, uri: str | None = None, encoding: str = UTF16, version: int | None = None,
            seconds: float | None = DIAGNOSE_SECONDS) -> Analysis:
    """Diagnose ``text`` (the document ``file``) and index its names and its includes'."""
    text = text.replace("\r\n", "\n")
    found = diagnose(text, file=file, seconds=seconds)
    loaded = found.parsed
    sources = dict(loaded.sources) if loaded is not None else {}
    sources[file] = found.source
    index = build(loaded.items if loaded is not None else (), sources)
    return Analysis(file, uri or uri_of(file), found.source, found, index, sources, encoding, version)


def diagnostics(a: Analysis) -> list[types.Diagnostic]:
    return [diagnostic(d, a.sources, a.encoding, a.uri_of) for d in a.diagnosis.diagnostics]


def folder(a: Analysis) -> Path:
    """The folder the document's includes are relative to (the loader's: its own, else the
    current directory)."""
    path = Path(a.file)
    return path.parent if path.is_absolute() else Path.cwd()


def includes(a: Analysis) -> list[tuple[Span, Path]]:
    """(span of the quoted path, the file) of each include of the document that ``mdl check``
    would read (the loader's rule, ``resolve_include``)."""
    loaded = a.diagnosis.parsed
    if loaded is None:
        return []
    out = []
    base = folder(a)
    for item in loaded.module.items:
        if isinstance(item, ast.Include) and 0 < item.span.line <= len(a.lines):
            try:
                target = resolve_include(item.path, base)
            except CheckError:
                continue
            start = a.lines[item.span.line - 1].find('"', item.span.column - 1)
            if start >= 0:
                out.append((Span(a.file, item.span.line, start + 1, item.span.line, start + len(item.path) + 3),
                            target))
    return out


def read_unopened(uri: str) -> str:
    """A document the client asks about without having opened it: as it is on disk when
    ``mdl check`` would read it as an include (a regular ``.mdl`` file by its real name, links
    followed: never a FIFO, a device or another kind of file); else nothing."""
    path = file_of(uri)
    if not path.startswith("/") or not usable(path):
        return ""
    try:
        target = resolve_include(path, Path("/"))
        with target.open("rb") as fh:  # no more than the parser takes (it refuses the rest)
            return fh.read(limit("source_bytes") + 1).decode("utf-8", "replace")
    except (CheckError, OSError):
        return ""


__all__ = ["Analysis", "DIAGNOSE_SECONDS", "analyse", "diagnostics", "folder", "in_comment_or_string", "includes",
           "read_unopened"]
