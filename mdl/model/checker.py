"""Syntax tree to checked model: declarations, the system, families, modes, programs."""

from __future__ import annotations

import re
from pathlib import Path

from ..base.errors import CheckError, MdlError, Span
from ..lang import ast
from ..lang.loader import Loaded, load
from .check_common import err
from .check_modes import Families
from .check_system import Systems
from .check_worlds import Worlds
from .ir import BOOL, NUM, Const, CostModel, Model
from .lets import LET_READS, LetSlot, lower_let
from .optable import bound_pruning_valid
from .settings import check_settings
from .typecheck import BUILTINS, KEYWORDS, Entry, Scope, const, lower, suggest

COST_KEYS = ("running", "mode", "terminal", "goal", "discount")


def check(
    text: str | bytes | None = None,
    file: str = "<string>",
    path: str | Path | None = None,
    extra: tuple[str, str] | None = None,
) -> Model:
    """Parse and check a problem or program file.

    Parameters
    ----------
    text : str or bytes, optional
        Source text; ``file`` names it in diagnostics.
    path : str or Path, optional
        Read the source from here instead.
    extra : (str, str), optional
        Text and name of more statements checked after the file (a program given on the
        command line).

    Returns
    -------
    Model
        The checked model.

    Raises
    ------
    MdlError
        Any syntax or semantic error, with a span and the source line.
    """
    loaded = load(text, file, path, extra)
    try:
        return Checker(loaded).run()
    except MdlError as err:
        if err.span is not None and err.source is None:
            err.source = loaded.sources.get(err.span.file)
        raise


class Checker(Worlds, Systems, Families):
    """The checks of one loaded file, part by part (check_worlds, check_system, check_modes)."""

    def __init__(self, loaded: Loaded):
        self.loaded = loaded
        self.items = loaded.items
        self.names: dict[str, Entry] = {}
        self.spans: dict[str, Span] = {}
        self.kind: str | None = None

    # ---- names -----------------------------------------------------------------------------
    def name_span(self, node, name: str) -> Span:
        """Where ``name`` is written in the statement ``node`` (the AST keeps no name spans)."""
        sp = node.span
        text = self.loaded.sources.get(sp.file, "")
        lines = text.split("\n")
        if 1 <= sp.line <= len(lines):
            m = re.compile(rf"\b{re.escape(name)}\b").search(lines[sp.line - 1], max(0, sp.column - 1))
            if m:
                return Span(sp.file, sp.line, m.start() + 1, sp.line, m.end() + 1)
        return sp

    def declare(self, name: str, entry: Entry, node) -> None:
        where = self.name_span(node, name)
        if name in KEYWORDS:
            raise CheckError(f"'{name}' is a keyword and cannot be used as a name", where)
        if name in BUILTINS:
            raise CheckError(f"'{name}' is a built-in name and cannot be redefined", where)
        if name in self.names and self.names[name].kind != "pending":
            raise CheckError(f"'{name}' is already defined at {self.spans[name]}", where)
        self.names[name] = entry
        self.spans[name] = where

    def scope(self, allow: tuple[str, ...], where: str) -> Scope:
        return Scope(self.names, frozenset(allow), where, self.kind)

    def of(self, cls):
        return [i for i in self.items if isinstance(i, cls)]

    # ---- the whole file ---------------------------------------------------------------------
    def run(self) -> Model:
        main = self.loaded.module
        # The main file's own `problem` names the model, even after an `include` of a file
        # that has one (items are in include order, so that one would come first).
        problems = [i for i in main.items if isinstance(i, ast.Problem)] or self.of(ast.Problem)
        name = problems[0].name if problems else Path(main.file).stem
        # Grids need no constants, and declaring them first lets `const s = maze.start` work.
        grids = {g.name: self.grid(g) for g in self.of(ast.Grid)}
        for stmt in self.items:
            if isinstance(stmt, ast.Const):
                if stmt.name in self.names:
                    raise CheckError(f"'{stmt.name}' is already defined at {self.spans[stmt.name]}",
                                     self.name_span(stmt, stmt.name))
                self.declare(stmt.name, Entry("pending"), stmt)
        consts = {}
        # The system is checked after the constants: its states and inputs are not names
        # yet, but a constant that reads one is told what it is.
        later = {i.name: "state" if isinstance(i, ast.StateDecl) else "input" for sys in self.of(ast.System)
                 for i in sys.items if isinstance(i, (ast.StateDecl, ast.InputDecl))}
        later.update({i.name: "let" for i in self.of(ast.Let)})
        const_scope = Scope(self.names, frozenset(), "in a constant", self.kind, later)
        for stmt in self.of(ast.Const):
            ir = lower(stmt.expr, const_scope)
            consts[stmt.name] = ir.value
            self.names[stmt.name] = Entry("const", ir.value)
        obstacles = {o.name: self.obstacle(o) for o in self.of(ast.Obstacle)}
        system = self.system()
        self.lets()
        laws, interrupts = self.families()
        modes, named = self.modes(laws, interrupts)
        programs = self.programs(laws, interrupts, modes, named)
        cost = self.cost()
        learn, simulate = check_settings(self.of(ast.Settings), self.scope((), "in a setting"), system.kind,
                                         system.n)
        if learn.prune == "bound" and not bound_pruning_valid(cost):
            item = [i for b in self.of(ast.Settings) if b.kind == "learn" for i in b.items if i.key == "prune"][-1]
            raise err("prune: bound needs costs that are provably non-negative (running, mode and terminal); "
                      "use prune: heuristic to prune anyway", item)
        includes = tuple(i.path for i in main.items if isinstance(i, ast.Include))
        return Model(
            name, main.file, system, consts, laws, interrupts, tuple(modes), named, programs, cost,
            learn, simulate, grids, obstacles, main, dict(self.loaded.sources), includes,
            frozenset(n for n, e in self.names.items() if e.kind != "pending"),
        )

    def lets(self) -> list[LetSlot]:
        """Every ``let``, declared (lowered where first used, so lets may use each other in
        any order); each is lowered here too, so an error in one no one uses still shows."""
        slots = []
        for stmt in self.of(ast.Let):
            slot = LetSlot(stmt, Scope(self.names, LET_READS, f"in let '{stmt.name}'", self.kind))
            self.declare(stmt.name, Entry("let", slot), stmt)
            slots.append(slot)
        for slot in slots:
            lower_let(slot, lower)
        return slots

    def cost(self) -> CostModel:
        blocks = self.of(ast.Cost)
        if len(blocks) > 1:
            raise err(f"a second 'cost' block (the first is at {blocks[0].span})", blocks[1])
        if not blocks:
            return CostModel()
        seen: dict[str, ast.CostItem] = {}
        values = {}
        for item in blocks[0].items:
            if item.key not in COST_KEYS:
                hint = suggest(item.key, COST_KEYS)
                extra = f"; did you mean '{hint}'?" if hint else f" (use {', '.join(COST_KEYS)})"
                raise err(f"unknown cost entry '{item.key}'{extra}", item)
            if item.key in seen:
                raise err(f"a second '{item.key}' entry in the cost block", item)
            seen[item.key] = item
            if item.per is not None and item.key != "discount":
                raise err("only 'discount' takes 'per mode' or 'per time'", item)
            allow = ("state", "input") if item.key == "running" else ("state",) if item.key != "discount" else ()
            ir = lower(item.expr, self.scope(allow, f"in the '{item.key}' cost"))
            want = BOOL if item.key == "goal" else NUM
            if ir.type != want:
                raise err(f"the '{item.key}' cost must be {want}, got {ir.type}", item.expr)
            values[item.key] = ir
        discount, by = 1.0, "mode"
        if "discount" in values:
            item = seen["discount"]
            if not isinstance(values["discount"], Const):
                raise err("discount must be a constant", item.expr)
            discount = float(values["discount"].value)
            if not 0 < discount <= 1:
                raise err(f"discount must be in (0, 1], got {discount:g}", item.expr)
            by = item.per or "mode"
            if by not in ("mode", "time"):
                raise err(f"discount is 'per mode' or 'per time', not 'per {by}'", item)
        return CostModel(values.get("running"), values.get("mode"), values.get("terminal"), values.get("goal"),
                         discount, by, declared=True)


__all__ = ["check", "const"]
