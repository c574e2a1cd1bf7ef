"""A learned program as MDL text: a provenance header, an include, the program.

Where the text lands decides the include: written to a known file, the problem's path is
relative to that file's folder (so the pair moves together, as includes resolve from the
including file's folder); written somewhere unknown (a pipe, a terminal, a string in the
API), the path is absolute, so the text runs wherever it is saved on this machine.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from ..base.arguments import path_like
from ..base.errors import UsageError
from ..base.files import is_regular_or_new
from ..base.numbers import short, vec
from ..base.shown import printable
from ..lang import ast
from ..lang.printer import format_module
from ..model.typecheck import BUILTINS, KEYWORDS

DEFAULT_NAME = "best"
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")  # the grammar's NAME


def mode_ref(key: str) -> ast.Ref:
    """'xi1[3]' or 'k1' back to a reference (family indices are whole numbers)."""
    if "[" not in key:
        return ast.Ref(key)
    name, rest = key.split("[", 1)
    return ast.Ref(name, tuple(ast.Number(float(v)) for v in rest.rstrip("]").split(",")))


def mode_item(mode) -> ast.Node:
    """A mode as a program writes it: its name, or ``(law, interrupt)``."""
    if mode.name is not None:
        return ast.NamedMode(mode.name)
    return ast.Pair(mode_ref(mode.law.key), mode_ref(mode.interrupt.key))


def program_items(result) -> tuple:
    return tuple(mode_item(mode) for mode in result.program)


def include_path(problem: str, out: str | None) -> str:
    """The problem's path as the file ``out`` will see it: relative to its folder, or
    absolute when ``out`` is None or not a regular file (``/dev/stdout``).

    Raises
    ------
    UsageError
        The path cannot be written in an MDL include: a string holds no quote, no line
        end, no control character (the grammar has no escapes), and the text is UTF-8."""
    target = Path(path_like(problem, "problem")).resolve()
    if out is None or not is_regular_or_new(path_like(out, "out")):
        path = target.as_posix()
    else:
        path = Path(os.path.relpath(target, Path(out).resolve().parent)).as_posix()
    if printable(path, surrogates=False) != path or '"' in path:
        shown = printable(path, surrogates=False)
        why = "is not UTF-8" if any(0xDC80 <= ord(c) <= 0xDCFF for c in path) else \
            "holds a quote or a character that is not printable"
        raise UsageError(f"the name '{shown}' {why}, so the learned program cannot include it (an MDL string "
                         "holds printable UTF-8 without quotes); rename the file (or use --json)")
    return path


def comment(text: str) -> str:
    """A line of MDL comment: ``// text``, its line ends and control characters written
    as escapes (a file's name with a newline must not end the comment and start a
    statement)."""
    return f"// {printable(text, surrogates=False)}"


def program_name(taken: frozenset[str], requested: str | None = None) -> str:
    """The learned program's name: ``requested``, which must be a new name, or ``best``,
    or the first of ``best_2``, ``best_3``, ... that the problem does not declare (a second
    ``program best`` would not load)."""
    if requested is not None:
        if not _IDENTIFIER.match(requested) or requested in KEYWORDS or requested in BUILTINS:
            raise UsageError(f"'{requested}' cannot name a program: use letters, digits and _, "
                             "not starting with a digit, and not a keyword")
        if requested in taken:
            raise UsageError(f"the problem already declares '{requested}': choose another program name")
        return requested
    name, i = DEFAULT_NAME, 1
    while name in taken:
        i += 1
        name = f"{DEFAULT_NAME}_{i}"
    return name


def _starts_header(r) -> list[str]:
    """The lines of a program learned over a start set: the set, the objective of this
    program over it and of the single-start optimum, so that what robustness cost or
    saved is read at once."""
    if r.over is None:
        return []
    o = r.over
    chi = sum(o.chi.values())
    lines = [f"over {o.size} start{'s' * (o.size != 1)} ({r.starts_text}), objective {o.objective}: "
             f"{short(o.value, 12)}" + (f" ({chi} of them in chi-infinity)" if chi else "")]
    if r.nominal is not None:
        modes = " ".join(m.name or m.key for m in r.nominal.program) or "the empty program"
        lines.append(f"the single-start optimum {modes} gives {short(r.nominal.over.value, 12)} over the same starts")
    return lines


def program_text(result, problem_path: str, out: str | None = None, name: str | None = None) -> str:
    """The text ``mdl learn`` prints for a ``LearnResult``: runnable by ``mdl run`` as it
    is, and editable (``out`` and ``name`` as in ``include_path`` and ``program_name``)."""
    r = result
    name = program_name(r.names, name)
    verdict = "agree: exactly optimal" if r.optimal else "DIFFER: not optimal"
    if r.stopped and math.isnan(r.exact_cost):  # stopped while learning Q: no DP was run
        optimum = "exact optimum not computed (stopped early)"
    elif r.stopped:
        optimum = f"best over the part explored {short(r.exact_cost, 12)} (stopped early)"
    else:
        optimum = f"exact optimum {short(r.exact_cost, 12)} (DP on the explored graph): {verdict}"
    include = include_path(problem_path, out)
    header = [comment(line) for line in (
        f"learned by mdl from {Path(problem_path).name}: method {r.method}, seed {r.seed}, horizon {r.horizon}",
        *_starts_header(r),
        f"states {r.states} (state, depth) nodes, {r.distinct} distinct; pairs {r.pairs}; updates {r.updates}",
        f"learned {'cost' if r.over is None else 'objective'} {short(r.learned_cost, 12)}, {optimum}",
        f"simulated cost of this program{'' if r.over is None else ' from x0'}: {short(r.trace.cost, 12)} "
        f"({r.trace.status})",
    )]
    if r.status != "ok":
        header.append(comment(f"INCOMPLETE: {r.message}"))
    inc = ast.Include(include, comments=tuple(header))
    prog = ast.Program(name, program_items(r), blank_before=True)
    return format_module(ast.Module((inc, prog)))


def program_statement(result, name: str | None = None) -> str:
    """The learned program alone, ``program best = (k2, xi2[3]) ...``: the text that does
    not depend on where the problem's file is."""
    return format_module(ast.Module((ast.Program(program_name(result.names, name), program_items(result)),)))


def html(result) -> str:
    """A ``LearnResult`` in a notebook: cost and verdict, the program as MDL, the search."""
    from ..base import html as h
    from ..lang.lexer import highlight_html

    r = result
    if r.stopped:
        verdict = h.tone(f"stopped early ({r.stopped.replace('_', ' ')})", "warning")
    else:
        verdict = h.tone("optimal", "ok") if r.optimal else h.tone("not optimal", "bad")
    facts = [
        ("learned cost", short(r.learned_cost, 12)),
        ("exact optimum", f"{short(r.exact_cost, 12)} (DP on the explored graph)"),
        ("learning", f"method {r.method}, horizon {r.horizon}, seed {r.seed}; {r.message}"),
        ("states", f"{r.states} (state, depth) nodes, {r.distinct} distinct; {r.pairs} pairs; {r.updates} updates"),
        ("final state", vec(r.trace.final_state)),
    ]
    what = "cost"
    if r.over is not None:  # learned over a start set: what it bought
        what = f"{r.over.objective} over {r.over.size} starts"
        facts[:0] = [("starts", f"{r.over.size} ({r.starts_text}), objective {r.over.objective}"),
                     ("from x0", short(r.trace.cost, 12))]
        if r.nominal is not None:
            facts.insert(2, ("single-start optimum", f"{short(r.nominal.over.value, 12)} over the same starts"))
    return h.box(f"learned: {what} {short(r.cost, 10)}, {verdict}", h.code(highlight_html(program_statement(r))),
                 h.facts(facts), h.notes("warning", [r.message] if r.status != "ok" else []))


__all__ = ["DEFAULT_NAME", "comment", "html", "include_path", "mode_item", "mode_ref", "program_name",
           "program_statement", "program_text"]
