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
from ..base.errors import UsageError
from ..base.limits import limit
from ..base.numbers import dumps, plain, short
from ..base.stopping import INTERRUPTED, Budget, Stop, Stopped
from ..model.ir import Model, ModeModel
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_mode import load_core
from ..sim.run_program import Trace, simulate
from . import ahead, emit, product
from .dp import program_of, solve, within
from .explorer import Explorer, Layers, StateLimit, Stats, TransitionTable, explore, partial_layers
from .found import Found, size_text, verdict, warnings
from .progress import Tick
from .prune import pruner
from .qlearn import q_learn, q_program
from .starts import Nominal, OverStarts, evaluate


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
    warnings: tuple[str, ...] = ()  # what the user may want to change (found.warnings)
    # The explored machine (for to_networkx and analyses of the graph): not compared.
    explorer: Explorer | None = dataclasses.field(default=None, compare=False, repr=False)
    layers: Layers | None = dataclasses.field(default=None, compare=False, repr=False)
    solution: object = dataclasses.field(default=None, compare=False, repr=False)  # dp.Solution, or None
    # The problem's names, for a new name.
    names: frozenset = dataclasses.field(default=frozenset(), compare=False, repr=False)
    # Learned over a start set (learn.starts): the program's costs from every start (``cost``
    # is then their objective), and the single-start optimum's over the same starts.
    over: OverStarts | None = None
    nominal: Nominal | None = None
    _starts: object = dataclasses.field(default=None, compare=False, repr=False)  # the StartSet

    @property
    def starts_text(self) -> str:
        """The start set as the file or the command line gave it (``9 points``, ``box(...)``)."""
        return "" if self.over is None else self._starts.describe()

    def program_text(self, problem: str, out: str | None = None, name: str | None = None) -> str:
        """The MDL text ``mdl learn`` prints: a header, an include of ``problem`` and the
        program.

        The include is relative to the folder of ``out``, the file the text will be written
        to, or absolute when that is not known (None). The program is called ``name``, a
        name the problem does not declare (UsageError otherwise), or by default ``best``, or
        ``best_2``, ... when the problem declares ``best`` already."""
        return emit.program_text(self, problem, out, name)

    def to_dict(self) -> dict:
        """The record of ``mdl learn --json`` (schema in docs/commands.md): plain, JSON-ready."""
        st = self.stats
        return plain({
            "status": self.status, "message": self.message, "method": self.method, "horizon": self.horizon,
            "seed": self.seed, "program": [m.name or m.key for m in self.program], "cost": self.cost,
            "learned_cost": self.learned_cost, "exact_cost": self.exact_cost, "optimal": self.optimal,
            "states": self.states, "distinct_states": self.distinct, "pairs": self.pairs, "updates": self.updates,
            "converged": self.converged, "stopped": self.stopped, "states_per_depth": list(st.per_depth),
            "merges": st.merges, "noops": st.noops, "chi_infinity": st.chi,
            "chi_causes": dict(sorted(st.chi_causes.items())), "integrated": st.integrated, "pruned": st.pruned,
            "time_integrated": st.time_integrated, "time_limited": st.time_limited, "warnings": list(self.warnings),
            "final_state": self.trace.final_state, **self._starts_dict(),
        })

    def _starts_dict(self) -> dict:
        """The keys of a result learned over a start set (none otherwise)."""
        if self.over is None:
            return {}
        nominal = None if self.nominal is None else {
            "program": [m.name or m.key for m in self.nominal.program], "cost": self.nominal.over.value}
        return {"objective": self.over.objective, "starts": self.over.size,
                "costs_per_start": [float(c) for c in self.over.costs], "nominal": nominal}

    def to_json(self) -> str:
        return dumps(self.to_dict())

    def to_networkx(self):
        """The explored machine as a networkx MultiDiGraph (mdl/learn/graph.py; needs networkx)."""
        from .graph import to_networkx

        return to_networkx(self)

    def __repr__(self) -> str:
        verdict = f"stopped ({self.stopped})" if self.stopped else "optimal" if self.optimal else "not optimal"
        return (f"<LearnResult {self.status}: cost {short(self.cost, 10)}, {verdict}, {len(self.program)} modes, "
                f"{self.distinct} distinct states>")

    def _repr_html_(self) -> str:
        """Cost, verdict, the program as MDL text and the search, for a notebook (emit.html)."""
        return emit.html(self)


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
    starts=None,
    objective: str | None = None,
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
    starts : StartSet, optional
        Learn the one program that is best over these starts (``learn.starts``; the
        product machine of learn/product.py); ``objective`` ("mean" or "max") aggregates
        the starts' costs (``learn.objective``). The result's ``cost`` is then the
        objective, ``over`` the program's cost per start and ``nominal`` the single-start
        optimum's over the same starts.

    Raises
    ------
    UsageError
        A horizon or state limit below 1, a negative seed, an unknown method (exit 2).
    MdlRuntimeError
        No modes, or ``prune: bound`` on costs that may be negative.
    """
    s = _settings(model.learn, horizon, method, seed, max_states, starts, objective)
    model = dataclasses.replace(model, learn=s)
    system = CompiledSystem.of(model, system)
    if cluster is None and ahead.start():  # after an installation: learning's code on the other core
        try:
            load_core(system.modes, model.simulate)  # while the core's kinds compile here
        finally:
            ahead.wait()
    search, machine = product.machine(model, system)
    result = _result(model, s, system, _find(search, s, machine, cluster, progress or (lambda *a: None), budget))
    return result if s.starts is None else _over_starts(model, s, system, result, budget, cluster)


def _over_starts(model: Model, s, system: CompiledSystem, result: LearnResult, budget, cluster) -> LearnResult:
    """A result learned over the start set, with its costs from every start and the
    single-start optimum's (learned again from x0 alone, unless the budget stops it)."""
    points = s.starts.resolve(s.seed)
    over = evaluate(model, result.program, points, s.objective, system)
    alone = dataclasses.replace(model, learn=dataclasses.replace(s, starts=None))
    base = learn(alone, system=system, budget=budget, cluster=cluster)
    nominal = (None if base.stopped
               else Nominal(base.program, evaluate(model, base.program, points, s.objective, system)))
    # Ctrl-C while the single-start optimum was learned is an interruption of the command.
    stopped = result.stopped or (base.stopped if base.stopped == INTERRUPTED else None)
    return dataclasses.replace(result, cost=over.value, over=over, nominal=nominal, _starts=s.starts, stopped=stopped)


def _find(model: Model, s, system, cluster: str | None, report, budget) -> Found:
    """Explore and learn on the machine ``system`` (a compiled system, or a start set's
    product): in this process, its batches on a cluster, or its states on shards."""
    if cluster is not None and s.prune == "none":
        return _sharded(model, s, system, cluster, report, budget)
    farm = None
    if cluster is not None:  # pruning needs the whole layer in one place: batches as tasks
        from .cluster import RayFarm, parse_cluster

        farm = RayFarm(model, model.simulate, parse_cluster(cluster), budget=budget)
    ex = Explorer(model, system, s.max_states, farm=farm)
    layers, qr, stop = _search(ex, s, report, pruner(model, ex, s), budget)
    t1 = time.perf_counter()
    sol = None
    if qr is None or not qr.stopped:
        sol = solve(ex, layers, s.exactly)
        ex.stats.seconds["dp"] = time.perf_counter() - t1
    return Found.local(ex, layers, qr, stop, sol)


def _sharded(model: Model, s, system, cluster: str, report, budget) -> Found:
    """Explore and solve with the states owned by shards on the cluster (learn/shards.py);
    the graph is gathered here when it fits, for Q-learning and the graph's export."""
    from .cluster import parse_cluster
    from .dp import Solution
    from .shards import ShardedExplorer

    sx = ShardedExplorer(model, system, parse_cluster(cluster), s.max_states, budget=budget)

    def explored(depth, size, integrated):
        report("explore", 0, Tick(phase="explore", done=0, depth=depth, horizon=s.horizon, states=size,
                                       pairs=integrated, modes=sx.A))

    stop = sx.explore(s.horizon, explored, budget)
    best = sx.solve(s.exactly)
    if sx.fits():
        ex, layers, V = sx.gather()
        # Read here, as one process reads it (the fewest modes among ties: dp.read_program).
        sol = Solution(best.value, program_of(ex, layers, V, s.exactly, best.value), V)
        qr = None
        if s.method == "q" and stop is None:
            t0 = time.perf_counter()
            try:
                qr = q_learn(ex, s.horizon, np.random.default_rng(s.seed), lambda done, nodes: report(
                    "learn", done, Tick(phase="learn", done=done, horizon=s.horizon, states=ex.size,
                                        pairs=ex.stats.integrated, nodes=nodes, modes=ex.A)),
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
    return Found(ex=None, layers=None, qr=None, stop=stop, sol=Solution(best.value, best.program, ()), size=sx.size,
                 max_states=sx.max_states, stats=sx.stats, nodes=sum(sx.per_depth), pairs=sx.pairs(),
                 goal_reached=sx.goal_reached(), graph_cost=sx.path_cost, note=note)


def _result(model: Model, s, system: CompiledSystem, g: Found) -> LearnResult:
    """The LearnResult of a search: the program run by the interpreter, the verdict."""
    N, qr, sol, stop = s.horizon, g.qr, g.sol, g.stop
    program_ids = q_program(g.ex, qr, g.layers, s.exactly) if qr is not None else sol.program
    modes = tuple(model.modes[a] for a in program_ids)
    t2 = time.perf_counter()
    trace = simulate(model, modes, system=system)
    g.stats.seconds["verify"] = time.perf_counter() - t2
    learned = g.graph_cost(program_ids)
    exact = sol.value if sol is not None else float("nan")
    optimal = bool(np.isfinite(exact) and within(learned, exact)) or (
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
        names=model.names, warnings=warnings(model, g.stats),
    )


def _settings(s, horizon, method, seed, max_states, starts=None, objective=None):
    """The file's learn settings with the given overrides, checked."""
    s = dataclasses.replace(
        s,
        horizon=s.horizon if horizon is None else horizon,
        method=s.method if method is None else method,
        seed=s.seed if seed is None else seed,
        max_states=s.max_states if max_states is None else max_states,
        starts=s.starts if starts is None else starts,
        objective=s.objective if objective is None else objective,
    )
    # Bad arguments are a usage error (exit 2), not a runtime failure (exit 3).
    for name, value, low in (("horizon", s.horizon, 1), ("state limit", s.max_states, 1), ("seed", s.seed, 0)):
        whole(value, name, low)
    if s.method not in ("q", "dp"):
        raise UsageError(f"the method is 'q' or 'dp', got {s.method!r}")
    if s.objective not in product.OBJECTIVES:
        raise UsageError(f"the objective is 'mean' or 'max', got {s.objective!r}")
    if objective is not None and s.starts is None:
        raise UsageError("an objective aggregates the costs over a start set: give the starts too")
    return s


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
            report("explore", done, Tick(phase="explore", done=done, total=total, depth=depth, horizon=s.horizon,
                                         states=ex.size, pairs=ex.stats.integrated, modes=ex.A))

        def learned(done, nodes):
            report("learn", done, Tick(phase="learn", done=done, horizon=s.horizon, states=ex.size,
                                       pairs=ex.stats.integrated, nodes=nodes, modes=ex.A))

        layers: Layers = explore(ex, s.horizon, explored, prune, budget)
        if s.method == "q":
            rng = np.random.default_rng(s.seed)
            # A pruned layer leaves states the draws still reach: no bound on the nodes then.
            qr = q_learn(ex, s.horizon, rng, learned, budget, layers.nodes if prune is None else None)
            ex.stats.seconds["learn"] = qr.seconds
    except Stop as err:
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
