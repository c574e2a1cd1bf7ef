"""A refined program as MDL text: a header, the program's file without its programs (or an
include of it), the refined interrupts as new declarations, and the program."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ..base.errors import MdlRuntimeError
from ..base.numbers import short
from ..lang import ast
from ..lang.parser import parse
from ..lang.printer import format_module
from ..learn.emit import comment, include_path, mode_ref
from ..model.checker import check
from ..model.ir import Model
from ..sim.interpreter import simulate
from .thresholds import condition_text, declarations


def _names(model: Model) -> set[str]:
    """Every name declared anywhere in the problem: a new interrupt must not reuse one."""
    names = set()
    for file, text in model.sources.items():
        for item in parse(text, file).items:
            if hasattr(item, "name"):
                names.add(item.name)
            for sub in getattr(item, "items", ()):
                if hasattr(sub, "name"):
                    names.add(sub.name)
    return names


def _new_name(base: str, position: int, taken: set[str]) -> str:
    name = f"{base}_{position}r"
    k = 2
    while name in taken:
        name, k = f"{base}_{position}r{k}", k + 1
    taken.add(name)
    return name


def refined_items(model: Model, result) -> tuple[list[ast.Interrupt], list]:
    """(new interrupt declarations, program items): one declaration per mode whose
    thresholds moved, named ``<family>_<position>r`` and holding the exact floats."""
    decls = declarations(model)
    taken = _names(model)
    by_pos: dict[int, list[int]] = {}
    for j, th in enumerate(result.thresholds):
        by_pos.setdefault(th.position, []).append(j)
    new, items = [], []
    for pos, mode in enumerate(result.modes, start=1):
        moved = [j for j in by_pos.get(pos, []) if result.values[j] != result.values_before[j]]
        if not moved:
            items.append(ast.NamedMode(mode.name) if mode.name is not None else
                         ast.Pair(mode_ref(mode.law.key), mode_ref(mode.interrupt.key)))
            continue
        key = mode.interrupt.key
        base = key.split("[", 1)[0]
        decl = decls.get(base)
        js = by_pos[pos]
        cond = condition_text(decl, key, [result.thresholds[j] for j in js], [result.values[j] for j in js]) \
            if decl is not None else None
        if cond is None:
            raise MdlRuntimeError(f"cannot write the refined interrupt of mode {pos} ({key}): its text does not "
                                  "match its comparisons")
        name = _new_name(base, pos, taken)
        new.append(ast.Interrupt(name, (), decl.edge, cond, blank_before=not new))
        items.append(ast.Pair(mode_ref(mode.law.key), ast.Ref(name)))
    return new, items


def _rebased(item, source_dir: Path, out: str | None):
    """An include of the program's file, its path made relative to where the text goes."""
    if not isinstance(item, ast.Include):
        return item
    target = Path(item.path) if Path(item.path).is_absolute() else source_dir / item.path
    return dataclasses.replace(item, path=include_path(str(target), out))


def _count(k: int, noun: str) -> str:
    return f"{k} {noun}{'s' * (k != 1)}"


def header(result, source: str) -> tuple[str, ...]:
    r = result
    free = sum(not t.fixed for t in r.thresholds)
    if r.method == "lbfgsb":
        how = f"L-BFGS-B from {_count(len(r.starts), 'start')}, {_count(r.iterations, 'iteration')}"
    else:
        how = f"an exact search of the neighbouring integers, {_count(r.iterations, 'round')}"
    lines = [
        f"refined by mdl from {Path(source).name}: {_count(len(r.thresholds), 'threshold')} ({free} free), "
        f"{how}, {_count(r.evaluations, 'run')}",
        f"cost before {short(r.cost_before, 12)}, refined cost {short(r.cost, 12)} ({r.status})",
    ]
    if r.boundary:
        lines.append(f"stopped at a structure boundary: {r.boundary}")
    return tuple(comment(line) for line in lines)


def program_text(model: Model, result, source: str, out: str | None = None, name: str | None = None) -> str:
    """The text ``mdl refine`` prints: it runs with ``mdl run`` to ``result.cost``.

    ``source`` is the program's file (the main file of ``model``); ``out`` where the text
    is written (None: stdout, includes relative to the working directory).
    """
    module = model.module
    programs = [i for i in module.items if isinstance(i, ast.Program)]
    name = name or (programs[0].name if len(programs) == 1 else "refined")
    new, items = refined_items(model, result)
    head = header(result, source)
    if programs:
        base = Path(source).resolve().parent
        kept = [_rebased(i, base, out) for i in module.items if not isinstance(i, ast.Program)]
    else:
        kept = [ast.Include(include_path(source, out))]
    stmts = kept + new + [ast.Program(name, tuple(items), blank_before=True)]
    stmts[0] = dataclasses.replace(stmts[0], comments=head + tuple(stmts[0].comments))
    return format_module(ast.Module(tuple(stmts), module.footer))


def rerun(model: Model, result, source: str):
    """The text checked and run anew, as ``mdl run`` would: (its Trace, its Model).

    The text is made for the working directory here; written elsewhere, only its include
    path differs."""
    checked = check(program_text(model, result, source, None), file="<refined>")
    return simulate(checked, next(iter(checked.programs.values()))), checked


__all__ = ["header", "program_text", "refined_items", "rerun"]
