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

import numpy as np

from ..base.errors import MdlRuntimeError
from ..model.ir import Model, ModeModel, ProgramModel, SimSettings
from .simulator import CAUSES, INTERRUPT, MAX_STEPS, NOOP, run_mode
from ..base.stopping import INTERRUPTED, Budget
from .system import CompiledSystem


@dataclass(frozen=True)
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


@dataclass(frozen=True)
class Trace:
    """The record of one program run; ``status`` is ok, goal or incomplete."""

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


def weight(model: Model, k: int, t: float) -> float:
    """The discount applied to the k-th mode (started at time t) or to the end."""
    gamma = model.cost.discount
    if gamma == 1.0:
        return 1.0
    return gamma ** (t if model.cost.discount_by == "time" else k)


def simulate(
    model: Model,
    program: ProgramModel | tuple[ModeModel, ...],
    x0: np.ndarray | None = None,
    system: CompiledSystem | None = None,
    sim: SimSettings | None = None,
    budget: Budget | None = None,
) -> Trace:
    """Run ``program`` from ``x0`` (default: the model's initial state).

    ``budget`` (optional) is a wall-clock limit checked before each mode and between
    integrator steps; when it runs out the trace ends incomplete with cause ``deadline``.

    Returns
    -------
    Trace
        Segments, final state, cost and status; never raises for chi-infinity (the status
        says it), only for an invalid start state.
    """
    sim = sim or model.simulate
    system = system or CompiledSystem(model)
    x = np.array(model.system.x0 if x0 is None else x0, dtype=float)
    if x.shape != (model.system.n,):
        raise MdlRuntimeError(f"the start state has {x.size} components, the system has {model.system.n}")
    # Lazily: a program may repeat 10^9 times; the switch cap or the clock ends it first.
    todo = program.modes() if isinstance(program, ProgramModel) else iter(tuple(program))
    ran: list[ModeModel] = []
    x_start = tuple(float(v) for v in x)
    segments: list[Segment] = []
    warnings: list[str] = []
    total, t, zero_run = 0.0, 0.0, 0
    status, cause, message = "ok", "end", "the program ran to its end"
    noops = 0
    for k, mode in enumerate(todo):
        if k >= sim.max_switches:
            status, cause, total = "incomplete", "too_many_switches", float("inf")
            message = f"more than {sim.max_switches} modes (simulate.max_switches); stopped"
            break
        if budget is not None and budget.reason() is not None:
            status, cause, total = "incomplete", "deadline", float("inf")
            message = f"stopped before mode {k + 1}: {_why(budget)}"
            break
        out = run_mode(system.mode(mode), x[None, :], sim, budget)
        ran.append(mode)
        c = int(out.cause[0])
        seg_cost = float(out.cost[0])
        rate = float(out.rate[0])
        seg = Segment(
            model.mode_name(mode), t, float(out.tau[0]), tuple(map(float, x)),
            tuple(map(float, out.x[0])), CAUSES[c], rate, seg_cost,
            c == INTERRUPT and math.isfinite(rate) and abs(rate) < sim.graze_tol,
        )
        segments.append(seg)
        if c not in (INTERRUPT, NOOP):
            status, cause = "incomplete", CAUSES[c]
            message = _chi_message(c, seg, k, budget)
            x = out.x[0]
            total = float("inf")
            break
        if not np.isfinite(seg_cost):
            status, cause, total = "incomplete", "nan" if np.isnan(seg_cost) else "infinite_cost", float("inf")
            message = (f"mode {k + 1} {seg.mode} has cost {seg_cost} (a domain error or division by zero in "
                       f"cost.running or cost.mode), at t = {seg.start_time + seg.duration:.6g}")
            x = out.x[0]
            break
        total += weight(model, k, t) * seg_cost
        t += seg.duration
        x = out.x[0]
        if c == NOOP:
            noops += 1
            zero_run += 1
            if zero_run > sim.max_zero_length:
                status, cause = "incomplete", "zeno"
                message = f"more than {sim.max_zero_length} zero-length modes in a row (simulate.max_zero_length)"
                total = float("inf")
                break
        else:
            zero_run = 0
        if bool(system.at_goal(x[None, :])[0]):
            status, cause, message = "goal", "goal", f"reached the goal after {k + 1} mode{'s' * (k > 0)}"
            break
    if noops:
        warnings.append(f"{noops} mode{'s were' if noops > 1 else ' was a'} no-op{'s' if noops > 1 else ''}: "
                        "its interrupt already held at entry")
    for i, s in enumerate(segments, start=1):
        if s.grazing:
            warnings.append(f"grazing switch at the end of mode {i} {s.mode}: |L_f g| = {abs(s.rate):.3g} < "
                            f"simulate.graze_tol = {sim.graze_tol:g}; the switch time is ill-conditioned there")
    term = float(system.terminal_cost(x[None, :])[0]) if status != "incomplete" else float("inf")
    if status != "incomplete" and not np.isfinite(term):
        # A NaN or infinite terminal cost is no number to optimise: chi-infinity, said so.
        status, cause = "incomplete", "nan" if np.isnan(term) else "infinite_cost"
        message = (f"the terminal cost is {term} at the final state {tuple(map(float, x))} "
                   "(a domain error or division by zero in cost.terminal)")
        total, term = float("inf"), float("inf")
    if status != "incomplete":
        total += weight(model, len(segments), t) * term
    return Trace(status, message, cause, tuple(segments), x_start, tuple(map(float, x)), total, term,
                 tuple(warnings), tuple(ran))


def _why(budget: Budget) -> str:
    if budget.reason() == INTERRUPTED:
        return "interrupted (Ctrl-C)"
    return f"the time limit of {budget.seconds:g} s ran out (--time-limit)"


def _chi_message(cause: int, seg: Segment, k: int, budget: Budget | None = None) -> str:
    if CAUSES[cause] == "deadline":
        return f"mode {k + 1} {seg.mode} was stopped at t = {seg.start_time + seg.duration:.6g}: {_why(budget)}"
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
    return f"mode {k + 1} {seg.mode} ended in chi-infinity: {what}, at t = {seg.start_time + seg.duration:.6g}"
