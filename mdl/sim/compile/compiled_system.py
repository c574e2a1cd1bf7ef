"""A checked model compiled for simulation: per mode, the closed loop and its interrupt.

For each mode the simulator needs the augmented state ``Y = [x, t, clocks..., cost,
locks...]`` and its vector field, the interrupt as a condition and as a level function
(margin), and, when the closed loop is affine, the matrix of its flow.  Two forms of each
are built here, once per model: machine code for the compiled core (the tapes of
mdl/sim/compile/tape.py, and tape_step.py for a discrete mode's step, compiled by
mdl/sim/compile/native.py), which runs every mode, and the batched numpy closures of
mdl/sim/compile/closures.py, which evaluate costs and goals at sampled states, and give the
complex-step derivatives of the sensitivity analysis and the contours of plots.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ...model.ir import BOOL, NUM, Apply, ClockRef, Const, InputRef, Model, ModeModel, uses, walk
from ...model.optable import closed_loop_degree, input_degrees
from . import native
from .affine_flow import AffineFlow
from .closures import Fn, compile_expr, compile_margin
from .tape import Code, breaks_code, field_code, field_level_code, level_code
from .tape_step import next_code, step_code


def _concat(fns: list[Fn], sizes: list[int]) -> Fn:
    """Join per-variable callables into one returning a (B, total) array.

    A scalar expression given for a vector variable broadcasts over its components.
    """

    def columns(p, B, size):
        p = p[:, None] if p.ndim == 1 else p
        return np.broadcast_to(p, (B, size))

    if len(fns) == 1:
        (f,), (size,) = fns, sizes
        return lambda X, U=None, C=None: columns(f(X, U, C), X.shape[0], size)

    def joined(X, U=None, C=None):
        B = X.shape[0]
        return np.concatenate([columns(f(X, U, C), B, s) for f, s in zip(fns, sizes)], axis=1)

    return joined


@dataclass(frozen=True, kw_only=True)
class Layout:
    """Where things live in the augmented state Y of one mode.

    ``columns`` says what each column of Y is, in order, as (kind, index): ("state", i)
    component i of the state, ("time", 0) the time in the mode, ("distance", k) model clock
    k integrated along the flow (the speed of its coordinates), ("cost", 0) the running
    cost's integral, ("lock", i) the branch condition i of the running cost is locked to.
    Every form of the field (the tapes, the numpy closures, the variational equation of
    mdl/analysis) is written column by column from it.
    """

    n: int  # state dimension
    clock_cols: tuple[int, ...]  # column of each model clock in Y (t at n, then integrals)
    integral_clocks: tuple[int, ...]  # model clock indices integrated along the flow
    cost_col: int | None  # running cost integral, when the problem has one
    width: int
    lock_cols: tuple[int, ...] = ()  # the branch each condition of the running cost is locked to
    columns: tuple[tuple[str, int], ...] = ()

    @classmethod
    def plan(cls, n: int, clocks: int, integral: tuple[int, ...], running: bool, tests: int) -> Layout:
        """The layout of a mode: the state, the time, the ``integral`` clocks (of
        ``clocks``), then with a running cost its integral and one lock per test."""
        columns = [("state", i) for i in range(n)] + [("time", 0)] + [("distance", k) for k in integral]
        if running:
            columns += [("cost", 0)] + [("lock", i) for i in range(tests)]
        at = {c: j for j, c in enumerate(columns)}
        return cls(n=n, clock_cols=tuple(at.get(("distance", k), n) for k in range(clocks)), integral_clocks=integral,
                   cost_col=at.get(("cost", 0)), width=len(columns),
                   lock_cols=tuple(at[("lock", i)] for i in range(tests if running else 0)), columns=tuple(columns))

    def of(self, *kinds: str) -> list[int]:
        """The columns of the given kinds (of ``columns``), in order."""
        return [j for j, (kind, _) in enumerate(self.columns) if kind in kinds]


class CompiledMode:
    """One mode (law, interrupt) ready for the simulator."""

    def __init__(self, system: CompiledSystem, mode: ModeModel):
        self.system = system
        self.mode = mode
        self.law = system.law_fn(mode.law.key)
        ir = mode.interrupt.cond
        self.guard = compile_expr(ir)
        self.margin = compile_margin(ir)
        self.edge = mode.interrupt.edge or system.model.simulate.semantics == "edge"
        clocks_used = {c.index for c in _clock_refs(ir)}
        model = system.model
        self.uses_input = uses(ir, (InputRef,))
        integral = tuple(k for k in sorted(clocks_used) if model.system.clocks[k].kind == "distance")
        self.layout = Layout.plan(model.system.n, len(model.system.clocks), integral, system.running is not None,
                                  len(system.running_test_irs))
        self.affine = self._affine_matrix()
        self._affine_flows: dict[float, AffineFlow] = {}  # by time limit (the step's cap)
        self._native = None

    def codes(self) -> tuple[Code, Code, Code, Code]:
        """The tapes and constants of the mode's field, level function, breaks, and field
        and level function together (the order of core/model_calls.py).  A discrete mode's
        field is its step, the row it lands on, and its field and level function the step
        with the interrupt's truth where it lands (compile/tape_step.py)."""
        model = self.system.model
        lay = self.layout
        law, cond = self.mode.law, self.mode.interrupt.cond
        running = None
        if lay.cost_col is not None:
            running = self.system.running_locked_ir if lay.lock_cols else model.cost.running
        tests = self.system.running_test_irs if lay.lock_cols else ()
        if not model.system.continuous:
            return (next_code(model, law, lay, running), level_code(model, law, cond, lay),
                    breaks_code(model, law, (), lay), step_code(model, law, cond, lay, running, self.uses_input))
        return (field_code(model, law, lay, running), level_code(model, law, cond, lay),
                breaks_code(model, law, tests, lay), field_level_code(model, law, cond, lay, running))

    @property
    def native(self) -> tuple:
        """``md`` of the core: eight addresses, of the functions and of their constants (core/model_calls.py)."""
        if self._native is None:
            self.system.compile_native([self])
        return self._native

    @cached_property
    def straight(self):
        """The plan of mdl/sim/compile/straight_plan.py when the mode moves at constant velocity through
        walls and stops by a clock (the continuous maze), else None."""
        from .straight_plan import plan

        return plan(self)

    def affine_flow(self, time_limit: float) -> AffineFlow:
        flow = self._affine_flows.get(time_limit)  # e^{Mh} and the eigen-decomposition
        if flow is None:
            flow = self._affine_flows[time_limit] = AffineFlow(self.affine, time_limit)
        return flow

    def _affine_matrix(self) -> np.ndarray | None:
        """M with Y' = M [Y; 1] when the augmented closed loop is affine, else None."""
        sysm = self.system.model.system
        if not sysm.continuous or self.layout.width != sysm.n + 1:
            return None
        if max(d for _, d in input_degrees(sysm, self.mode.law)) > 1 or closed_loop_degree(sysm, self.mode.law) > 1:
            return None
        n = sysm.n
        pts = np.vstack([np.zeros(n), np.eye(n)])
        F = self.closed_loop(pts)
        b = F[0]
        A = (F[1:] - b).T
        M = np.zeros((n + 2, n + 2))
        M[:n, :n] = A
        M[:n, n + 1] = b
        M[n, n + 1] = 1.0  # t' = 1
        return M

    def closed_loop(self, X: np.ndarray) -> np.ndarray:
        """f(x, kappa(x)) for a batch X (B, n)."""
        U = self.law(X)
        return self.system.flow(X, U, None)

    def field(self, Y: np.ndarray) -> np.ndarray:
        """The augmented vector field dY/dt (B, width)."""
        lay = self.layout
        X = Y[:, : lay.n]
        # Conditions read their locked branch, so the integrand is smooth in a step.
        locks = Y[:, list(lay.lock_cols)] if lay.lock_cols else None
        return self.rates(X, self.law(X), lay.columns, "locked" if locks is not None else "plain", locks,
                          Y[:, lay.n])

    def rates(self, X: np.ndarray, U: np.ndarray, columns, running: str = "plain", locks=None, t=0.0) -> np.ndarray:
        """d/dt of the ``columns`` (of ``Layout.columns``) at states X with inputs U: (B, len).

        ``running`` is the running cost's rate: "plain" (the cost as written), "locked"
        (its conditions read from ``locks``, (B, tests)) or "zero"; at time ``t`` of the
        mode (a number or (B,)) it is weighted by a discount per time (CostModel.log_rate).
        """
        B = X.shape[0]
        F = self.system.flow(X, U, None)
        cols = []
        for kind, i in columns:
            if kind == "state":
                cols.append(F[:, i:i + 1])
            elif kind == "time":
                cols.append(np.ones((B, 1), dtype=X.dtype))
            elif kind == "distance":
                Fc = F[:, list(self.system.model.system.clocks[i].coords)]
                cols.append(np.sqrt(np.sum(Fc * Fc, axis=1))[:, None])
            elif kind == "cost" and running != "zero":
                run = (self.system.running_locked(X, U, locks) if running == "locked"
                       else self.system.running(X, U, None))
                if self.system.model.cost.log_rate is not None:
                    run = run * self.system.model.cost.in_mode(t)
                cols.append(np.asarray(run).reshape(B, 1))
            else:  # a lock column, or the cost's when its rate is zero
                cols.append(np.zeros((B, 1), dtype=X.dtype))
        return np.concatenate(cols, axis=1)

    def clocks(self, Y: np.ndarray) -> np.ndarray:
        return Y[:, list(self.layout.clock_cols)]

    def _args(self, Y):
        X = Y[:, : self.layout.n]
        return X, (self.law(X) if self.uses_input else None), self.clocks(Y)

    def holds(self, Y: np.ndarray) -> np.ndarray:
        return np.asarray(self.guard(*self._args(Y)), dtype=bool)

    def level(self, Y: np.ndarray) -> np.ndarray:
        return self.margin(*self._args(Y))

    def level_rate(self, Y: np.ndarray) -> np.ndarray:
        """d(margin)/dt along the flow: the Lie derivative L_f g of the interrupt surface."""
        V = self.field(Y)
        h = 1e-30
        return np.imag(self.level(Y + 1j * h * V)) / h


def _cond_tests(ir) -> list:
    """The tests of the if-then-else expressions in ``ir``, outermost first, each once."""
    out: list = []
    for node in walk(ir):
        if (isinstance(node, Apply) and node.op == "cond" and not isinstance(node.args[0], Const)
                and not any(t is node.args[0] for t in out)):
            out.append(node.args[0])
    return out


def _locked(ir, tests: list):
    """``ir`` with test i of ``tests`` replaced by "lock column i > 0.5" (a ClockRef)."""
    if not isinstance(ir, Apply):
        return ir
    if ir.op == "cond":
        for i, t in enumerate(tests):
            if ir.args[0] is t:
                test = Apply("cmp", (ClockRef(i), Const(np.asarray(0.5), NUM)), BOOL, ">")
                return Apply("cond", (test, _locked(ir.args[1], tests), _locked(ir.args[2], tests)), ir.type)
    return Apply(ir.op, tuple(_locked(a, tests) for a in ir.args), ir.type, ir.data)


def _clock_refs(ir):
    return (node for node in walk(ir) if isinstance(node, ClockRef))


class CompiledSystem:
    """The compiled callables of a whole model, shared by all of its modes."""

    @classmethod
    def of(cls, model: Model, system: CompiledSystem | None = None) -> CompiledSystem:
        """``system`` when the caller has compiled the model already (every stage takes one:
        a Problem compiles once), else the model compiled now."""
        return system if system is not None else cls(model)

    def __init__(self, model: Model):
        self.model = model
        sysm = model.system
        self.flow = _concat([compile_expr(f) for f in sysm.flow], [v.size for v in sysm.states])
        cost = model.cost
        self.running = compile_expr(cost.running) if cost.running is not None else None
        # An if-then-else in the running cost makes the integrand jump; the simulator
        # locks each test's branch per integrator step and ends steps where one changes.
        tests = _cond_tests(cost.running) if cost.running is not None and sysm.continuous else []
        self.running_test_irs = tuple(tests)
        self.running_locked_ir = _locked(cost.running, tests) if tests else None
        self.running_locked = compile_expr(self.running_locked_ir) if tests else None
        self.per_mode = compile_expr(cost.per_mode) if cost.per_mode is not None else None
        self.terminal = compile_expr(cost.terminal) if cost.terminal is not None else None
        self.goal = compile_expr(cost.goal) if cost.goal is not None else None
        self._laws: dict[str, Fn] = {}
        self._modes: dict[str, CompiledMode] = {}
        self._machines: list[native.Machine] = []

    def law_fn(self, key: str) -> Fn:
        if key not in self._laws:
            law = self.model.laws[key]
            inputs = self.model.system.inputs
            self._laws[key] = _concat([compile_expr(a) for a in law.assigns], [v.size for v in inputs])
        return self._laws[key]

    def mode(self, mode: ModeModel) -> CompiledMode:
        if mode.key not in self._modes:
            self._modes[mode.key] = CompiledMode(self, mode)
        return self._modes[mode.key]

    @cached_property
    def modes(self) -> tuple[CompiledMode, ...]:
        return tuple(self.mode(m) for m in self.model.modes)

    @cached_property
    def mode_index(self) -> dict[str, int]:
        return {m.key: k for k, m in enumerate(self.model.modes)}

    def compile_native(self, extra: list[CompiledMode] = (), every: bool = True) -> None:
        """Machine code for every mode of the model (and ``extra`` ones), in one module;
        ``every`` False: for the ``extra`` ones only (a run compiles its program's modes,
        learning all of them).

        The distinct tapes are compiled once (per process, by native.compile_tapes); each
        mode gets the addresses of its four functions (field, level function, breaks, field and
        level function together: ``codes``) and of their constant vectors.
        """
        todo = [cm for cm in (list(self.modes) if every else []) + list(extra) if cm._native is None]
        todo = list({id(cm): cm for cm in todo}.values())
        if not todo:
            return
        codes = [c for cm in todo for c in cm.codes()]
        tapes, index = native.unique(codes)
        machine = native.compile_tapes(tapes, native.Helpers())
        self._machines.append(machine)  # the code lives while this system does
        addresses = machine.addresses
        for i, cm in enumerate(todo):
            k = len(codes) // len(todo)
            consts = [np.ascontiguousarray(c.consts, dtype=float) for c in codes[k * i:k * i + k]]
            cm._consts = consts  # alive as long as the mode: the core holds only their addresses
            cm._native = tuple(int(addresses[index[k * i + j]]) for j in range(k)) + tuple(
                int(c.ctypes.data) for c in consts)

    # The costs and the goal are evaluated with numpy's warnings off: a domain error gives
    # NaN, which the callers report (a NaN cost is chi-infinity), never a RuntimeWarning.
    def terminal_cost(self, X: np.ndarray) -> np.ndarray:
        if self.terminal is None:
            return np.zeros(X.shape[0])
        with np.errstate(all="ignore"):
            return np.asarray(self.terminal(X, None, None), dtype=float).reshape(X.shape[0])

    def mode_cost(self, X: np.ndarray) -> np.ndarray:
        if self.per_mode is None:
            return np.zeros(X.shape[0])
        with np.errstate(all="ignore"):
            return np.asarray(self.per_mode(X, None, None), dtype=float).reshape(X.shape[0])

    def at_goal(self, X: np.ndarray) -> np.ndarray:
        if self.goal is None:
            return np.zeros(X.shape[0], dtype=bool)
        with np.errstate(all="ignore"):
            return np.asarray(self.goal(X, None, None), dtype=bool).reshape(X.shape[0])
