"""The interpreter of mode strings: run a program on its system and account its cost.

A program runs its modes in order from x0.  It ends after its last mode, when a mode ends
on the goal set, or in chi-infinity when a mode does not fire (time limit, divergence,
NaN).  The cost is the discounted sum of the modes' costs plus the terminal cost where it
stops: weight gamma^k for the k-th mode (``per mode``, the paper) or gamma^t at the mode's
start time (``per time``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..base.errors import MdlRuntimeError
from ..base.numbers import dumps, plain, short, vec
from ..base.stopping import Budget
from ..model.ir import Model, ModeModel, ProgramModel, SimSettings
from .compile.compiled_system import CompiledSystem
from .run_mode import CAUSES, INTERRUPT, MAX_STEPS, NOOP, run_mode


@dataclass(frozen=True, kw_only=True)
class Segment:
    mode: str
    start_time: float
    duration: float
    start_state: tuple[float, ...]
    state: tuple[float, ...]  # where the mode ended
    cause: str
    rate: float  # L_f g at the switch (NaN for a no-op or a step-function guard)
    cost: float  # this mode's cost, undiscounted
    # The mode ended by its interrupt, but tangentially: |L_f g| < simulate.graze_tol.  The
    # switch time then depends on the state like a square root (Appendix A's transversality
    # fails), so the run is flagged, though it goes on.
    grazing: bool = False

    def cells(self, index: int) -> tuple[str, ...]:
        """The segment as a row of SEGMENT_COLUMNS (``mdl run``'s table, a notebook's)."""
        rate = "-" if math.isnan(self.rate) else short(abs(self.rate), 3)
        cause = f"{self.cause}, grazing" if self.grazing else self.cause
        return (str(index), self.mode, short(self.start_time), short(self.duration), vec(self.state), cause, rate,
                short(self.cost))


SEGMENT_COLUMNS = ("#", "mode", "start", "duration", "state at switch", "cause", "|L_f g|", "cost")


@dataclass(frozen=True, kw_only=True)
class Trace:
    """The record of one program run; ``status`` is ok, goal or incomplete."""

    COLUMNS: ClassVar[tuple[str, ...]] = SEGMENT_COLUMNS  # of a segment's row (Segment.cells)

    status: str
    message: str
    cause: str  # "end", "goal", or the chi-infinity cause of the last mode
    segments: tuple[Segment, ...]
    x0: tuple[float, ...]
    final_state: tuple[float, ...]
    cost: float
    terminal_cost: float
    warnings: tuple[str, ...] = ()
    modes: tuple[ModeModel, ...] = field(default=(), repr=False, compare=False)

    @property
    def complete(self) -> bool:
        return self.status != "incomplete"

    @property
    def program(self) -> list[str]:
        """The names of the modes that ran (a named mode by its name, else ``(law, interrupt)``)."""
        return [m.name or m.key for m in self.modes]

    def to_dict(self) -> dict:
        """The record of ``mdl run --json`` (schema in docs/commands.md): plain, JSON-ready."""
        return plain({
            "status": self.status, "message": self.message, "cause": self.cause, "program": self.program,
            "x0": self.x0, "final_state": self.final_state, "cost": self.cost, "terminal_cost": self.terminal_cost,
            "segments": [
                {"mode": s.mode, "start_time": s.start_time, "duration": s.duration, "start_state": s.start_state,
                 "state": s.state, "cause": s.cause, "rate": s.rate, "grazing": s.grazing, "cost": s.cost}
                for s in self.segments
            ],
            "warnings": list(self.warnings),
        })

    def to_json(self) -> str:
        return dumps(self.to_dict())

    def __repr__(self) -> str:
        return (f"<Trace {self.status}: {len(self.segments)} modes, cost {short(self.cost, 10)}, "
                f"final state {vec(self.final_state)}>")

    def _repr_html_(self) -> str:
        """The run in a notebook: status, cost, final state, the segments (its picture, which
        needs the problem, is added by mdl/display.py)."""
        from ..base import html

        rows = [s.cells(i) for i, s in enumerate(self.segments, start=1)]
        return html.box(f"run: {html.tone(self.status, 'bad' if self.status == 'incomplete' else 'ok')} "
                        f"({html.esc(self.message)})",
                        html.facts([("cost", short(self.cost, 10)), ("final state", vec(self.final_state)),
                                    ("start", vec(self.x0))]),
                        html.table(SEGMENT_COLUMNS, rows, text=(1, 4, 5)) if rows else "",
                        html.notes("warning", self.warnings))


def simulate(
    model: Model,
    program: ProgramModel | tuple[ModeModel, ...],
    x0: np.ndarray | None = None,
    system: CompiledSystem | None = None,
    sim: SimSettings | None = None,
    budget: Budget | None = None,
) -> Trace:
    """Run ``program`` from ``x0`` (default: the model's initial state).

    ``budget`` (optional) is a wall-clock limit checked before each mode and watched
    while one runs; when it runs out the trace ends incomplete with cause ``deadline``.

    Returns
    -------
    Trace
        Segments, final state, cost and status; never raises for chi-infinity (the status
        says it), only for an invalid start state.
    """
    run = ProgramRun(model, CompiledSystem.of(model, system), sim, budget, x0)
    program = program if isinstance(program, ProgramModel) else tuple(program)
    # The machine code of the modes the program names, not of every mode of the model: a
    # run of one of the unicycle's fifteen modes compiles a fourth of its code (0.1 s less).
    run.system.compile_native([run.system.mode(m) for m in _named(program).values()], every=False)
    # Lazily: a program may repeat 10^9 times; the switch cap or the clock ends it first.
    for mode in program.modes() if isinstance(program, ProgramModel) else iter(program):
        if not run.run(mode):
            break
    return run.trace()


def _named(program: ProgramModel | tuple[ModeModel, ...]) -> dict[str, ModeModel]:
    """The modes ``program`` names, each once, its repeats not unrolled."""
    found: dict[str, ModeModel] = {}
    todo = list(program.items if isinstance(program, ProgramModel) else program)
    while todo:
        item = todo.pop()
        if isinstance(item, ModeModel):
            found.setdefault(item.key, item)
        else:
            todo.extend(item.items)  # a RepeatModel
    return found


class ProgramRun:
    """A program run mode by mode: the state, the time, the cost so far, and the rules
    that end it, written once for ``simulate`` and the Gymnasium env (mdl/gym.py).

    A mode that ends in chi-infinity (any cause but interrupt and no-op) ends the program
    in chi-infinity, and so does a NaN or infinite cost of a mode, more than
    ``simulate.max_zero_length`` no-ops in a row (zeno), or more than
    ``simulate.max_switches`` modes; a mode that ends on the goal set ends the program
    there.  The terminal cost is paid where the program ends (``finish``), weighted as a
    next mode's cost would be; a NaN or infinite one is chi-infinity too.

    ``run(mode)`` runs the next mode from the current state; ``step(mode, row)`` takes a
    mode's outcome already computed (``Outcome.row``: end state, duration, cost, cause,
    rate), for a caller that keeps them; both return whether the program goes on.
    ``finish()`` ends the program where it stands and returns the terminal cost;
    ``trace()`` is the record.  ``at_goal`` (optional) tells whether a state is on the goal
    set, for a caller that caches it (default: the system's goal); ``record`` False keeps
    no segments (the trace then has none), for a caller that keeps its own.
    """

    def __init__(self, model: Model, system: CompiledSystem, sim: SimSettings | None = None,
                 budget: Budget | None = None, x0: np.ndarray | None = None, at_goal=None, record: bool = True):
        self.model, self.system, self.sim, self.budget = model, system, sim or model.simulate, budget
        x = np.array(model.system.x0 if x0 is None else x0, dtype=float)
        if x.shape != (model.system.n,):
            raise MdlRuntimeError(f"the start state has {x.size} components, the system has {model.system.n}")
        self.x = x
        self.x_start = tuple(x.tolist())
        self._at_goal = at_goal or (lambda y: bool(system.at_goal(y[None, :])[0]))
        self.record = record
        self.ran: list[ModeModel] = []
        self.segments: list[Segment] = []
        self.k = 0  # modes run so far
        self.weight = 1.0  # the weight of the last mode's cost (CostModel.weight)
        self.total, self.t, self.zero_run, self.noops = 0.0, 0.0, 0, 0
        self.status, self.cause, self.message = "ok", "end", "the program ran to its end"
        self.ended = False  # no mode runs after chi-infinity, the goal or finish()
        self.terminal_cost: float | None = None  # paid by finish() (inf in chi-infinity)
        self._terminal_value = math.nan  # the terminal cost as computed, by finish()

    def _stop(self, cause: str, message: str) -> bool:
        self.status, self.cause, self.message, self.total = "incomplete", cause, message, float("inf")
        self.ended = True
        return False

    def run(self, mode: ModeModel) -> bool:
        """Run the next mode from the current state; False when the program ends here."""
        k, sim, budget = self.k, self.sim, self.budget
        if k >= sim.max_switches:
            return self._stop("too_many_switches",
                              f"more than {sim.max_switches} modes (simulate.max_switches); stopped")
        if budget is not None and budget.reason() is not None:
            return self._stop("deadline", f"stopped before mode {k + 1}: {budget.why()}")
        return self.step(mode, run_mode(self.system.mode(mode), self.x[None, :], sim, budget).row(0))

    def step(self, mode: ModeModel, row: tuple) -> bool:
        """Apply the outcome of the next mode from the current state (``Outcome.row``);
        False when the program ends here."""
        assert not self.ended, "the program has ended"
        x_end, tau, seg_cost, c, rate = row
        k, sim, t0 = self.k, self.sim, self.t
        self.k = k + 1
        if self.record:
            self.ran.append(mode)
            self.segments.append(Segment(
                mode=self.model.mode_name(mode), start_time=t0, duration=tau, start_state=tuple(self.x.tolist()),
                state=tuple(x_end.tolist()), cause=CAUSES[c], rate=rate, cost=seg_cost,
                grazing=c == INTERRUPT and math.isfinite(rate) and abs(rate) < sim.graze_tol))
        self.weight = weight = self.model.cost.weight(k, t0)
        self.x = x_end
        self.t = t0 + tau
        if c not in (INTERRUPT, NOOP):
            return self._stop(CAUSES[c], _chi_message(c, self.model.mode_name(mode), k, self.t, self.budget))
        if not math.isfinite(seg_cost):
            return self._stop("nan" if math.isnan(seg_cost) else "infinite_cost",
                              f"mode {k + 1} {self.model.mode_name(mode)} has cost {seg_cost} (a domain error or "
                              f"division by zero in cost.running or cost.mode), at t = {self.t:.6g}")
        self.total += weight * seg_cost
        if c == NOOP:
            self.noops += 1
            self.zero_run += 1
            if self.zero_run > sim.max_zero_length:
                return self._stop("zeno", f"more than {sim.max_zero_length} zero-length modes in a row "
                                          "(simulate.max_zero_length)")
        else:
            self.zero_run = 0
        if self._at_goal(self.x):
            self.status, self.cause, self.message = ("goal", "goal",
                                                     f"reached the goal after {k + 1} mode{'s' * (k > 0)}")
            self.ended = True
            return False
        return True

    def finish(self) -> float:
        """End the program where it stands and pay its terminal cost (none after
        chi-infinity: inf); returns the terminal cost, as computed (NaN or inf: the program
        ends in chi-infinity).  Once: later calls return the same."""
        if self.terminal_cost is not None:
            return self._terminal_value
        self.ended = True
        x = self.x
        term = float(self.system.terminal_cost(x[None, :])[0]) if self.status != "incomplete" else float("inf")
        self._terminal_value = term
        if self.status != "incomplete" and not math.isfinite(term):
            # A NaN or infinite terminal cost is no number to optimise: chi-infinity, said so.
            self._stop("nan" if math.isnan(term) else "infinite_cost",
                       f"the terminal cost is {term} at the final state {tuple(map(float, x))} "
                       "(a domain error or division by zero in cost.terminal)")
            term = float("inf")
        if self.status != "incomplete":
            self.total += self.model.cost.weight(self.k, self.t) * term
        self.terminal_cost = term
        return self._terminal_value

    def _warnings(self) -> list[str]:
        warnings = []
        if self.noops:
            many = self.noops > 1
            warnings.append(f"{self.noops} mode{'s were' if many else ' was a'} no-op{'s' if many else ''}: "
                            f"{'their interrupts' if many else 'its interrupt'} already held at entry")
        for i, s in enumerate(self.segments, start=1):
            if s.grazing:
                warnings.append(f"grazing switch at the end of mode {i} {s.mode}: |L_f g| = {abs(s.rate):.3g} < "
                                f"simulate.graze_tol = {self.sim.graze_tol:g}; "
                                "the switch time is ill-conditioned there")
        return warnings

    def trace(self) -> Trace:
        """The record of the run, finished where it stands."""
        self.finish()
        return Trace(status=self.status, message=self.message, cause=self.cause, segments=tuple(self.segments),
                     x0=self.x_start, final_state=tuple(map(float, self.x)), cost=self.total,
                     terminal_cost=self.terminal_cost, warnings=tuple(self._warnings()), modes=tuple(self.ran))


def _chi_message(cause: int, name: str, k: int, t: float, budget: Budget | None = None) -> str:
    """Why mode k (0-based) ``name`` ended the program in chi-infinity at time t."""
    if CAUSES[cause] == "deadline":
        return f"mode {k + 1} {name} was stopped at t = {t:.6g}: {budget.why()}"
    what = {
        "time_limit": "its interrupt never fired within the time limit per mode (simulate.time_limit)",
        "diverged": "the state left the divergence bound (simulate.divergence)",
        "nan": "the state became NaN (a domain error or division by zero in the dynamics, the law or the "
               "running cost)",
        "step_limit": f"the integrator took more than {MAX_STEPS} steps",
        "singular": "no integrator step was possible: the step size fell to the rounding level with finite "
                    "values (a singularity of the field, e.g. a division by a state that reaches zero)",
        "stiff": "the system is stiff (DOP853 held at its stability limit, Hairer's test, for thousands of "
                 "steps); an explicit integrator cannot cross it in reasonable time",
    }[CAUSES[cause]]
    return f"mode {k + 1} {name} ended in chi-infinity: {what}, at t = {t:.6g}"
