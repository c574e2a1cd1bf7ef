"""The stages as the public API gives them: text to syntax tree, checked model, diagnostics
and canonical text, each with its arguments checked where they come in.

A wrong type (``mdl.diagnose(5)``, ``mdl.format("text")``) is a TypeError that names the
parameter (base/arguments.py), not an AttributeError from inside the parser.
"""

from __future__ import annotations

from pathlib import Path

from .base.arguments import expect, path_like
from .lang import ast
from .lang import parser as _parser
from .lang.printer import format_module
from .model import checker as _checker
from .model import diagnose as _diagnose
from .model.diagnose import Diagnosis
from .model.ir import Model

TEXT = "MDL text (str or bytes)"


def _source(text, file, path) -> None:
    if text is not None:
        expect(text, "text", (str, bytes), TEXT)
    expect(file, "file", str, "a name for the text (str)")
    if path is not None:
        path_like(path, "path")


def parse(text: str | bytes, file: str = "<string>") -> ast.Module:
    """MDL text as a syntax tree (``lang.parser.parse``); ``file`` names it in diagnostics."""
    expect(text, "text", (str, bytes), TEXT)
    _source(text, file, None)
    return _parser.parse(text, file)


def parse_file(path: str | Path) -> ast.Module:
    """The syntax tree of one file (``lang.parser.parse_file``), its includes not read."""
    return _parser.parse_file(path_like(path, "path"))


def check(text: str | bytes | None = None, file: str = "<string>", path: str | Path | None = None,
          extra: tuple[str, str] | None = None) -> Model:
    """The checked model of MDL text or of the file at ``path`` (``model.checker.check``):
    raises the first error (an ``MdlError`` with its position)."""
    _source(text, file, path)
    return _checker.check(text, file, path, extra)


def diagnose(text: str | bytes | None = None, file: str = "<string>", path: str | Path | None = None,
             seconds: float | None = None) -> Diagnosis:
    """Every error and warning of MDL text or of the file at ``path``, as ``mdl check``
    and the editor show them (``model.diagnose.diagnose``); never raises ``MdlError``."""
    _source(text, file, path)
    return _diagnose.diagnose(text, file, path, seconds)


def format(module: ast.Module) -> str:  # noqa: A001 - the API's name, mdl.format
    """A syntax tree (``mdl.parse``'s) as canonical MDL text, comments kept (``mdl fmt``)."""
    return format_module(expect(module, "module", ast.Module, "a syntax tree (what mdl.parse gives)"))


__all__ = ["check", "diagnose", "format", "parse", "parse_file"]
