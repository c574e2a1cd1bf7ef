"""The checker's families, laws, interrupts, modes and programs."""

from __future__ import annotations

import itertools

import numpy as np

from ..base.limits import limit, limit_hint
from ..lang import ast
from .check_common import article, err, family_key, fit_shape
from .ir import (
    BOOL,
    InterruptModel,
    LawModel,
    ModeModel,
    ProgramModel,
    RepeatModel,
    Type,
)
from .typecheck import BUILTINS, Entry, lower, static_int, suggest


class Families:
    def _instances(self, family: tuple[ast.FamilyIndex, ...], node):
        if not family:
            return [((), {})]
        ranges = []
        seen = set()
        for f in family:
            if f.name in seen:
                raise err(f"index '{f.name}' appears twice", f)
            seen.add(f.name)
            if f.name in self.names or f.name in BUILTINS:
                raise err(f"index '{f.name}' hides a name defined elsewhere; pick another", f)
            scope = self.scope((), "in a family range")
            lo, hi = static_int(f.lo, scope, "a range bound"), static_int(f.hi, scope, "a range bound")
            if hi < lo:
                raise err(f"empty range {lo}..{hi}", f)
            if hi - lo + 1 > limit("family"):
                raise err(f"family of {hi - lo + 1} members; {limit_hint('family')}", f)
            ranges.append(range(lo, hi + 1))
        total = int(np.prod([len(r) for r in ranges]))
        if total > limit("family"):
            raise err(f"family of {total} members; {limit_hint('family')}", node)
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
                        raise err(f"'{a.name}' is not an input of the system", a)
                    if a.name in assigned:
                        raise err(f"input '{a.name}' is assigned twice", a)
                    ir = lower(a.expr, scope)
                    shape = inputs[a.name].shape
                    if ir.type.kind != "num" or (ir.type.shape and ir.type.shape != shape):
                        raise err(f"input '{a.name}' is {Type('num', shape)}, the law gives {ir.type}", a.expr)
                    assigned[a.name] = fit_shape(ir, shape)
                for name in inputs:
                    if name not in assigned:
                        raise err(f"law '{stmt.name}' does not assign input '{name}'", stmt)
                key = family_key(stmt.name, idx)
                laws[key] = LawModel(key, tuple(assigned[n] for n in inputs), stmt.span)
        for stmt in self.of(ast.Interrupt):
            base = self.scope(("state", "input", "clock"), "in an interrupt")
            for idx, extra in self._instances(stmt.family, stmt):
                ir = lower(stmt.cond, base.with_names(extra))
                if ir.type != BOOL:
                    raise err(f"an interrupt is a condition, got {ir.type}", stmt.cond)
                key = family_key(stmt.name, idx)
                interrupts[key] = InterruptModel(key, ir, stmt.edge, stmt.span)
        return laws, interrupts

    def _system_inputs(self):
        return [e.value for e in self.names.values() if e.kind == "input"]

    # ---- modes and programs -------------------------------------------------------------------
    def _resolve(self, ref: ast.Ref, kind: str, table: dict, allow_range: bool) -> list[str]:
        entry = self.names.get(ref.name)
        if entry is None:
            hint = suggest(ref.name, [n for n, e in self.names.items() if e.kind == kind])
            extra = f"; did you mean '{hint}'?" if hint else ""
            raise err(f"undefined {kind} '{ref.name}'{extra}", ref)
        if entry.kind != kind:
            raise err(f"'{ref.name}' is {article(entry.kind)}, not {article(kind)}", ref)
        decl = entry.value
        family = decl.family
        if not ref.indices:
            if not family:
                return [ref.name]
            if not allow_range:
                raise err(f"'{ref.name}' is a family; name one member, as {ref.name}[{family[0].name}]", ref)
            return [k for k in table if k.startswith(ref.name + "[")]
        if len(ref.indices) != len(family):
            if not family:
                raise err(f"'{ref.name}' is not a family and takes no index", ref)
            raise err(f"'{ref.name}' takes {len(family)} index{'es' if len(family) > 1 else ''}, "
                      f"got {len(ref.indices)}", ref)
        scope = self.scope((), "in a mode")
        choices = []
        for item, f in zip(ref.indices, family):
            lo = static_int(f.lo, scope, "a range bound")
            hi = static_int(f.hi, scope, "a range bound")
            if isinstance(item, ast.Slice):
                if not allow_range:
                    raise err("a range of modes is only allowed in 'modes'", item)
                a, b = static_int(item.lo, scope, "a range bound"), static_int(item.hi, scope, "a range bound")
                if b < a:
                    raise err(f"empty range {a}..{b}", item)
                # The bounds first: a range past the family would otherwise be built whole.
                for v in (a, b):
                    if not lo <= v <= hi:
                        raise err(f"index {v} is out of range {lo}..{hi} of '{ref.name}'", item)
                values = list(range(a, b + 1))
            else:
                values = [static_int(item, scope, "a family index")]
            for v in values:
                if not lo <= v <= hi:
                    raise err(f"index {v} is out of range {lo}..{hi} of '{ref.name}'", item)
            choices.append(values)
        return [family_key(ref.name, idx) for idx in itertools.product(*choices)]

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
                    law_refs, xi_refs = (((s.law,), (s.interrupt,)) if isinstance(s, ast.Pair)
                                         else (s.laws, s.interrupts))
                    ks = [k for r in law_refs for k in self._resolve(r, "law", laws, True)]
                    xs = [k for r in xi_refs for k in self._resolve(r, "interrupt", interrupts, True)]
                    if len(ks) * len(xs) + len(modes) > limit("family"):
                        raise err(f"more than {limit('family')} modes; {limit_hint('family')}", s)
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
                    raise err(f"undefined mode '{item.name}'", item)
                if entry.kind != "mode":
                    raise err(f"'{item.name}' is {article(entry.kind)}, not a mode", item)
                return entry.value
            count = static_int(item.count, self.scope((), "in a repeat count"), "a repeat count")
            if not 0 <= count <= limit("repeat"):
                raise err(f"repeat count must be between 0 and {limit('repeat')}, got {count}; "
                           f"{limit_hint('repeat')}", item.count)
            return RepeatModel(count, tuple(step(i) for i in item.items))

        return {s.name: ProgramModel(s.name, tuple(step(i) for i in s.items), s.span) for s in self.of(ast.Program)}

    # ---- cost ---------------------------------------------------------------------------------
