"""``mdl refine``: tune the thresholds of a program's interrupts for a lower cost, structure kept.

The learner picks the best string out of a finite set of interrupts; keeping that string
and its laws, the numbers of its interrupts (thresholds.py) are then tuned continuously:
scipy's L-BFGS-B on the exact gradient of gradient.py, within the range each interrupt's
family spans (or, ``free``, anywhere), from the program's own values and from ``starts - 1``
random points drawn from one generator (a start that the nominal thresholds do not reach
within the structure is skipped).  The switching structure is kept: a trial point where a
switch would vanish (its interrupt true at entry), graze, end in chi-infinity, the goal
would be reached elsewhere, a jump of the running cost crossed more or fewer times, or a
switch fire at a different crossing (its switching time jumping, seen by a trapezoid test
on tau(a) that halves the step until it either holds or has found the jump) is answered
as a rise, so that the line search cuts the step back; a search that ends against such a
boundary is carried up to it by bisection and says which boundary held it.
Discrete systems: a threshold over ``steps`` is a whole number and
the cost is a step function of it, so refine searches the neighbouring integers exactly
(every combination of +-1 while there are few, else one threshold at a time) until no
neighbour is better; their other thresholds are left as they are.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..base.arguments import whole
from ..base.errors import MdlRuntimeError
from ..base.numbers import dumps, plain, short
from ..model.ir import Model, ModeModel, ProgramModel
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_program import Trace
from .arguments import mode_string
from .gradient import Evaluation, Objective
from .optimiser import why_stopped
from .structure import Search, difference
from .thresholds import Threshold, find

MAX_ITERATIONS = 200
# Each start is a descent of up to MAX_ITERATIONS runs of the program (seconds): a thousand
# starts are an hour, and a count past these is refused before any run (scipy's iteration
# count is a C long).
MAX_STARTS = 1000
MOST_ITERATIONS = 1_000_000
FULL_NEIGHBOURHOOD = 729  # 3^6 combinations of +-1: searched whole below this


@dataclass(frozen=True, eq=False)
class RefineResult:
    """What ``mdl refine`` reports; ``status`` is "ok" (converged), "boundary" (stopped at
    a structure boundary), "stopped" (better, but the optimiser stopped before converging:
    its line search failed or the iterations ran out) or "unchanged" (nothing to tune, or
    nothing better)."""

    status: str
    message: str
    problem: str
    thresholds: tuple[Threshold, ...]
    values_before: np.ndarray
    values: np.ndarray
    cost_before: float
    cost: float
    gradient: np.ndarray
    gradient_norm: float
    iterations: int
    evaluations: int
    starts: tuple[dict, ...]
    boundary: str | None
    method: str  # "lbfgsb" or "integer"
    trace_before: Trace
    trace: Trace
    modes: tuple[ModeModel, ...]
    warnings: tuple[str, ...] = ()
    model: Model | None = dataclasses.field(default=None, repr=False)

    def program_text(self, source: str | None = None, out: str | None = None, name: str | None = None) -> str:
        """The text ``mdl refine`` prints (see refine_text.program_text); ``source`` is the
        program's file (default: the model's), ``out`` where the text goes."""
        from .refine_text import program_text

        return program_text(self.model, self, source or self.model.file, out, name)

    def rerun(self, source: str | None = None, name: str | None = None) -> tuple[Trace, Model]:
        """The refined text checked and run anew, as ``mdl run`` would run it: (its Trace,
        its Model). Its cost must be ``cost`` (the command refuses to write it otherwise)."""
        from .refine_text import rerun

        return rerun(self.model, self, source or self.model.file, name)

    def to_dict(self) -> dict:
        """The record of ``mdl refine --json`` (schema in docs/commands.md): plain, JSON-ready."""
        return plain({
            "status": self.status, "message": self.message, "problem": self.problem, "method": self.method,
            "program": [m.name or m.key for m in self.modes],
            "cost": self.cost, "cost_before": self.cost_before,
            "parameters_before": self.values_before, "parameters": self.values,
            "gradient": self.gradient, "gradient_norm": self.gradient_norm,
            "iterations": self.iterations, "evaluations": self.evaluations, "boundary": self.boundary,
            "thresholds": [
                {"position": t.position, "mode": t.mode, "interrupt": t.interrupt, "clock": t.clock,
                 "integer": t.integer, "fixed": t.fixed, "lower": t.lower, "upper": t.upper,
                 "before": float(b), "after": float(a)}
                for t, b, a in zip(self.thresholds, self.values_before, self.values)
            ],
            "starts": list(self.starts), "warnings": list(self.warnings),
        })

    def to_json(self) -> str:
        return dumps(self.to_dict())

    def __repr__(self) -> str:
        return f"<RefineResult {self.status}: cost {short(self.cost_before, 10)} -> {short(self.cost, 10)}>"

    def _repr_html_(self) -> str:  # the costs, the thresholds, the text that changed
        from .refine_text import html
        return html(self)


# ---- continuous: L-BFGS-B ----------------------------------------------------------------------
def _descend(search: Search, start: Evaluation, free: list[int], bounds, max_iterations: int):
    """L-BFGS-B from ``start`` over the ``free`` thresholds: (best, iterations, boundary).

    A trial point outside the structure is answered with a rise: a value above the line
    search's start (by twice the first-order decrease it promised) and the slope reversed,
    so that the line search cuts the step back as it would for any rise, and the iterates
    stay in the structure.  When the search ends next to a boundary it crossed in its
    last iteration, the point is carried up to that boundary by bisection."""
    obj = search.objective
    state = {"best": start, "anchor": start, "iterations": 0, "crossed": None}
    base = start.values.copy()

    def full(z):
        a = base.copy()
        a[free] = z
        return a

    def fun(z):
        e = obj(full(z))
        why = search.reason(state["best"], e)
        if why is not None:
            anchor = state["anchor"]
            state["crossed"] = (e.values, why, state["iterations"])
            rise = abs(float(anchor.gradient[free] @ (e.values - anchor.values)[free]))
            return anchor.cost + 2.0 * rise + 1e-12 * (1.0 + abs(anchor.cost)), -anchor.gradient[free]
        if e.cost < state["best"].cost:
            state["best"] = e
        return e.cost, e.gradient[free]

    def count(z):
        state["iterations"] += 1
        state["anchor"] = obj(full(z))  # the accepted iterate (evaluated, so cached)

    res = scipy.optimize.minimize(fun, start.values[free], jac=True, method="L-BFGS-B", bounds=bounds,
                                  callback=count, options={"maxiter": max_iterations, "ftol": 1e-15, "gtol": 1e-11})
    best, crossed, n = state["best"], state["crossed"], state["iterations"]
    unfinished = why_stopped(res)  # what scipy's words mean, and whether that is convergence
    if crossed is None or crossed[2] < n - 1:
        return best, n, None, unfinished
    edge, why = search.edge(best, crossed[0])
    # Less than rounding better is no progress; an edge this close is where the search was held.
    if edge.cost < best.cost - 1e-10 * (1.0 + abs(best.cost)):
        return edge, n, why, None
    near = np.linalg.norm(edge.values - best.values) <= 1e-6 * (1.0 + np.linalg.norm(best.values))
    return best, n, (why if near else None), (None if near else unfinished)


def _draw(rng: np.random.Generator, a0: np.ndarray, found, free: list[int]) -> np.ndarray:
    """A random start: uniform in the bounds, or within half the value's size of it (unbounded)."""
    a = a0.copy()
    for j in free:
        th = found[j]
        lo, hi = th.lower, th.upper
        if not (math.isfinite(lo) and math.isfinite(hi)):
            s = 0.5 * max(abs(a0[j]), 1.0)
            lo, hi = max(lo, a0[j] - s), min(hi, a0[j] + s)
        a[j] = rng.uniform(lo, hi)
    return a


def _continuous(search: Search, found, rng, starts: int, max_iterations: int):
    nominal = search.nominal
    free = [j for j, th in enumerate(found) if not th.fixed]
    bounds = [(None if math.isinf(found[j].lower) else found[j].lower,
               None if math.isinf(found[j].upper) else found[j].upper) for j in free]
    records, best = [], None
    if not free:
        return (nominal, 0, None, None), ({"start": 0, "parameters": nominal.values, "cost": nominal.cost},), free
    for s in range(starts):
        start = nominal if s == 0 else search.objective(_draw(rng, nominal.values, found, free))
        why = search.reason(nominal, start) if s else None
        if why is not None:
            records.append({"start": s, "parameters": start.values, "skipped": why})
            continue
        e, iterations, boundary, unfinished = _descend(search, start, free, bounds, max_iterations)
        records.append({"start": s, "parameters": start.values, "cost_start": start.cost, "cost": e.cost,
                        "iterations": iterations, "boundary": boundary, "unfinished": unfinished})
        if best is None or e.cost < best[0].cost:
            best = (e, iterations, boundary, unfinished)
    return best, records, free


# ---- discrete: the neighbouring integers -------------------------------------------------------
def _integer(search: Search, found, max_iterations: int):
    obj, current = search.objective, search.nominal
    free = [j for j, th in enumerate(found) if th.integer and not th.fixed]
    rounds = 0
    while free and rounds < max_iterations:
        rounds += 1
        if 3 ** len(free) <= FULL_NEIGHBOURHOOD:
            steps = [s for s in itertools.product((-1, 0, 1), repeat=len(free)) if any(s)]
        else:
            steps = [tuple(sign if i == k else 0 for i in range(len(free)))
                     for k in range(len(free)) for sign in (-1, 1)]
        better = current
        for step in steps:
            a = current.values.copy()
            a[free] += step
            if any(not found[j].lower <= a[j] <= found[j].upper for j in free):
                continue
            e = obj(a)
            if difference(search.names, search.nominal, e) is None and e.cost < better.cost:
                better = e
        if better is current:
            break
        current = better
    return current, rounds, free


# ---- the whole ---------------------------------------------------------------------------------
def _projected(e: Evaluation, found, free: list[int]) -> tuple[np.ndarray, float]:
    g = np.where(np.isfinite(e.gradient), e.gradient, 0.0)
    pg = np.zeros_like(g)
    for j in free:
        th, v = found[j], e.values[j]
        if (v <= th.lower and g[j] > 0) or (v >= th.upper and g[j] < 0):
            continue
        pg[j] = g[j]
    return g, float(np.linalg.norm(pg))


def refine(model: Model, program: ProgramModel | tuple[ModeModel, ...], rng: np.random.Generator, *,
           starts: int = 1, free: bool = False, max_iterations: int = MAX_ITERATIONS,
           system: CompiledSystem | None = None) -> RefineResult:
    """Tune the thresholds of a program's interrupts for a lower cost, its structure kept.

    Parameters
    ----------
    model : Model
        The checked problem.
    program : ProgramModel or tuple of ModeModel
        The mode string (a ``repeat`` is unrolled).
    rng : numpy.random.Generator
        Draws the starts after the first (the program's own thresholds).
    starts : int
        Starts of the optimiser (continuous systems).
    free : bool
        Thresholds anywhere (a clock's >= 0) instead of within their family's range.
    max_iterations : int
        Iterations of L-BFGS-B per start, or rounds of the integer search.

    Raises
    ------
    MdlRuntimeError
        A run that does not complete, a grazing switch, a guard that is
        a step function of the state.
    UsageError
        ``starts`` or ``max_iterations`` below 1, or past ``MAX_STARTS`` and ``MOST_ITERATIONS``.
    """
    starts = whole(starts, "number of starts", 1, MAX_STARTS)
    max_iterations = whole(max_iterations, "number of iterations", 1, MOST_ITERATIONS)
    modes = mode_string(program, model.simulate.max_switches + 1)
    system = CompiledSystem.of(model, system)
    found = find(model, modes, free)
    objective = Objective(model, modes, found, system)
    nominal = objective(np.array([t.value for t in found]))
    trace = nominal.trace
    if trace.status == "incomplete":
        raise MdlRuntimeError(f"the program does not complete, so its cost has no thresholds to tune: {trace.message}")
    graze = [k + 1 for k, s in enumerate(trace.segments) if s.grazing]
    if graze:
        raise MdlRuntimeError(f"switch {graze[0]} ({trace.segments[graze[0] - 1].mode}) grazes its interrupt surface "
                              "(|L_f g| < simulate.graze_tol): its switching time has no derivative there")
    search = Search(model, objective, nominal, [model.mode_name(m) for m in modes])
    if model.system.continuous:
        (best, iterations, boundary, unfinished), records, free_idx = _continuous(search, found, rng, int(starts),
                                                                                max_iterations)
        method = "lbfgsb"
    else:
        best, iterations, free_idx = _integer(search, found, max_iterations)
        unfinished = "the rounds ran out" if iterations >= max_iterations else None
        boundary, records, method = None, ({"start": 0, "parameters": nominal.values, "cost": best.cost},), "integer"
    return _result(model, modes, found, nominal, best, (iterations, boundary, unfinished), records, free_idx, method,
                   objective)


def _result(model, modes, found, nominal, best, outcome, records, free, method, objective):
    iterations, boundary, unfinished = outcome
    g, gnorm = _projected(best, found, free)
    warnings = []
    if not model.system.continuous:
        gnorm, g = math.nan, np.full(len(found), np.nan)
        other = [t for t in found if not t.integer and not t.fixed]
        if other:
            warnings.append(f"{len(other)} threshold{'s' * (len(other) > 1)} not over steps left as they are: "
                            "in a discrete system the cost is a step function of them")
    if not found:
        status = "unchanged"
        message = "nothing to tune: " + ("the program is empty" if not modes else "its interrupts have no thresholds")
    elif not free:
        status = "unchanged"
        message = ("no threshold can move (an interrupt that is not a family spans one value: --free lets it "
                   "move)")
    elif best.cost < nominal.cost:
        status = "boundary" if boundary else "stopped" if unfinished else "ok"
        message = (f"stopped at a structure boundary: {boundary}" if boundary else
                   f"stopped before converging ({unfinished})" if unfinished else "converged")
    else:
        status = "unchanged"
        message = "no better thresholds keep the structure" + (f" ({boundary})" if boundary else "")
    if status == "unchanged":
        best = nominal
    return RefineResult(status, message, model.name, found, nominal.values, best.values, nominal.cost, best.cost,
                        g, gnorm, iterations, objective.evaluations, tuple(records), boundary, method,
                        nominal.trace, best.trace, modes, tuple(warnings), model)


__all__ = ["RefineResult", "difference", "refine"]
