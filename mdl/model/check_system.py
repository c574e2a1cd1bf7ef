"""The checker's dynamical system: states, inputs, flows or steps, clocks."""

from __future__ import annotations

import numpy as np

from ..base.errors import CheckError, Span
from ..base.limits import limit, limit_hint
from ..lang import ast
from .check_common import err, fit_shape
from .ir import (
    Apply,
    Clock,
    Const,
    StateRef,
    SystemModel,
    Type,
    Var,
)
from .typecheck import Entry, lower, static_int


class Systems:
    def system(self) -> SystemModel:
        systems = self.of(ast.System)
        if not systems:
            main = self.loaded.module
            raise CheckError("missing required part: no 'system' block", Span(main.file, 1, 1, 1, 2))
        if len(systems) > 1:
            raise err(f"a second 'system' block (the first is at {systems[0].span})", systems[1])
        sys_ = systems[0]
        self.kind = sys_.kind
        consts = self.scope((), "in an initial state")
        states, inputs, start, ustart = [], [], 0, 0
        x0_parts = []
        for item in sys_.items:
            if isinstance(item, ast.StateDecl):
                init = lower(item.init, consts)
                shape = self._declared_shape(item.size, init, item)
                size = int(np.prod(shape)) if shape else 1
                if start + size > limit("state_size"):
                    raise err(f"the state has more than {limit('state_size')} components with '{item.name}' "
                              f"({start + size}); {limit_hint('state_size')}", item)
                value = np.broadcast_to(init.value, shape).astype(float)
                var = Var(item.name, start, size, shape, item.span)
                self.declare(item.name, Entry("state", var), item)
                states.append(var)
                x0_parts.append(value.reshape(-1))
                start += var.size
            elif isinstance(item, ast.InputDecl):
                size = static_int(item.size, consts, "an input size") if item.size is not None else None
                if size is not None and not 1 <= size <= 10_000:
                    raise err(f"input size must be between 1 and 10000, got {size}", item.size)
                shape = (size,) if size is not None else ()
                var = Var(item.name, ustart, size or 1, shape, item.span)
                self.declare(item.name, Entry("input", var), item)
                inputs.append(var)
                ustart += var.size
        if not states:
            raise err("missing required part: the system declares no 'state'", sys_)
        if not inputs:
            raise err("missing required part: the system declares no 'input' for the laws to set", sys_)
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
            raise err(f"an initial state is a number or a vector, got {init.type}", node.init)
        if not isinstance(init, Const):
            raise err("an initial state must be a constant", node.init)
        if size_expr is None:
            return init.type.shape
        size = static_int(size_expr, self.scope((), "in a size"), "a state size")
        if not 1 <= size <= 10_000:
            raise err(f"state size must be between 1 and 10000, got {size}", size_expr)
        if init.type.shape and init.type.shape != (size,):
            raise err(f"state '{node.name}' has size {size} but its initial value is {init.type}", node.init)
        return (size,)

    def _clock(self, item: ast.ClockDecl, index: int) -> Clock:
        if item.func != "distance":
            raise err(f"a clock is 'distance(...)' of state coordinates, not '{item.func}'", item)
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
                raise err("distance() takes state coordinates, such as p or x[1]", arg)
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
                raise err(f"a {sys_.kind} system is written with '{want}'", item)
            entry = self.names.get(item.name)
            if entry is None or entry.kind != "state":
                raise err(f"'{item.name}' is not a state of the system", item)
            if item.name in found:
                raise err(f"a second {keyword} equation for '{item.name}'", item)
            ir = lower(item.expr, scope)
            var = entry.value
            if ir.type.kind != "num" or (ir.type.shape and ir.type.shape != var.shape):
                raise err(f"'{item.name}' is {Type('num', var.shape)} but its {keyword} equation gives {ir.type}",
                          item.expr)
            found[item.name] = fit_shape(ir, var.shape)
        for var in states:
            if var.name not in found:
                raise err(f"missing required part: no {keyword} equation for state '{var.name}'", sys_)
        return tuple(found[v.name] for v in states)

    # ---- laws and interrupts ------------------------------------------------------------------
