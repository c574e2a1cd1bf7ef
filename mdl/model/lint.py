"""Warnings of a checked model (valid, rarely what the author meant), and a problem with no modes."""

from __future__ import annotations

import re

from ..base.errors import Diagnostic, Span
from ..lang import ast
from ..lang.loader import Loaded
from .ir import Model


def name_span(node, name: str, sources: dict[str, str]) -> Span:
    """Where ``name`` is first written in the statement ``node`` (the tree keeps no name spans)."""
    sp = node.span
    lines = sources.get(sp.file, "").split("\n")
    if 1 <= sp.line <= len(lines):
        m = re.compile(rf"\b{re.escape(name)}\b").search(lines[sp.line - 1], max(0, sp.column - 1))
        if m:
            return Span(sp.file, sp.line, m.start() + 1, sp.line, m.end() + 1)
    return sp


def lint(model: Model, loaded: Loaded) -> list:
    """The warnings of a model that checks, for ``mdl check`` and the editor (Diagnostics)."""
    main = loaded.module.file
    source = loaded.sources.get(main, "")
    found = []
    if not model.modes and not model.named_modes:
        return [_no_modes(model, loaded, source)]  # the rest would be the same news
    why = no_costs(model)
    if why is not None:
        block = next((i for i in loaded.items if isinstance(i, ast.Cost)), None)
        at = block or next((i for i in loaded.module.items if isinstance(i, (ast.ModesDecl, ast.ModeDecl))), None)
        span = _keyword(at) if at is not None and at.span.file == main else Span(main, 1, 1, 1, 2)
        found.append(Diagnostic("warning", why, span, source))
    used_laws = {m.law.key.split("[")[0] for m in _all_modes(model)}
    used_xis = {m.interrupt.key.split("[")[0] for m in _all_modes(model)}
    for item in loaded.module.items:
        if isinstance(item, ast.Law) and item.name not in used_laws:
            found.append(Diagnostic("warning", f"law '{item.name}' is in no mode and no program",
                                    name_span(item, item.name, loaded.sources), source))
        elif isinstance(item, ast.Interrupt) and item.name not in used_xis:
            found.append(Diagnostic("warning", f"interrupt '{item.name}' is in no mode and no program",
                                    name_span(item, item.name, loaded.sources), source))
    return found


def no_costs(model: Model) -> str | None:
    """The warning of a problem in which every program costs 0 (no cost block, or one with
    no running, per-mode or terminal cost), or None: `mdl check` and `mdl learn` say it."""
    c = model.cost
    if c.running is not None or c.per_mode is not None or c.terminal is not None:
        return None
    what = "the 'cost' block has no running, mode or terminal cost" if c.declared else "no 'cost' block"
    return (f"{what}: every program costs 0, so learning gives the empty program; add cost {{ terminal: ... }} "
            "or cost { running: ... }")


def _no_modes(model: Model, loaded: Loaded, source: str):
    """Nothing to learn or run from (an error): said at the end of the main file, where
    `modes` goes; the checker lets a model without modes through for the API's sake."""
    lines = source.rstrip().split("\n")
    law = next(iter(model.laws), "law").split("[")[0]
    xi = next(iter(model.interrupts), "interrupt").split("[")[0]
    span = Span(loaded.module.file, len(lines), len(lines[-1]) + 1, len(lines), len(lines[-1]) + 2)
    return Diagnostic("error", f"missing required part: no 'modes' (add a line such as `modes ({law}, {xi})`)",
                      span, source)


def _keyword(item) -> Span:
    sp = item.span
    word = "modes" if isinstance(item, ast.ModesDecl) else "mode"
    return Span(sp.file, sp.line, sp.column, sp.line, sp.column + len(word))


def _all_modes(model: Model):
    yield from model.modes
    yield from model.named_modes.values()
    for program in model.programs.values():
        stack = list(program.items)
        while stack:
            item = stack.pop()
            if hasattr(item, "items"):
                stack.extend(item.items)
            else:
                yield item
