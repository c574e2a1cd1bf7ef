"""Learn the optimal program: explore, learn (Q-learning or DP), verify by exact DP.

``learn`` is the one entry point; it returns a ``LearnResult`` that says what was learned,
what the exact optimum on the explored graph is, and whether the two agree.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from ..base.arguments import whole
from ..base.errors import MdlRuntimeError, UsageError
from ..base.limits import limit
from ..base.numbers import dumps, plain
from ..base.stopping import Budget, Stopped
from ..model.ir import Model, ModeModel
from ..model.optable import bound_pruning_valid
from ..sim.interpreter import Trace, simulate
from ..sim.system import CompiledSystem
from . import emit
from .dp import solve
from .explorer import Explorer, Layers, StateLimit, Stats, TransitionTable, explore, partial_layers
from .found import Found, size_text, verdict
from .progress import Tick
from .qlearn import q_learn, q_program
from .table_limits import batch_rows


@dataclass(frozen=True)
class LearnResult:
    """What ``mdl learn`` reports.

    ``cost`` is the cost of ``program`` as ``mdl run`` computes it; ``learned_cost`` its
    value on the explored graph; ``exact_cost`` the DP optimum over all programs of at
    most N modes on that graph; ``optimal`` whether the program attains it.
    """

    status: str  # "ok" or "incomplete"
    message: str
    method: str
    horizon: int
    seed: int
    program: tuple[ModeModel, ...]
    cost: float
    learned_cost: float
    exact_cost: float
    optimal: bool
    states: int  # (state, depth) nodes of the layered graph
    distinct: int  # distinct states
    pairs: int  # (node, mode) pairs that can be chosen (depth < N, not a goal)
    updates: int
    converged: bool
    stats: Stats
    trace: Trace
    stopped: str | None = None  # "interrupted", "time_limit" or "state_limit" when cut short
    # The explored machine (for to_networkx and analyses of the graph): not compared.
    explorer: Explorer | None = dataclasses.field(default=None, compare=False, repr=False)
    layers: Layers | None = dataclasses.field(default=None, compare=False, repr=False)
    solution: object = dataclasses.field(default=None, compare=False, repr=False)  # dp.Solution, or None
    names: frozenset = dataclasses.field(default=frozenset(), compare=False, repr=False)  # the problem's, for a new name

    def program_text(self, problem: str, out: str | None = None, name: str | None = None) -> str:
        """The MDL text ``mdl learn`` prints: a header, an include of ``problem`` and the
        program.

        The include is relative to the folder of ``out``, the file the text will be written
        to, or absolute when that is not known (None). The program is called ``name``, a
        name the problem does not declare (UsageError otherwise), or by default ``best``, or
        ``best_2``, ... when the problem declares ``best`` already."""
        return emit.program_text(self, problem, out, name)

    def to_dict(self) -> dict:
        """The record of ``mdl learn --json`` (schema in the README): plain, JSON-ready."""
        st = self.stats
        return plain({
            "status": self.status, "message": self.message, "method": self.method, "horizon": self.horizon,
            "seed": self.seed, "program": [m.name or m.key for m in self.program], "cost": self.cost,
            "learned_cost": self.learned_cost, "exact_cost": self.exact_cost, "optimal": self.optimal,
            "states": self.states, "distinct_states": self.distinct, "pairs": self.pairs, "updates": self.updates,
            "converged": self.converged, "stopped": self.stopped, "states_per_depth": list(st.per_depth),
            "merges": st.merges, "noops": st.noops, "chi_infinity": st.chi,
            "chi_causes": dict(sorted(st.chi_causes.items())), "integrated": st.integrated, "pruned": st.pruned,
            "final_state": self.trace.final_state,
        })

    def to_json(self) -> str:
        return dumps(self.to_dict())

    def to_networkx(self):
        """The explored machine as a networkx MultiDiGraph (mdl/learn/graph.py; needs networkx)."""
        from .graph import to_networkx

        return to_networkx(self)


class BoundPruner:
    """Drop frontier nodes whose cost so far already exceeds a complete program's cost.

    Valid only when every cost is provably non-negative (then the cost so far is a lower
    bound on any completion) and the discount does not depend on the path's duration.
    The upper bound is the best cost of a program seen so far: stopping at a node (not
    allowed when ``exactly``), or a goal node, where the program ends.
    ``beam`` > 0 adds heuristic pruning: keep only the ``beam`` most promising nodes of
    each depth by cost so far plus terminal cost (may lose the optimum; only when asked).
    """

    def __init__(self, ex: Explorer, beam: int = 0, exactly: bool = False):
        self.ex = ex
        self.beam = beam
        self.exactly = exactly
        self.g = np.zeros(1)
        self.frontier = None
        self.ub = np.inf

    def __call__(self, k: int, layer: np.ndarray, ends: np.ndarray | None = None) -> np.ndarray:
        ex = self.ex
        S = ex.size
        ends = np.zeros(layer.size, dtype=bool) if ends is None else ends
        ex.ledger.check("pruning", f"the costs so far of {S} states", 16 * S)  # g, and the layer before's
        g = np.full(S, np.inf)
        ex.ledger.hold("pruning", 16 * S)
        if k == 0:
            g[ex.root] = 0.0
        else:
            prev = self.frontier
            # The mode taken at depth k - 1 is weighted gamma^(k-1), as in the interpreter
            # and the DP.  It was gamma^k: every cost so far shrank by gamma against the
            # terminal term, still a valid bound but a weaker one than the costs allow.
            w = ex.model.cost.weight(k - 1, 0.0)  # per mode: pruning needs it
            rows = batch_rows(ex.A * 30)  # the frontier's rows a batch at a time (a minimum: any order)
            for part in (prev[i:i + rows] for i in range(0, prev.size, rows)):
                nxt = ex.table.next[part]
                step = self.g[part][:, None] + w * ex.table.column("cost", part)
                ok = nxt >= 0
                np.minimum.at(g, nxt[ok], step[ok])
        weight_k = ex.model.cost.weight(k, 0.0)
        stop = g[layer] + weight_k * ex.terminal[layer]
        # With ``exactly``, stopping before N is no program: only goal nodes bound it.
        complete = ends if self.exactly else np.ones(layer.size, dtype=bool)
        self.ub = min(self.ub, float(np.min(stop[complete], initial=np.inf)))
        keep = (g[layer] <= self.ub * (1 + 1e-12) + 1e-12) & ~ends
        if self.beam and keep.sum() > self.beam:
            order = np.argsort(np.where(keep, stop, np.inf), kind="stable")
            keep = np.zeros_like(keep)
            keep[order[: self.beam]] = True
        self.g = g
        self.frontier = layer[keep]
        return keep


def learn(
    model: Model,
    horizon: int | None = None,
    method: str | None = None,
    seed: int | None = None,
    max_states: int | None = None,
    progress=None,
    budget: Budget | None = None,
    system: CompiledSystem | None = None,
    cluster: str | None = None,
) -> LearnResult:
    """Find the optimal control program of at most N modes.

    Parameters
    ----------
    model : Model
        A checked problem with modes.
    horizon, method, seed, max_states : optional
        Override the file's ``learn { }`` settings.
    progress : callable, optional
        ``progress(phase, done, tick)`` after each batch, for a progress display: phase
        ``"explore"`` or ``"learn"``, ``tick`` a ``Tick`` (depth k of N, states, pairs).
    budget : Budget, optional
        A wall-clock limit and Ctrl-C flag, checked between batches.  When it stops the
        work, or the state limit is passed, the result is marked incomplete (``stopped``
        says why) and holds the best program found so far: the exact optimum over the
        part explored if exploration was cut short, else the greedy program under the Q
        values learned so far (not verified by DP, which would be more work).
    system : CompiledSystem, optional
        The model compiled (reused, e.g. by ``Problem``); built when not given.
    cluster : str, optional
        ``"ray"`` or ``"ray://HOST:PORT"``: expand the frontiers as tasks on a Ray cluster
        (``cluster.RayFarm``); the result is the same, bit for bit.

    Raises
    ------
    UsageError
        A horizon or state limit below 1, a negative seed, an unknown method (exit 2).
    MdlRuntimeError
        No modes, or ``prune: bound`` on costs that may be negative.
    """
    s = _settings(model.learn, horizon, method, seed, max_states)
    model = dataclasses.replace(model, learn=s)
    system = system if system is not None else CompiledSystem(model)
    report = progress or (lambda *a: None)
    if cluster is not None and s.prune == "none":
        g = _sharded(model, s, system, cluster, report, budget)
    else:
        farm = None
        if cluster is not None:  # pruning needs the whole layer in one place: batches as tasks
            from .cluster import RayFarm, parse_cluster

            farm = RayFarm(model, model.simulate, parse_cluster(cluster), budget=budget)
        ex = Explorer(model, system, s.max_states, farm=farm)
        layers, qr, stop = _search(ex, s, report, _pruner(model, ex, s), budget)
        t1 = time.perf_counter()
        sol = None
        if qr is None or not qr.stopped:
            sol = solve(ex, layers, s.exactly)
            ex.stats.seconds["dp"] = time.perf_counter() - t1
        g = Found.local(ex, layers, qr, stop, sol)
    return _result(model, s, system, g)


def _sharded(model: Model, s, system: CompiledSystem, cluster: str, report, budget) -> Found:
    """Explore and solve with the states owned by shards on the cluster (learn/shards.py);
    the graph is gathered here when it fits, for Q-learning and the graph's export."""
    from .cluster import parse_cluster
    from .dp import Solution
    from .shards import ShardedExplorer

    sx = ShardedExplorer(model, system, parse_cluster(cluster), s.max_states, budget=budget)

    def explored(depth, size, integrated):
        report("explore", 0, Tick("explore", 0, 0, depth, s.horizon, size, integrated, 0, sx.A))

    stop = sx.explore(s.horizon, explored, budget)
    best = sx.solve(s.exactly)
    if sx.fits():
        ex, layers, V = sx.gather()
        sol = Solution(best.value, best.program, V)
        qr = None
        if s.method == "q" and stop is None:
            t0 = time.perf_counter()
            try:
                qr = q_learn(ex, s.horizon, np.random.default_rng(s.seed), lambda done, nodes: report(
                    "learn", done, Tick("learn", done, 0, 0, s.horizon, ex.size, ex.stats.integrated, nodes, ex.A)),
                    budget, layers.nodes)
            except StateLimit as err:  # the Q-table past the limit beside the gathered graph: the DP answers
                stop = err
            finally:
                ex.stats.seconds["learn"] = time.perf_counter() - t0
            if qr is not None and qr.stopped:
                stop = Stopped(qr.stopped, qr.message)
        return Found.local(ex, layers, qr, stop, sol)
    note = ""
    if s.method == "q":
        need = sx.size * sx.A * TransitionTable.STATE_BYTES
        note = (f"the graph of {sx.size} states does not fit this machine for Q-learning ({size_text(need)} of "
                f"transitions, above {size_text(limit('table_bytes'))}); exact DP on the cluster answered")
    return Found(None, None, None, stop, Solution(best.value, best.program, ()), sx.size, sx.max_states, sx.stats,
                  sum(sx.per_depth), sx.pairs(), sx.goal_reached(), sx.path_cost, note)


def _result(model: Model, s, system: CompiledSystem, g: Found) -> LearnResult:
    """The LearnResult of a search: the program run by the interpreter, the verdict."""
    N, qr, sol, stop = s.horizon, g.qr, g.sol, g.stop
    program_ids = q_program(g.ex, qr, N, s.exactly) if qr is not None else sol.program
    modes = tuple(model.modes[a] for a in program_ids)
    t2 = time.perf_counter()
    trace = simulate(model, modes, system=system)
    g.stats.seconds["verify"] = time.perf_counter() - t2
    learned = g.graph_cost(program_ids)
    exact = sol.value if sol is not None else float("nan")
    optimal = bool(np.isfinite(exact) and learned <= exact + 1e-9 * (1 + abs(exact))) or (
        not np.isfinite(exact) and not np.isfinite(learned) and sol is not None)
    status, message = verdict(model, g, optimal, exact)
    if stop is not None and qr is None:
        optimal = False  # only over the part explored
    return LearnResult(
        status=status, message=message, method=s.method if g.ex is not None or s.method == "dp" else "dp",
        horizon=N, seed=s.seed, program=modes, cost=trace.cost,
        learned_cost=learned, exact_cost=exact, optimal=optimal, states=g.nodes, distinct=g.size,
        pairs=g.pairs, updates=qr.updates if qr else 0,
        converged=(qr.converged if qr else True) and stop is None, stats=g.stats, trace=trace,
        stopped=stop.reason if stop is not None else None, explorer=g.ex, layers=g.layers, solution=sol,
        names=model.names,
    )


def _settings(s, horizon, method, seed, max_states):
    """The file's learn settings with the given overrides, checked."""
    s = dataclasses.replace(
        s,
        horizon=s.horizon if horizon is None else horizon,
        method=s.method if method is None else method,
        seed=s.seed if seed is None else seed,
        max_states=s.max_states if max_states is None else max_states,
    )
    # Bad arguments are a usage error (exit 2), not a runtime failure (exit 3).
    for name, value, low in (("horizon", s.horizon, 1), ("state limit", s.max_states, 1), ("seed", s.seed, 0)):
        whole(value, name, low)
    if s.method not in ("q", "dp"):
        raise UsageError(f"the method is 'q' or 'dp', got {s.method!r}")
    return s


def _pruner(model: Model, ex: Explorer, s) -> BoundPruner | None:
    if s.prune == "none":
        return None
    # The checker refuses this with a position (a file's prune: bound); a model made in
    # code can still ask for it.
    if s.prune == "bound" and not bound_pruning_valid(model.cost):
        raise MdlRuntimeError("prune: bound needs costs that are provably non-negative and a per-mode "
                              "discount; use prune: heuristic to prune anyway")
    return BoundPruner(ex, beam=s.beam if s.prune == "heuristic" else 0, exactly=s.exactly)


def _search(ex: Explorer, s, report, prune, budget):
    """Explore, then learn Q: returns (layers, the Q result or None, why it stopped or None).

    Breadth-first exploration first: it integrates every transition in a few large
    batched calls, and exact DP needs the whole graph to verify the learner anyway.
    Q-learning then runs the paper's loop on top of this cache: its known set still grows
    only by the states its draws reach.
    """
    qr = stop = None
    t0 = time.perf_counter()
    try:
        def explored(done, total, depth):
            report("explore", done, Tick("explore", done, total, depth, s.horizon, ex.size, ex.stats.integrated, 0, ex.A))

        def learned(done, nodes):
            report("learn", done, Tick("learn", done, 0, 0, s.horizon, ex.size, ex.stats.integrated, nodes, ex.A))

        layers: Layers = explore(ex, s.horizon, explored, prune, budget)
        if s.method == "q":
            rng = np.random.default_rng(s.seed)
            # A pruned layer leaves states the draws still reach: no bound on the nodes then.
            qr = q_learn(ex, s.horizon, rng, learned, budget, layers.nodes if prune is None else None)
            ex.stats.seconds["learn"] = qr.seconds
    except (Stopped, StateLimit) as err:
        # Exploration was cut short: the best program is the exact optimum over the part
        # of the graph explored so far (unexpanded pairs lead nowhere).
        stop = err
        layers = partial_layers(ex)
        ex.stats.seconds["explore"] = time.perf_counter() - t0
    finally:
        ex.close()
    if qr is not None and qr.stopped:
        stop = Stopped(qr.stopped, qr.message)
    return layers, qr, stop


