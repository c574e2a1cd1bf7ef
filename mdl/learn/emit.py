"""A learned program as MDL text: a provenance header, an include, the program."""

from __future__ import annotations

import math
import os
from pathlib import Path

from ..base.numbers import short
from ..lang import ast
from ..lang.printer import format_module


def _ref(key: str) -> ast.Ref:
    """'xi1[3]' or 'k1' back to a reference (family indices are whole numbers)."""
    if "[" not in key:
        return ast.Ref(key)
    name, rest = key.split("[", 1)
    return ast.Ref(name, tuple(ast.Number(float(v)) for v in rest.rstrip("]").split(",")))


def program_items(result) -> tuple:
    items = []
    for mode in result.program:
        if mode.name is not None:
            items.append(ast.NamedMode(mode.name))
        else:
            items.append(ast.Pair(_ref(mode.law.key), _ref(mode.interrupt.key)))
    return tuple(items)


def include_path(problem: str, out: str | None) -> str:
    """The problem's path as the output file will see it (relative to its folder)."""
    regular = out is not None and (os.path.isfile(out) or not os.path.exists(out))  # not /dev/stdout
    base = Path(out).resolve().parent if regular else Path.cwd()
    rel = os.path.relpath(Path(problem).resolve(), base)
    return Path(rel).as_posix()


def program_text(result, problem_path: str, out: str | None = None, name: str = "best") -> str:
    """The text ``mdl learn`` prints for a ``LearnResult``: runnable by ``mdl run`` as it
    is, and editable."""
    r = result
    verdict = "agree: exactly optimal" if r.optimal else "DIFFER: not optimal"
    if r.stopped and math.isnan(r.exact_cost):  # stopped while learning Q: no DP was run
        optimum = "exact optimum not computed (stopped early)"
    elif r.stopped:
        optimum = f"best over the part explored {short(r.exact_cost, 12)} (stopped early)"
    else:
        optimum = f"exact optimum {short(r.exact_cost, 12)} (DP on the explored graph): {verdict}"
    header = [
        f"// learned by mdl from {Path(problem_path).name}: method {r.method}, seed {r.seed}, horizon {r.horizon}",
        f"// states {r.states} (state, depth) nodes, {r.distinct} distinct; pairs {r.pairs}; updates {r.updates}",
        f"// learned cost {short(r.learned_cost, 12)}, {optimum}",
        f"// simulated cost of this program: {short(r.cost, 12)} ({r.trace.status})",
    ]
    if r.status != "ok":
        header.append(f"// INCOMPLETE: {r.message}")
    inc = ast.Include(include_path(problem_path, out), comments=tuple(header))
    prog = ast.Program(name, program_items(r), blank_before=True)
    return format_module(ast.Module((inc, prog)))


__all__ = ["program_text"]
