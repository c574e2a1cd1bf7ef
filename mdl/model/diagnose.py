"""Every error and warning of a file in one pass, for ``mdl check`` and the editor alike.

The rules are the parser's and the checker's, written once; this module only keeps going
after the first.  Syntax errors: each statement with one is left out (lang/recover.py).
An include that fails is reported at its include line.  Check errors: the statement
holding the error is set aside and the checker runs again.  A law or interrupt set aside
stands in under its name (inputs 0, a false condition; for a syntax error, when its head
parses), so the modes that name it are checked; an error about a name that another
statement set aside declared is an echo of an error already reported, and is dropped.
The warnings (model/lint.py) are those of a file without errors.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path

from ..base.errors import Diagnostic, LimitError, MdlError, MdlSyntaxError, Span
from ..lang import ast
from ..lang.loader import Loaded, load_each
from ..lang.parser import parse, parse_file
from ..lang.recover import DECLARES, parse_recovering
from .checker import Checker
from .ir import Model
from .lint import lint

MAX_ROUNDS = 60  # checker runs per file; each leaves out one statement
_QUOTED = re.compile(r"'([A-Za-z_]\w*)'")


@dataclass(frozen=True)
class Diagnosis:
    """What ``diagnose`` found: diagnostics in file order, and what parsed.

    ``model`` is the checked model when there is no error; ``loaded`` the statements that
    parsed (the main file's and its includes') less those the checker set aside, and
    ``parsed`` all that parsed, as written (for an outline and lookups of names: a name in
    a statement with an error is still a name); ``source`` the text as read (line ends
    made "\\n").  Each diagnostic has a ``code``: syntax, limit, include, undefined,
    missing, check, stopped, or the warning's kind (no-cost, unused-law, unused-interrupt).
    """

    file: str
    diagnostics: tuple[Diagnostic, ...]
    loaded: Loaded | None
    model: Model | None
    source: str
    parsed: Loaded | None = None

    @property
    def errors(self) -> tuple[Diagnostic, ...]:
        return tuple(d for d in self.diagnostics if d.severity == "error")

    @property
    def warnings(self) -> tuple[Diagnostic, ...]:
        return tuple(d for d in self.diagnostics if d.severity == "warning")


def diagnose(text: str | bytes | None = None, file: str = "<string>", path: str | Path | None = None,
             seconds: float | None = None) -> Diagnosis:
    """Check a file and report everything found, not only the first error.

    Give ``text`` (named ``file``; its includes resolve against ``file``'s folder when it
    is a real file, else the current directory) or ``path``.  Never raises ``MdlError``:
    a file that cannot be read at all is one diagnostic.  ``seconds`` bounds the checker's
    rounds (an editor's answer at each keystroke): past it, the errors found so far.
    """
    if path is not None:
        file = str(path)
        try:
            text = parse_file(path).source
        except MdlSyntaxError as err:
            if err.span is None or err.span.line <= 0 or err.source is None \
                    or err.message.startswith(("invalid UTF-8", "this is a binary file")):
                return _failed(file, err, err.source or "")
            text = err.source
        except MdlError as err:
            return _failed(file, err, "")
    if isinstance(text, bytes):
        try:
            decoded = text.decode("utf-8")
        except UnicodeDecodeError:
            decoded = None
        if decoded is None or "\x00" in decoded:
            try:
                parse(text, file)  # the parser's own words for a file that is not text
            except MdlError as err:
                return _failed(file, err, err.source or "")
        text = decoded
    text = (text or "").removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")  # as the lexer reads it
    recovered = parse_recovering(text, file)
    found = [_diagnostic(e, text) for e in recovered.errors]
    if recovered.module is None:
        return Diagnosis(file, tuple(found), None, None, text)
    module, lost = _with_stand_ins(recovered, file)
    recovered = dataclasses.replace(recovered, module=module, lost=lost)
    # A file's includes are relative to its folder, even before it is saved (an editor's).
    real = path is not None or Path(file).is_file() or (Path(file).is_absolute() and Path(file).parent.is_dir())
    try:
        loaded, failed = load_each(recovered.module, real)
    except MdlError as err:  # past the statement limit: nothing more is reliable
        return Diagnosis(file, tuple(found + [_diagnostic(err, text)]), None, None, text)
    lost = set(recovered.lost)
    unknown = False  # an include that could not be read: any name may have been in it
    for include, err in failed:
        found.append(_at_include(err, include, text, file))
        if err.source is not None and err.span is not None and err.span.file != file:
            lost.update(DECLARES.findall(err.source))
        else:
            unknown = True
    model, checked = _check_all(loaded, file, text, lost, unknown, bool(found), found, seconds)
    if model is not None and not found:
        found.extend(lint(model, loaded))
    found.sort(key=lambda d: (d.span.line, d.span.column, d.severity))
    found = [d if d.code else dataclasses.replace(d, code=_code(d)) for d in found]
    return Diagnosis(file, tuple(found), checked, model if not any(d.severity == "error" for d in found) else None,
                     text, loaded)


def _check_all(loaded: Loaded, file: str, text: str, lost: set[str], unknown: bool, partial: bool, found: list,
               seconds: float | None = None):
    """Run the checker, setting aside one statement per error, until it passes.

    A law or interrupt in error is replaced by a stand-in of the same name (inputs set to
    0, a condition that is false), so the modes and programs that name it are still
    checked; any other statement is left out, and its names with it.
    """
    items, origins = list(loaded.items), list(loaded.origins)
    inputs = tuple(i.name for s in items if isinstance(s, ast.System) for i in s.items if isinstance(i, ast.InputDecl))
    stand_ins: set[int] = set()
    deadline = math.inf if seconds is None else time.monotonic() + seconds
    for rounds in range(MAX_ROUNDS + 1):
        late = time.monotonic() > deadline and found
        if late or rounds == MAX_ROUNDS:
            # Each round finds one error: how many are left is not known without more rounds.
            errors = sum(d.severity == "error" for d in found)
            why = f"within {seconds:g} s" if late else f"(at most {MAX_ROUNDS} per file)"
            found.append(Diagnostic("warning", f"checking stopped after {errors} error{'s' * (errors != 1)} {why}: "
                                    "more may follow; fix these and check again", Span(file, 0, 0, 0, 0), text,
                                    code="stopped"))
            break
        current = Loaded(loaded.module, tuple(items), loaded.sources, tuple(origins))
        try:
            return Checker(current).run(), current
        except MdlError as err:
            where = _owner(items, err.span)
            if not _echo(err, lost, unknown, partial or bool(found)) and (where is None or
                                                                            id(items[where]) not in stand_ins):
                if where is not None and origins[where] is not None and err.span.file != file:
                    found.append(_at_include(err, origins[where], text, file, loaded.sources))
                else:
                    found.append(_diagnostic(err, loaded.sources.get(err.span.file if err.span else file, text)))
            if where is None or err.message.startswith("missing required part: no "):
                return None, current
            stand_in = _stand_in(items[where], inputs) if id(items[where]) not in stand_ins else None
            if stand_in is not None:
                items[where] = stand_in
                stand_ins.add(id(stand_in))
                continue
            lost.update(_declared(items[where]))
            del items[where], origins[where]
    return None, Loaded(loaded.module, tuple(items), loaded.sources, tuple(origins))


_HEADER = re.compile(r"\s*(law|interrupt)\s+([A-Za-z_]\w*)(\s*\[[^\]:]*\])?(\s+edge)?\s*:")


def _with_stand_ins(recovered, file: str):
    """The parsed module with a stand-in for each law and interrupt a syntax error left out,
    when its head (name, family) parses: its uses are then checked, not taken for echoes."""
    module, lost = recovered.module, set(recovered.lost)
    inputs = [i.name for s in module.items if isinstance(s, ast.System) for i in s.items
              if isinstance(i, ast.InputDecl)]
    added = []
    for text, lo, _hi in recovered.left_out:
        m = _HEADER.match(text)
        if m is None or (m.group(1) == "law" and not inputs):
            continue
        body = ", ".join(f"{n} = 0" for n in inputs) if m.group(1) == "law" else "false"
        pad = re.sub(r"[^\n]", " ", recovered.text[:lo])
        try:
            (item,) = parse(pad + m.group() + " " + body, file).items
        except (MdlError, ValueError):  # the head has an error of its own
            continue
        # It stands for the whole statement as written (its end: the text's, not the stand-in's).
        end = lo + len(text.rstrip())
        line = recovered.text.count("\n", 0, end) + 1
        column = end - recovered.text.rfind("\n", 0, end)
        added.append(dataclasses.replace(item, span=dataclasses.replace(item.span, end_line=line, end_column=column)))
        lost.discard(m.group(2))
    if not added:
        return module, frozenset(lost)
    items = tuple(sorted(module.items + tuple(added), key=lambda i: (i.span.line, i.span.column)))
    return dataclasses.replace(module, items=items), frozenset(lost)


def _stand_in(item, inputs: tuple[str, ...]):
    """A law or interrupt that checks, named and placed as ``item`` (None for others)."""
    if isinstance(item, ast.Law) and inputs:
        zero = tuple(ast.Assign(n, ast.Number(0.0, span=item.span), span=item.span) for n in inputs)
        return dataclasses.replace(item, assigns=zero)
    if isinstance(item, ast.Interrupt):
        return dataclasses.replace(item, cond=ast.Bool(False, span=item.span))
    return None


def _echo(err: MdlError, lost: set[str], unknown: bool, partial: bool) -> bool:
    """An error caused by a statement already reported and left out (``partial``: some
    were; ``unknown``: an include that could not be read, whose names are unknown)."""
    if set(_QUOTED.findall(err.message)) & lost:
        return True
    if unknown and err.message.startswith("undefined"):
        return True
    return partial and err.message.startswith("missing required part")


def _owner(items: list, span: Span | None) -> int | None:
    """The index of the statement whose span holds ``span``."""
    if span is None or span.line <= 0:
        return None
    at = (span.line, span.column)
    for i, item in enumerate(items):
        s = item.span
        if s.file == span.file and (s.line, s.column) <= at <= (s.end_line, s.end_column):
            return i
    return None


def _declared(item) -> set[str]:
    if isinstance(item, ast.System):
        return {i.name for i in item.items if hasattr(i, "name") and not isinstance(i, ast.Flow)}
    name = getattr(item, "name", None)
    return {name} if isinstance(name, str) else set()


def _diagnostic(err: MdlError, source: str | None) -> Diagnostic:
    span = err.span or Span("<string>", 0, 0, 0, 0)
    kind = "limit" if isinstance(err, LimitError) else "syntax" if isinstance(err, MdlSyntaxError) else ""
    return Diagnostic("error", err.message, span, err.source if err.source is not None else source,
                      err.related, code=kind)


# The kind of a check error or a warning, by the words that say it (model/lint.py's, the checker's).
_CODES = (("undefined", "undefined"), ("missing required part", "missing"), ("no 'cost' block", "no-cost"),
          ("the 'cost' block has no", "no-cost"), ("law '", "unused-law"), ("interrupt '", "unused-interrupt"))


def _code(d: Diagnostic) -> str:
    """A diagnostic's code, from its words (one that says its own kind keeps it)."""
    for start, code in _CODES:
        if d.message.startswith(start) and (d.severity == "warning") == (code in ("no-cost", "unused-law",
                                                                                 "unused-interrupt")):
            return code
    return "check" if d.severity == "error" else "lint"


def _at_include(err: MdlError, include: ast.Include, text: str, file: str, sources=None) -> Diagnostic:
    """An included file's error, shown at the include line (where the editor can show it)."""
    span = err.span
    if span is None or span.file == file or span.line <= 0:
        return Diagnostic("error", err.message, include.span if span is None or span.file != file else span, text,
                          code="include")
    name = Path(span.file).name
    related = ((err.message, span),)
    if err.source is None and sources is not None:
        err.source = sources.get(span.file)
    return Diagnostic("error", f"in {name}:{span.line}:{span.column}: {err.message}", include.span, text, related,
                      f"{err.render()}\n    (included at {include.span})", code="include")


def _failed(file: str, err: MdlError, source: str) -> Diagnosis:
    return Diagnosis(file, (_diagnostic(err, source),), None, None, source)


__all__ = ["Diagnosis", "Diagnostic", "diagnose"]
