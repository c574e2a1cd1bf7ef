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
from ..learn.emit import comment, include_path, mode_item, mode_ref
from ..model.checker import check
from ..model.ir import Model
from ..sim.run_program import simulate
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


def refined_items(model: Model, result, drop: frozenset = frozenset()) -> tuple[list[ast.Interrupt], list]:
    """(new interrupt declarations, program items): one declaration per mode whose
    thresholds moved, named ``<family>_<position>r`` (its position in the refined string)
    and holding the exact floats; the modes at positions ``drop`` (1-based) left out."""
    decls = declarations(model)
    taken = _names(model)
    by_pos: dict[int, list[int]] = {}
    for j, th in enumerate(result.thresholds):
        by_pos.setdefault(th.position, []).append(j)
    new, items = [], []
    for pos, mode in enumerate(result.modes, start=1):
        if pos in drop:
            continue
        at = len(items) + 1  # its position in the refined string (after the modes left out)
        moved = [j for j in by_pos.get(pos, []) if result.values[j] != result.values_before[j]]
        if not moved:
            items.append(mode_item(mode))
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
        name = _new_name(base, at, taken)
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


def header(result, source: str, dropped: int = 0) -> tuple[str, ...]:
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
    if dropped:
        lines.append(f"{_count(dropped, 'no-op mode')} left out: {'they change' if dropped > 1 else 'it changes'} "
                     "nothing, and the cost is the same without")
    return tuple(comment(line) for line in lines)


def program_text(model: Model, result, source: str, out: str | None = None, name: str | None = None) -> str:
    """The text ``mdl refine`` prints: it runs with ``mdl run`` to ``result.cost``.

    ``source`` is the program's file (the main file of ``model``); ``out`` where the text
    is written (None: stdout, includes relative to the working directory).
    """
    return _text(model, result, source, out, name, wasted(model, result, source, name))


def wasted(model: Model, result, source: str, name: str | None = None) -> frozenset:
    """The positions of the refined run's no-ops, when the program without them costs the
    same (within 1e-9): a program holds no mode that changes nothing. A no-op that pays a
    per-mode cost, or shifts a per-mode discount, changes the cost and stays."""
    noops = frozenset(i for i, seg in enumerate(result.trace.segments, start=1) if seg.cause == "noop")
    if not noops:
        return noops
    checked = check(_text(model, result, source, None, name, noops), file="<refined>")
    trace = simulate(checked, checked.programs[refined_name(model, name)])
    same = abs(trace.cost - result.cost) <= 1e-9 * (1.0 + abs(result.cost))
    return noops if same and trace.status == result.trace.status else frozenset()


def _text(model: Model, result, source: str, out: str | None, name: str | None, drop: frozenset) -> str:
    module = model.module
    programs = [i for i in module.items if isinstance(i, ast.Program)]
    name = refined_name(model, name)
    new, items = refined_items(model, result, drop)
    head = header(result, source, len(drop))
    if programs:
        base = Path(source).resolve().parent
        kept = [_rebased(i, base, out) for i in module.items if not isinstance(i, ast.Program)]
    else:
        kept = [ast.Include(include_path(source, out))]
    stmts = kept + new + [ast.Program(name, tuple(items), blank_before=True)]
    stmts[0] = dataclasses.replace(stmts[0], comments=head + tuple(stmts[0].comments))
    return format_module(ast.Module(tuple(stmts), module.footer))


def refined_name(model: Model, name: str | None = None) -> str:
    """The refined program's name: ``name``; else the one program the main file declares
    (the refined text replaces it); else ``refined`` (``refined_2``, ... when an included
    file declares that name)."""
    own = [i.name for i in model.module.items if isinstance(i, ast.Program)]
    if name and (name in own or name not in model.names):
        return name  # (the text replaces the main file's own programs)
    if not name and len(own) == 1:
        return own[0]
    # An included file's program (--program mine), or none chosen: a name of its own.
    base = f"{name}_refined" if name else "refined"
    name, k = base, 2
    while name in model.names:
        name, k = f"{base}_{k}", k + 1
    return name


def rerun(model: Model, result, source: str, name: str | None = None):
    """The text checked and run anew, as ``mdl run`` would: (its Trace, its Model).

    The program run is the one the text declares itself, as ``mdl run`` of the file runs
    it (its includes may declare programs of their own). The text is made for the working
    directory here; written elsewhere, only its include path differs."""
    checked = check(program_text(model, result, source, None, name), file="<refined>")
    return simulate(checked, checked.programs[refined_name(model, name)]), checked


def html(result) -> str:
    """A ``RefineResult`` in a notebook: the costs, each threshold before and after, and the
    text that changed (the refined interrupts and the program)."""
    from ..base import html as h
    from ..lang.lexer import highlight_html

    r = result
    rows = [(str(t.position), t.mode, t.interrupt, short(b, 12), short(a, 12), f"[{short(t.lower)}, {short(t.upper)}]")
            for t, b, a in zip(r.thresholds, r.values_before, r.values)]
    how = "L-BFGS-B on the exact gradient" if r.method == "lbfgsb" else "a search of the neighbouring integers"
    facts = [("search", f"{how}: {_count(r.iterations, 'iteration')}, {_count(r.evaluations, 'run')}, "
                        f"{_count(len(r.starts), 'start')}"), ("gradient norm", short(r.gradient_norm, 3))]
    if r.boundary:
        facts.append(("held by", r.boundary))
    new, items = refined_items(r.model, r)
    text = format_module(ast.Module(tuple(new) + (ast.Program("refined", tuple(items), blank_before=bool(new)),)))
    kind = "ok" if r.status in ("ok", "boundary") else "warning"
    return h.box(f"refined: cost {short(r.cost_before, 10)} &rarr; {short(r.cost, 10)}, {h.tone(r.status, kind)} "
                 f"({h.esc(r.message)})", h.code(highlight_html(text)), h.facts(facts),
                 h.table(("mode #", "mode", "interrupt", "before", "after", "range"), rows, text=(1, 2)),
                 h.notes("warning", r.warnings))


__all__ = ["header", "html", "program_text", "refined_items", "rerun"]
