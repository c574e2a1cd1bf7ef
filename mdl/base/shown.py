"""Names, paths and other user strings as each output can carry them.

A file name may hold any byte but ``/`` and NUL: a newline, an escape sequence for the
terminal, a quote, a ``<``.  Printed as it is, such a name starts a second graph in DOT
text, makes GraphML text that is not XML, moves the cursor of a terminal, or ends an MDL
comment and starts a statement.  So every output that shows a user string shows it
through one of these: ``printable`` for a terminal, a log or a comment line, ``xml`` for
XML text and attributes (JSON is escaped by ``json.dumps`` itself, MDL strings by
``lang`` refusing what they cannot hold, DOT strings in learn/graph.py on top of
``printable``, picture titles in plot/style.py).
"""

from __future__ import annotations


def _escaped(ch: str) -> str:
    code = ord(ch)
    if 0xDC80 <= code <= 0xDCFF:  # a byte of a name that is not UTF-8 (surrogateescape)
        return f"\\x{code - 0xDC00:02x}"
    return ch.encode("unicode_escape").decode("ascii")  # \n, \x1b, \u202e, \U000e0001


def printable(text: str, *, surrogates: bool = True) -> str:
    """``text`` with every character that does not print as itself written as Python
    writes it in a literal: control characters (``\\n``, ``\\x1b``), line and paragraph
    separators, bidirectional controls (``\\u202e``), unassigned code points.

    ``surrogates``: keep the surrogates that stand for the bytes of a name that is not
    UTF-8 (the command line's streams give them back as bytes or escape them); False
    writes them as ``\\xff``, for files that must be UTF-8 (DOT, GraphML, MDL text)."""
    if text.isprintable() and (surrogates or text.isascii()):
        return text  # the common case, at C speed
    out = []
    for ch in text:
        if ch.isprintable():
            out.append(ch)
        elif surrogates and 0xD800 <= ord(ch) <= 0xDFFF:
            out.append(ch)
        else:
            out.append(_escaped(ch))
    return "".join(out)


def xml(text: str, attribute: bool = False) -> str:
    """``text`` as XML 1.0 character data (or a quoted attribute value): ``& < >`` (and
    the quotes) escaped, and the characters XML cannot hold at all, even as references
    (control characters, lone surrogates), written as ``printable`` writes them."""
    # Imported here: xml.sax.saxutils pulls in urllib.request (and ssl, http, email), a
    # quarter of the imports of ``mdl check``, for the graph commands only.
    from xml.sax.saxutils import escape, quoteattr

    text = printable(text, surrogates=False)
    return quoteattr(text) if attribute else escape(text)


def shortened(text: str, most: int = 60) -> str:
    """``printable`` text of at most about ``most`` characters: a value of 5000 digits in
    a message is its start and its length."""
    text = printable(text)
    return text if len(text) <= most else f"{text[:most]}... ({len(text)} characters)"


__all__ = ["printable", "shortened", "xml"]
