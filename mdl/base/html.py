"""Results as HTML for a notebook: the few blocks every result's ``_repr_html_`` is made of.

Each result class (a run's ``Trace``, a ``LearnResult``, a ``RobustReport``, a
``RefineResult``, a ``Problem``) writes its ``_repr_html_`` from its own fields with these,
so that the class needs nothing above its own stage; pictures, which need the problem and
mdl/plot, are added at the top (mdl/display.py).  Everything is escaped here, and styled
inline: a notebook's frontend (JupyterLab, VS Code, a rendered notebook on a web page)
loads no style sheet of mdl's.
"""

from __future__ import annotations

from collections.abc import Iterable
from html import escape

# A result is a box of its own, so that two results of one cell stay apart.
_BOX = "font-family: system-ui, sans-serif; font-size: 13px; line-height: 1.35; margin: 2px 0 6px 0"
# Every cell says its alignment: a frontend's own table style (JupyterLab right-aligns) yields.
_CELL = "padding: 1px 12px 1px 0; vertical-align: top; text-align: left"
_NUMERIC = "padding: 1px 12px 1px 0; vertical-align: top; text-align: right; white-space: nowrap"
_HEAD = "; border-bottom: 1px solid rgba(127, 127, 127, 0.5); font-weight: 600"
_CODE = ("font-family: ui-monospace, SFMono-Regular, Menlo, Consolas, monospace; font-size: 12px; "
         "margin: 4px 0; padding: 4px 8px; background: rgba(127, 127, 127, 0.08); white-space: pre-wrap")
TONES = {"ok": "#2e7d32", "warning": "#b26a00", "bad": "#c62828"}


def esc(text: object) -> str:
    """``text`` as HTML text (``<``, ``&`` and quotes escaped)."""
    return escape(str(text), quote=True)


def tone(text: str, kind: str) -> str:
    """``text`` (HTML) in the colour of ``kind`` (a key of ``TONES``): ok, warning, bad."""
    return f'<span style="color: {TONES[kind]}; font-weight: 600">{text}</span>'


def box(title: str, *parts: str) -> str:
    """A result: its ``title`` (HTML) in bold above its ``parts`` (HTML blocks)."""
    body = "".join(p for p in parts if p)
    return f'<div class="mdl-result" style="{_BOX}"><div style="font-weight: 600">{title}</div>{body}</div>'


def facts(pairs: Iterable[tuple[str, str]]) -> str:
    """A table of ``name: value`` rows, plain text."""
    rows = "".join(f'<tr><td style="{_CELL}; opacity: 0.75; white-space: nowrap">{esc(k)}</td>'
                   f'<td style="{_CELL}">{esc(v)}</td></tr>' for k, v in pairs)
    return f'<table style="border-collapse: collapse; margin: 2px 0; font-size: inherit">{rows}</table>'


def table(header: tuple[str, ...], rows: Iterable[tuple[str, ...]], text: tuple[int, ...] = ()) -> str:
    """A table of plain-text cells under ``header``: numbers right-aligned, the columns in
    ``text`` left."""
    def cells(tag, values, extra=""):
        return "".join(f'<{tag} style="{_CELL if j in text else _NUMERIC}{extra}">{esc(v)}</{tag}>'
                       for j, v in enumerate(values))

    body = "".join(f"<tr>{cells('td', r)}</tr>" for r in rows)
    return (f'<table style="border-collapse: collapse; margin: 4px 0; font-size: inherit">'
            f"<tr>{cells('th', header, _HEAD)}</tr>{body}</table>")


def code(text_html: str) -> str:
    """A block of code, already HTML (MDL highlighted by mdl/lang/lexer.py)."""
    return f'<pre style="{_CODE}">{text_html}</pre>'


def notes(kind: str, lines: Iterable[str]) -> str:
    """Plain-text lines, each after ``kind:`` in its tone ("warning", or "error" in red)."""
    items = "".join(f"<div>{tone(esc(kind) + ':', 'bad' if kind == 'error' else kind)} {esc(s)}</div>"
                    for s in lines)
    return f'<div style="margin: 2px 0">{items}</div>' if items else ""


def image(png: bytes, alt: str) -> str:
    """A PNG picture inlined (a notebook keeps it with the output, no file beside it)."""
    import base64

    data = base64.b64encode(png).decode("ascii")
    return f'<div><img alt="{esc(alt)}" style="max-width: 100%" src="data:image/png;base64,{data}"/></div>'


__all__ = ["TONES", "box", "code", "esc", "facts", "image", "notes", "table", "tone"]
