"""Syntax tree to checked model: declarations, the system, families, modes, programs."""

from __future__ import annotations

import difflib
import itertools
import re
from pathlib import Path

import numpy as np

from ..lang import ast
from ..base.errors import CheckError, MdlError, Span
from ..base.limits import limit, limit_hint
from ..lang.loader import Loaded, load
from .ir import (
    BOOL, NUM, Clock, CostModel, GridModel, InterruptModel, LawModel, Model, ModeModel,
    ObstacleModel, ProgramModel, RepeatModel, StateRef, SystemModel, Type, Var, Apply, Const,
)
from .settings import check_settings
from .typecheck import BUILTINS, KEYWORDS, Entry, Scope, const, lower, static_int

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
        return _Checker(loaded).run()
    except MdlError as err:
        if err.span is not None and err.source is None:
            err.source = loaded.sources.get(err.span.file)
        raise


def _err(message: str, node) -> CheckError:
    return CheckError(message, node.span)


def _fit(ir, shape: tuple[int, ...]):
    """A scalar given for a vector variable, as that vector (``u = 0`` for ``input u[2]``).

    The model promises one expression per variable with the variable's shape; a bare scalar
    used to stay (), so its compiled law returned (B,) where (B, n) was due.
    """
    if ir.type.shape == shape:
        return ir
    if isinstance(ir, Const):
        return Const(np.broadcast_to(ir.value, shape).astype(float), Type("num", shape))
    return Apply("stack", (ir,) * shape[0], Type("num", shape))


def _a(noun: str) -> str:
    return f"an {noun}" if noun[:1] in "aeiou" else f"a {noun}"


def _key(name: str, indices: tuple[int, ...]) -> str:
    return f"{name}[{', '.join(map(str, indices))}]" if indices else name


class _Checker:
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
        for stmt in self.of(ast.Const):
            ir = lower(stmt.expr, self.scope((), "in a constant"))
            consts[stmt.name] = ir.value
            self.names[stmt.name] = Entry("const", ir.value)
        obstacles = {o.name: self.obstacle(o) for o in self.of(ast.Obstacle)}
        system = self.system()
        laws, interrupts = self.families()
        modes, named = self.modes(laws, interrupts)
        programs = self.programs(laws, interrupts, modes, named)
        cost = self.cost()
        learn, simulate = check_settings(self.of(ast.Settings), self.scope((), "in a setting"), system.kind)
        includes = tuple(i.path for i in main.items if isinstance(i, ast.Include))
        return Model(
            name, main.file, system, consts, laws, interrupts, tuple(modes), named, programs, cost,
            learn, simulate, grids, obstacles, main, dict(self.loaded.sources), includes,
        )

    # ---- worlds ------------------------------------------------------------------------------
    def grid(self, g: ast.Grid) -> GridModel:
        rows = g.rows
        width = len(rows[0])
        if width == 0:
            raise _err("grid rows must not be empty", g)
        if width * len(rows) > limit("grid_cells"):
            raise _err(f"grid has {width * len(rows)} cells; {limit_hint('grid_cells')}", g)
        marks: dict[str, tuple[int, int]] = {}
        cells = np.zeros((width, len(rows)), dtype=bool)
        for r, row in enumerate(rows):
            if len(row) != width:
                raise _err(f"grid row {r + 1} has {len(row)} cells, the first has {width}", g)
            x2 = len(rows) - 1 - r  # the last row is x2 = 0, as on a map
            for x1, ch in enumerate(row):
                if ch not in ".#SG":
                    raise _err(f"grid cell {ch!r} in row {r + 1}: use '.', '#', 'S' (start) or 'G' (goal)", g)
                if ch in "SG":
                    if ch in marks:
                        raise _err(f"grid has more than one '{ch}' cell", g)
                    marks[ch] = (x1, x2)
                cells[x1, x2] = ch == "#"
        model = GridModel(g.name, cells, marks.get("S"), marks.get("G"), g.span)
        self.declare(g.name, Entry("grid", model), g)
        return model

    def _point(self, expr, what: str) -> np.ndarray:
        ir = lower(expr, self.scope((), "in an obstacle"))
        if ir.type != Type("num", (2,)):
            raise _err(f"{what} must be a 2-vector, got {ir.type}", expr)
        return ir.value

    def obstacle(self, o: ast.Obstacle) -> ObstacleModel:
        polygons = []
        for shape in o.shapes:
            if shape.kind == "rect":
                if len(shape.args) != 2:
                    raise _err("rect() takes two corners: rect([x1, y1], [x2, y2])", shape)
                a, b = (self._point(x, "a corner") for x in shape.args)
                lo, hi = np.minimum(a, b), np.maximum(a, b)
                if np.any(hi <= lo):
                    raise _err("rect() has zero width or height", shape)
                polygons.append(np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]]))
            elif shape.kind == "polygon":
                if len(shape.args) < 3:
                    raise _err("polygon() takes at least three vertices", shape)
                polygons.append(np.array([self._point(x, "a vertex") for x in shape.args]))
            elif shape.kind == "circle":
                if len(shape.args) != 2:
                    raise _err("circle() takes a centre and a radius: circle([x, y], r)", shape)
                c = self._point(shape.args[0], "the centre")
                r = lower(shape.args[1], self.scope((), "in an obstacle"))
                if r.type != NUM or float(r.value) <= 0:
                    raise _err("the radius must be a positive number", shape.args[1])
                ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
                polygons.append(c + float(r.value) * np.stack([np.cos(ang), np.sin(ang)], axis=1))
            else:
                raise _err(f"unknown shape '{shape.kind}' (use rect, polygon or circle)", shape)
        model = ObstacleModel(o.name, tuple(polygons), o.span)
        self.declare(o.name, Entry("obstacle", model), o)
        return model

    # ---- the system --------------------------------------------------------------------------
    def system(self) -> SystemModel:
        systems = self.of(ast.System)
        if not systems:
            main = self.loaded.module
            raise CheckError("missing required part: no 'system' block", Span(main.file, 1, 1, 1, 2))
        if len(systems) > 1:
            raise _err(f"a second 'system' block (the first is at {systems[0].span})", systems[1])
        sys_ = systems[0]
        self.kind = sys_.kind
        consts = self.scope((), "in an initial state")
        states, inputs, start, ustart = [], [], 0, 0
        x0_parts = []
        for item in sys_.items:
            if isinstance(item, ast.StateDecl):
                init = lower(item.init, consts)
                shape = self._declared_shape(item.size, init, item)
                value = np.broadcast_to(init.value, shape).astype(float)
                var = Var(item.name, start, int(np.prod(shape)) if shape else 1, shape, item.span)
                self.declare(item.name, Entry("state", var), item)
                states.append(var)
                x0_parts.append(value.reshape(-1))
                start += var.size
            elif isinstance(item, ast.InputDecl):
                size = static_int(item.size, consts, "an input size") if item.size is not None else None
                if size is not None and not 1 <= size <= 10_000:
                    raise _err(f"input size must be between 1 and 10000, got {size}", item.size)
                shape = (size,) if size is not None else ()
                var = Var(item.name, ustart, size or 1, shape, item.span)
                self.declare(item.name, Entry("input", var), item)
                inputs.append(var)
                ustart += var.size
        if not states:
            raise _err("missing required part: the system declares no 'state'", sys_)
        if not inputs:
            raise _err("missing required part: the system declares no 'input' for the laws to set", sys_)
        clocks = [Clock("t", "time") if sys_.kind == "continuous" else Clock("steps", "steps"),
                  Clock("dist", "distance", tuple(range(start)))]
        for k, c in enumerate(clocks):
            self.names[c.name] = Entry("clock", k)
        for item in sys_.items:
            if isinstance(item, ast.ClockDecl):
                # declare(), not setdefault: a clock named like a constant, a built-in clock
                # or an earlier clock used to be dropped silently, the other meaning winning.
                clock = self._clock(item, len(clocks))
                self.declare(item.name, Entry("clock", len(clocks)), item)
                clocks.append(clock)
        flows = self._flows(sys_, states)
        return SystemModel(sys_.kind, tuple(states), tuple(inputs), np.concatenate(x0_parts), flows, tuple(clocks))

    def _declared_shape(self, size_expr, init, node) -> tuple[int, ...]:
        if init.type.kind != "num" or len(init.type.shape) > 1:
            raise _err(f"an initial state is a number or a vector, got {init.type}", node.init)
        if not isinstance(init, Const):
            raise _err("an initial state must be a constant", node.init)
        if size_expr is None:
            return init.type.shape
        size = static_int(size_expr, self.scope((), "in a size"), "a state size")
        if not 1 <= size <= 10_000:
            raise _err(f"state size must be between 1 and 10000, got {size}", size_expr)
        if init.type.shape and init.type.shape != (size,):
            raise _err(f"state '{node.name}' has size {size} but its initial value is {init.type}", node.init)
        return (size,)

    def _clock(self, item: ast.ClockDecl, index: int) -> Clock:
        if item.func != "distance":
            raise _err(f"a clock is 'distance(...)' of state coordinates, not '{item.func}'", item)
        coords: list[int] = []
        scope = self.scope(("state",), "in a clock")
        for arg in item.args:
            ir = lower(arg, scope)
            if isinstance(ir, StateRef):
                coords.extend(range(ir.start, ir.start + (ir.type.shape[0] if ir.type.shape else 1)))
            elif isinstance(ir, Apply) and ir.op == "index" and isinstance(ir.args[0], StateRef) and len(ir.data) == 1:
                p = ir.data[0]
                base = ir.args[0].start
                coords.extend(range(base + p[0], base + p[1]) if isinstance(p, tuple) else [base + p])
            else:
                raise _err("distance() takes state coordinates, such as p or x[1]", arg)
        return Clock(item.name, "distance", tuple(coords))

    def _flows(self, sys_: ast.System, states: list[Var]):
        keyword = "next" if sys_.kind == "discrete" else "flow"
        found: dict[str, object] = {}
        scope = self.scope(("state", "input"), f"in a {keyword} equation")
        for item in sys_.items:
            if not isinstance(item, ast.Flow):
                continue
            if item.discrete != (sys_.kind == "discrete"):
                want = "next x = ..." if sys_.kind == "discrete" else "flow x' = ..."
                raise _err(f"a {sys_.kind} system is written with '{want}'", item)
            entry = self.names.get(item.name)
            if entry is None or entry.kind != "state":
                raise _err(f"'{item.name}' is not a state of the system", item)
            if item.name in found:
                raise _err(f"a second {keyword} equation for '{item.name}'", item)
            ir = lower(item.expr, scope)
            var = entry.value
            if ir.type.kind != "num" or (ir.type.shape and ir.type.shape != var.shape):
                raise _err(f"'{item.name}' is {Type('num', var.shape)} but its {keyword} equation gives {ir.type}", item.expr)
            found[item.name] = _fit(ir, var.shape)
        for var in states:
            if var.name not in found:
                raise _err(f"missing required part: no {keyword} equation for state '{var.name}'", sys_)
        return tuple(found[v.name] for v in states)

    # ---- laws and interrupts ------------------------------------------------------------------
    def _instances(self, family: tuple[ast.FamilyIndex, ...], node):
        if not family:
            return [((), {})]
        ranges = []
        seen = set()
        for f in family:
            if f.name in seen:
                raise _err(f"index '{f.name}' appears twice", f)
            seen.add(f.name)
            if f.name in self.names or f.name in BUILTINS:
                raise _err(f"index '{f.name}' hides a name defined elsewhere; pick another", f)
            scope = self.scope((), "in a family range")
            lo, hi = static_int(f.lo, scope, "a range bound"), static_int(f.hi, scope, "a range bound")
            if hi < lo:
                raise _err(f"empty range {lo}..{hi}", f)
            if hi - lo + 1 > limit("family"):
                raise _err(f"family of {hi - lo + 1} members; {limit_hint('family')}", f)
            ranges.append(range(lo, hi + 1))
        total = int(np.prod([len(r) for r in ranges]))
        if total > limit("family"):
            raise _err(f"family of {total} members; {limit_hint('family')}", node)
        names = [f.name for f in family]
        return [(idx, {n: Entry("index", v) for n, v in zip(names, idx)}) for idx in itertools.product(*ranges)]

    def families(self):
        laws, interrupts = {}, {}
        for stmt in self.items:
            if isinstance(stmt, ast.Law):
                self.declare(stmt.name, Entry("law", stmt), stmt)
            elif isinstance(stmt, ast.Interrupt):
                self.declare(stmt.name, Entry("interrupt", stmt), stmt)
        inputs = {v.name: v for v in self._system_inputs()}
        for stmt in self.of(ast.Law):
            base = self.scope(("state",), "in a law (a law is a function of the state)")
            for idx, extra in self._instances(stmt.family, stmt):
                scope = base.with_names(extra)
                assigned = {}
                for a in stmt.assigns:
                    if a.name not in inputs:
                        raise _err(f"'{a.name}' is not an input of the system", a)
                    if a.name in assigned:
                        raise _err(f"input '{a.name}' is assigned twice", a)
                    ir = lower(a.expr, scope)
                    shape = inputs[a.name].shape
                    if ir.type.kind != "num" or (ir.type.shape and ir.type.shape != shape):
                        raise _err(f"input '{a.name}' is {Type('num', shape)}, the law gives {ir.type}", a.expr)
                    assigned[a.name] = _fit(ir, shape)
                for name in inputs:
                    if name not in assigned:
                        raise _err(f"law '{stmt.name}' does not assign input '{name}'", stmt)
                key = _key(stmt.name, idx)
                laws[key] = LawModel(key, tuple(assigned[n] for n in inputs), stmt.span)
        for stmt in self.of(ast.Interrupt):
            base = self.scope(("state", "input", "clock"), "in an interrupt")
            for idx, extra in self._instances(stmt.family, stmt):
                ir = lower(stmt.cond, base.with_names(extra))
                if ir.type != BOOL:
                    raise _err(f"an interrupt is a condition, got {ir.type}", stmt.cond)
                key = _key(stmt.name, idx)
                interrupts[key] = InterruptModel(key, ir, stmt.edge, stmt.span)
        return laws, interrupts

    def _system_inputs(self):
        return [e.value for e in self.names.values() if e.kind == "input"]

    # ---- modes and programs -------------------------------------------------------------------
    def _resolve(self, ref: ast.Ref, kind: str, table: dict, allow_range: bool) -> list[str]:
        entry = self.names.get(ref.name)
        if entry is None:
            hint = difflib.get_close_matches(ref.name, [n for n, e in self.names.items() if e.kind == kind], n=1)
            extra = f"; did you mean '{hint[0]}'?" if hint else ""
            raise _err(f"undefined {kind} '{ref.name}'{extra}", ref)
        if entry.kind != kind:
            raise _err(f"'{ref.name}' is {_a(entry.kind)}, not {_a(kind)}", ref)
        decl = entry.value
        family = decl.family
        if not ref.indices:
            if not family:
                return [ref.name]
            if not allow_range:
                raise _err(f"'{ref.name}' is a family; name one member, as {ref.name}[{family[0].name}]", ref)
            return [k for k in table if k.startswith(ref.name + "[")]
        if len(ref.indices) != len(family):
            if not family:
                raise _err(f"'{ref.name}' is not a family and takes no index", ref)
            raise _err(f"'{ref.name}' takes {len(family)} index{'es' if len(family) > 1 else ''}, got {len(ref.indices)}", ref)
        scope = self.scope((), "in a mode")
        choices = []
        for item, f in zip(ref.indices, family):
            lo = static_int(f.lo, scope, "a range bound")
            hi = static_int(f.hi, scope, "a range bound")
            if isinstance(item, ast.Slice):
                if not allow_range:
                    raise _err("a range of modes is only allowed in 'modes'", item)
                a, b = static_int(item.lo, scope, "a range bound"), static_int(item.hi, scope, "a range bound")
                if b < a:
                    raise _err(f"empty range {a}..{b}", item)
                # The bounds first: a range past the family would otherwise be built whole.
                for v in (a, b):
                    if not lo <= v <= hi:
                        raise _err(f"index {v} is out of range {lo}..{hi} of '{ref.name}'", item)
                values = list(range(a, b + 1))
            else:
                values = [static_int(item, scope, "a family index")]
            for v in values:
                if not lo <= v <= hi:
                    raise _err(f"index {v} is out of range {lo}..{hi} of '{ref.name}'", item)
            choices.append(values)
        return [_key(ref.name, idx) for idx in itertools.product(*choices)]

    def modes(self, laws, interrupts):
        modes: dict[str, ModeModel] = {}
        named: dict[str, ModeModel] = {}
        for stmt in self.items:
            if isinstance(stmt, ast.ModeDecl):
                law = self._resolve(stmt.pair.law, "law", laws, False)[0]
                xi = self._resolve(stmt.pair.interrupt, "interrupt", interrupts, False)[0]
                mode = ModeModel(laws[law], interrupts[xi], stmt.name)
                self.declare(stmt.name, Entry("mode", mode), stmt)
                named[stmt.name] = mode
                modes.setdefault(mode.key, mode)
            elif isinstance(stmt, ast.ModesDecl):
                for s in stmt.sets:
                    law_refs, xi_refs = ((s.law,), (s.interrupt,)) if isinstance(s, ast.Pair) else (s.laws, s.interrupts)
                    ks = [k for r in law_refs for k in self._resolve(r, "law", laws, True)]
                    xs = [k for r in xi_refs for k in self._resolve(r, "interrupt", interrupts, True)]
                    if len(ks) * len(xs) + len(modes) > limit("family"):
                        raise _err(f"more than {limit('family')} modes; {limit_hint('family')}", s)
                    for k, x in itertools.product(ks, xs):
                        mode = ModeModel(laws[k], interrupts[x])
                        modes.setdefault(mode.key, mode)
        return list(modes.values()), named

    def programs(self, laws, interrupts, modes, named):
        by_key = {m.key: m for m in modes}
        for stmt in self.of(ast.Program):
            self.declare(stmt.name, Entry("program", stmt), stmt)

        def step(item):
            if isinstance(item, ast.Pair):
                law = self._resolve(item.law, "law", laws, False)[0]
                xi = self._resolve(item.interrupt, "interrupt", interrupts, False)[0]
                mode = ModeModel(laws[law], interrupts[xi])
                return by_key.get(mode.key, mode)
            if isinstance(item, ast.NamedMode):
                entry = self.names.get(item.name)
                if entry is None:
                    raise _err(f"undefined mode '{item.name}'", item)
                if entry.kind != "mode":
                    raise _err(f"'{item.name}' is {_a(entry.kind)}, not a mode", item)
                return entry.value
            count = static_int(item.count, self.scope((), "in a repeat count"), "a repeat count")
            if not 0 <= count <= limit("repeat"):
                raise _err(f"repeat count must be between 0 and {limit('repeat')}, got {count}; "
                           f"{limit_hint('repeat')}", item.count)
            return RepeatModel(count, tuple(step(i) for i in item.items))

        return {s.name: ProgramModel(s.name, tuple(step(i) for i in s.items), s.span) for s in self.of(ast.Program)}

    # ---- cost ---------------------------------------------------------------------------------
    def cost(self) -> CostModel:
        blocks = self.of(ast.Cost)
        if len(blocks) > 1:
            raise _err(f"a second 'cost' block (the first is at {blocks[0].span})", blocks[1])
        if not blocks:
            return CostModel()
        seen: dict[str, ast.CostItem] = {}
        values = {}
        for item in blocks[0].items:
            if item.key not in COST_KEYS:
                hint = difflib.get_close_matches(item.key, COST_KEYS, n=1)
                extra = f"; did you mean '{hint[0]}'?" if hint else f" (use {', '.join(COST_KEYS)})"
                raise _err(f"unknown cost entry '{item.key}'{extra}", item)
            if item.key in seen:
                raise _err(f"a second '{item.key}' entry in the cost block", item)
            seen[item.key] = item
            if item.per is not None and item.key != "discount":
                raise _err("only 'discount' takes 'per mode' or 'per time'", item)
            allow = ("state", "input") if item.key == "running" else ("state",) if item.key != "discount" else ()
            ir = lower(item.expr, self.scope(allow, f"in the '{item.key}' cost"))
            want = BOOL if item.key == "goal" else NUM
            if ir.type != want:
                raise _err(f"the '{item.key}' cost must be {want}, got {ir.type}", item.expr)
            values[item.key] = ir
        discount, by = 1.0, "mode"
        if "discount" in values:
            item = seen["discount"]
            if not isinstance(values["discount"], Const):
                raise _err("discount must be a constant", item.expr)
            discount = float(values["discount"].value)
            if not 0 < discount <= 1:
                raise _err(f"discount must be in (0, 1], got {discount:g}", item.expr)
            by = item.per or "mode"
            if by not in ("mode", "time"):
                raise _err(f"discount is 'per mode' or 'per time', not 'per {by}'", item)
        return CostModel(values.get("running"), values.get("mode"), values.get("terminal"), values.get("goal"), discount, by)


__all__ = ["check", "const"]
