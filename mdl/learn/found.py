"""What a search found, wherever its graph lives, and what is said of it: the verdict.

``Found`` holds the explorer and layers of this process (or none, when a cluster's graph
did not fit here), the Q and DP results, why the search stopped, and the facts of the
graph a ``LearnResult`` reports; ``verdict`` is its status and message.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.lint import no_costs
from .explorer import Explorer, Layers, StateLimit, Stats
from .table_limits import size_text


@dataclass(frozen=True, kw_only=True)
class Found:
    """What learning found, wherever the graph lives: the explorer and layers of this
    process (None when a cluster's graph did not fit here), the Q and DP results, why it
    stopped, and the facts of the graph the report needs."""

    ex: Explorer | None
    layers: Layers | None
    qr: object
    stop: Exception | None
    sol: object  # dp.Solution (value, program, V), or None
    size: int
    max_states: int
    stats: Stats
    nodes: int
    pairs: int
    goal_reached: bool
    graph_cost: object  # program ids -> its cost on the graph
    note: str = ""  # said first in the message

    @classmethod
    def local(cls, ex, layers, qr, stop, sol, note: str = "") -> "Found":
        reached = any(_on_goal(ex, d) for d in layers.depth[1:])
        return cls(ex=ex, layers=layers, qr=qr, stop=stop, sol=sol, size=ex.size, max_states=ex.max_states,
                   stats=ex.stats, nodes=layers.nodes, pairs=_pairs(ex, layers), goal_reached=reached,
                   graph_cost=lambda program: graph_cost(ex, program), note=note)


def _on_goal(ex: Explorer, ids) -> bool:
    """Whether a node of ``ids`` lies on the goal: for a start set's machine, whether some
    start's program has ended on it there (a program need not bring every start home)."""
    some = getattr(ex.system, "some_finished", None)
    if some is None:
        return bool(ex.goal[ids].any())
    return any(bool(some(ex.index.xs[ids[i:i + 4096]]).any()) for i in range(0, ids.size, 4096))


def graph_cost(ex: Explorer, program: tuple[int, ...]) -> float:
    """The cost of a program on the explored graph (cached transitions)."""
    def step(x, a):
        nxt = int(ex.table.next[x, a])  # negative: chi-infinity, or not integrated (a stopped exploration)
        return ex.table.at("cost", x, a), ex.table.at("tau", x, a), nxt if nxt >= 0 else None

    return path_cost(ex.model.cost, ex.root, step, lambda x: ex.terminal[x], program)


def path_cost(cost, start, step, terminal, program: tuple[int, ...]) -> float:
    """The cost of a program along stored transitions, wherever they live: ``step(x, a)``
    the (cost, duration, successor, or None for none) of mode a from node x,
    ``terminal(x)`` the terminal cost of x, weighted as the interpreter and the DP do."""
    x, total, t = start, 0.0, 0.0
    for k, a in enumerate(program):
        c, tau, x = step(x, a)
        total += cost.weight(k, t) * c
        t += tau
        if x is None:
            return float("inf")
    return float(total + cost.weight(len(program), t) * terminal(x))


def verdict(model, g: Found, optimal: bool, exact: float) -> tuple[str, str]:
    """The status and the message of a learn result."""
    status, message = _verdict_of(model, g, optimal, exact)
    return status, f"{g.note}; {message}" if g.note else message


def _verdict_of(model, g: Found, optimal: bool, exact: float) -> tuple[str, str]:
    N = model.learn.horizon
    qr, stop = g.qr, g.stop
    status, message = "ok", "optimal on the explored graph" if optimal else "not optimal on the explored graph"
    if stop is not None:
        done = len(g.stats.per_depth) - 1
        why = stop.message
        if type(stop) is StateLimit:  # (its subclasses say what they are in their message)
            why = (f"more than {g.max_states} distinct states (raise --max-states or learn.max_states, "
                   "or lower the horizon)")
        if qr is None:
            return "incomplete", (f"stopped: {why}; exploration reached depth {done} of {N} with {g.size} distinct "
                                  "states; the program is the best over the part explored")
        return "incomplete", (f"stopped: {why}; the program is the greedy one under the Q values so far, "
                              "not verified by DP")
    if qr is not None and not qr.converged:
        status, message = "incomplete", qr.message
    elif qr is not None:
        message = f"{qr.message}; {message}"
    if model.cost.goal is not None and not g.goal_reached:
        # A declared goal that no program of at most N modes ends on is almost always a
        # horizon too short or a goal walled in: say so rather than report a quiet "ok".
        status = "incomplete"
        message = (f"no program of at most {N} mode{'s' * (N != 1)} ends on the goal set (horizon too short, "
                   f"or the goal cannot be reached); the program shown is the best that stops short of it"
                   + ("" if qr is None or qr.converged else f"; {qr.message}"))
    if not np.isfinite(exact):
        status = "incomplete"
        message = f"no program of at most {N} modes has a finite cost (a goal that cannot be reached?)"
    return status, message


# Past this share of the model time integrated, the time limit is said to drive the cost.
LIMITED_SHARE = 0.5


def warnings(model, stats: Stats) -> tuple[str, ...]:
    """What learning says the user may want to change: a problem without costs, and a time
    limit per mode that most of the work ran into (modes whose interrupt never fires each
    run to it)."""
    free = no_costs(model)
    out = [] if free is None else [free]
    share = stats.time_limited / stats.time_integrated if stats.time_integrated > 0 else 0.0
    if share > LIMITED_SHARE:
        n = stats.chi_causes.get("time_limit", 0)
        unit = "steps" if not model.system.continuous else "time units"
        out.append(f"{share:.0%} of the model time integrated went to {n} mode{'s' * (n != 1)} that ran to the time "
                   f"limit and ended in chi-infinity (simulate.time_limit = {model.simulate.time_limit:g} {unit}): a "
                   "limit just above the longest mode a program needs learns faster")
    return tuple(out)


def _pairs(ex: Explorer, layers: Layers) -> int:
    """(node, mode) pairs that can be chosen: depth < N, not a goal node."""
    return sum(int((~ex.goal[d] if k else np.ones(d.size, bool)).sum()) for k, d in enumerate(layers.depth[:-1])) * ex.A


__all__ = ["Found", "graph_cost", "path_cost", "size_text", "verdict", "warnings"]
