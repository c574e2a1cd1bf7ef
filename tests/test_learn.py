"""Acceptance tests of ``mdl.learn.learner.learn`` (explorer, DP, Q-learning) against oracles.

The oracle of optimality is an exhaustive enumeration of every mode string of at most N
modes, written here and not through the explorer: the strings of one length run together
as one batch per mode on ``mdl.sim.run_mode.run_mode``, from the exact end states of their
prefixes (no merging), under the interpreter's rules -- a program may stop after any
number of modes and pays the terminal cost where it stops; a mode ending on the goal set
ends the program; chi-infinity costs inf; the k-th mode is weighted gamma^k (per mode) or
gamma^t at its start time (per time; its own cost, from run_mode, discounted inside it).
A sample of strings is re-run one by one through
``mdl.sim.run_program.simulate`` to show that the enumeration follows the interpreter.

The mazes of Section 2.3 are checked against a Dijkstra search on the grid (primitive
moves) and over mode strings (the 45 modes), both written here, and the state count of
Section 3.1 against the paper's formula, with the difference explained in
``test_planar_state_count``.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import logging
import math
from pathlib import Path

import numpy as np
import pytest

import mdl
from mdl.learn.explorer import TransitionTable
from mdl.learn.learner import learn
from mdl.model.ir import Model
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.run_mode import NOOP, run_mode
from mdl.sim.run_program import simulate

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
REL = 1e-9  # relative agreement of costs computed along different paths


# ---- problems ---------------------------------------------------------------------------------
def shipped(name: str) -> Model:
    return mdl.check(path=PROGRAMS / f"{name}.mdl")


def variant(name: str, extra: str) -> Model:
    """A shipped problem with more statements after it (later settings override)."""
    return mdl.check(f'include "{PROGRAMS / name}.mdl"\n{extra}\n', file="variant.mdl")


def shrunk_maze(name: str, rows: list[str], steps: int | None = None) -> Model:
    """The shipped maze problem with its 10 x 10 map replaced by ``rows`` (square).

    Everything else of the file is kept as written (laws, costs, goal); the clamp to the
    boundary follows the new size, and so do the step interrupts ``go[1..m]`` of maze45.
    """
    text = (PROGRAMS / f"{name}.mdl").read_text()
    start, end = text.index("grid maze = ["), text.index("]\n", text.index("grid maze = ["))
    size = len(rows)
    assert all(len(r) == size for r in rows)
    grid = "grid maze = [\n" + "".join(f'  "{r}",\n' for r in rows)
    text = text[:start] + grid + text[end:]
    text = text.replace("clamp(p + u, 0, 9)", f"clamp(p + u, 0, {size - 1})")
    m = steps or size - 1
    text = text.replace("go[m in 1..9]", f"go[m in 1..{m}]").replace("go[1..9]", f"go[1..{m}]")
    return mdl.check(text, file=f"{name}_small.mdl")


def with_learn(model: Model, **changes) -> Model:
    return dataclasses.replace(model, learn=dataclasses.replace(model.learn, **changes))


PLANAR_LAWS = """
system continuous {
  state x = [1, 1]
  input u[2]
  flow x' = u
}
law k1: u = [[1, 0.1], [0, -1]] * x
law k2: u = [[-1, 0], [-0.2, 2]] * x
interrupt xi1[j in 1..3]: x[2]^2 < 0.75^j
interrupt xi2[j in 1..3]: x[1]^2 < 0.75^j
"""

# Small problems designed to exercise one rule each; every optimum is a non-empty string.
INLINE = {
    # Per-mode discount with a running and a per-mode cost; the target is off the origin.
    "discount_per_mode": PLANAR_LAWS + """
modes (k1, xi1[1..3]), (k2, xi2[1..3])
cost {
  running: 0.05 * norm(x)
  mode: 0.1
  terminal: norm(x - [2, 0])
  discount: 0.8 per mode
}
learn { horizon: 3 }
""",
    # Discount by duration (semi-Markov): gamma^t at the start of each mode and at the end.
    "discount_per_time": PLANAR_LAWS + """
modes (k1, xi1[1..3]), (k2, xi2[1..3])
cost {
  mode: 0.2
  terminal: norm(x - [2, 0])
  discount: 0.7 per time
}
learn { horizon: 3 }
""",
    # A goal set that ends the program; reaching it early beats the penalty.
    "goal": PLANAR_LAWS + """
modes (k1, xi1[1..3]), (k2, xi2[1..3])
cost {
  mode: 1
  goal: x[1]^2 < 0.75^3 and x[2] > 1.5
  terminal: if x[1]^2 < 0.75^3 and x[2] > 1.5 then 0 else 10 + norm(x)
}
learn { horizon: 3 }
""",
    # Negative per-mode cost: longer strings pay off, so stopping early must not win.  The
    # optimum is (k1, xi1[1]) three times: the last two are no-ops (the interrupt holds at
    # entry), and a no-op is still a mode that pays its per-mode cost.
    "negative": PLANAR_LAWS + """
modes (k1, xi1[1..3]), (k2, xi2[1..3])
cost {
  mode: -0.5
  terminal: 0.1 * norm(x)
}
learn { horizon: 3 }
""",
    # A mode that never fires (chi-infinity by the time limit) next to real ones.
    "chi": PLANAR_LAWS + """
interrupt never: x[1] < -100
modes (k1, xi1[1..3]), (k2, xi2[1..3]), (k1, never)
cost { terminal: norm(x - [3, 0.5]) }
simulate { time_limit: 5 }
learn { horizon: 3 }
""",
    # Exactly N modes, no stopping early.
    "exactly": PLANAR_LAWS + """
modes (k1, xi1[1..3]), (k2, xi2[1..3])
cost { terminal: norm(x) }
learn { horizon: 3  exactly: true }
""",
}


def inline(name: str):
    return mdl.check(INLINE[name], file=f"{name}.mdl")


# A small maze for both mode sets: 7 primitive steps, or 2 modes (north go[4], east go[3]).
SMALL_MAZE = [
    "...G.",
    ".#.#.",
    ".#...",
    ".##..",
    "S....",
]


# ---- the oracle: every mode string ------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Enumeration:
    """Every program of at most N modes, as (strings, costs) arrays per ending."""

    strings: tuple[tuple[int, ...], ...]
    costs: np.ndarray  # (P,)

    @property
    def best(self) -> float:
        return float(self.costs.min())

    @property
    def argmin(self) -> tuple[int, ...]:
        return self.strings[int(np.argmin(self.costs))]


def enumerate_programs(model, N: int) -> Enumeration:
    """Run all mode strings of at most N modes; a string's cost is recorded where it ends.

    A string of k modes ends when it stops (any k without ``exactly``, else k = N), when
    its k-th mode ends on the goal (its extensions are the same program), or in
    chi-infinity (cost inf; its extensions too, so they are not run).
    """
    system = CompiledSystem(model)
    modes = [system.mode(m) for m in model.modes]
    A = len(modes)
    gamma, by_time = model.cost.discount, model.cost.discount_by == "time"
    exactly = model.learn.exactly

    def weight(k, t):  # one weight per string, t its time so far
        return gamma ** t if by_time else np.full_like(t, gamma ** k)

    X = np.array(model.system.x0, dtype=float)[None, :]
    S = np.zeros((1, 0), dtype=np.int64)
    acc, T = np.zeros(1), np.zeros(1)
    out_s, out_c = [], []

    def record(strings, costs):
        out_s.extend(tuple(int(a) for a in s) for s in strings)
        out_c.append(np.asarray(costs, dtype=float))

    for k in range(N + 1):
        if k == N or not exactly:
            with np.errstate(all="ignore"):
                term = system.terminal_cost(X)
            record(S, acc + weight(k, T) * term)
        if k == N or X.shape[0] == 0:
            break
        B = X.shape[0]
        outs = [run_mode(cm, X, model.simulate) for cm in modes]  # one batch per mode
        Xn = np.concatenate([o.x for o in outs])
        cost = np.concatenate([o.cost for o in outs])
        tau = np.concatenate([o.tau for o in outs])
        finite = np.concatenate([o.cause for o in outs]) <= NOOP
        Sn = np.concatenate([np.column_stack([S, np.full(B, a)]) for a in range(A)])
        accn = np.tile(acc, A) + np.tile(weight(k, T), A) * np.where(finite, cost, 0.0)
        Tn = np.tile(T, A) + tau
        record(Sn[~finite], np.full(int((~finite).sum()), np.inf))
        with np.errstate(all="ignore"):
            goal = finite & system.at_goal(Xn)
            if goal.any():  # (an empty batch trips ops.compare on vectors)
                gterm = system.terminal_cost(Xn[goal])
                record(Sn[goal], accn[goal] + weight(k + 1, Tn[goal]) * gterm)
        keep = finite & ~goal
        X, S, acc, T = Xn[keep], Sn[keep], accn[keep], Tn[keep]
    return Enumeration(tuple(out_s), np.concatenate(out_c))


@functools.cache
def oracle(key: str, N: int) -> Enumeration:
    return enumerate_programs(problem(key), N)


@functools.cache
def problem(key: str):
    """'planar', 'inline:goal', 'small:maze45', ... -> a checked model (built once)."""
    kind, _, name = key.rpartition(":")
    if kind == "inline":
        return inline(name)
    if kind == "small":
        return shrunk_maze(name, SMALL_MAZE)
    return shipped(name)


@functools.cache
def learned(key: str, N: int, method: str, seed: int = 0):
    return learn(problem(key), N, method, seed)


def close(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=REL, abs_tol=1e-12)


# (problem, horizon): shipped problems at small horizons, the shrunk mazes, inline problems.
# planar and planar_travel at N <= 4 and maze at N = 5 are best left at once (the empty
# program); planar at N = 5 and maze45 at N = 3 (north 9, east 9, over one wall: 102) not.
EXHAUSTIVE = [
    ("planar", 3), pytest.param("planar", 4, marks=pytest.mark.slow), pytest.param("planar", 5, marks=pytest.mark.slow),
    ("planar_travel", 3),
    ("maze", 5), ("maze45", 3),
    ("small:maze", 7), ("small:maze45", 3),
    *((f"inline:{name}", 3) for name in INLINE),
]


# ---- 1. learned cost == exhaustive minimum ----------------------------------------------------
@pytest.mark.parametrize("key, N", EXHAUSTIVE, ids=[
    "-N".join(map(str, getattr(p, "values", p))) for p in EXHAUSTIVE])
def test_enumeration_follows_the_interpreter(key, N):
    """A sample of strings, re-run one by one by ``simulate``, costs what the batch said."""
    model, enum = problem(key), oracle(key, N)
    rng = np.random.default_rng(7)
    picks = set(rng.choice(len(enum.strings), size=min(25, len(enum.strings)), replace=False).tolist())
    picks.add(int(np.argmin(enum.costs)))
    for i in sorted(picks):
        modes = tuple(model.modes[a] for a in enum.strings[i])
        trace = simulate(model, modes)
        assert close(trace.cost, float(enum.costs[i])), (enum.strings[i], trace.cost, enum.costs[i])


@pytest.mark.parametrize("method", ["dp", "q"])
@pytest.mark.parametrize("key, N", EXHAUSTIVE, ids=[
    "-N".join(map(str, getattr(p, "values", p))) for p in EXHAUSTIVE])
def test_learned_cost_is_the_exhaustive_minimum(key, N, method):
    enum = oracle(key, N)
    r = learned(key, N, method)
    assert close(r.exact_cost, enum.best), (r.exact_cost, enum.best, enum.argmin)
    assert close(r.cost, enum.best), (r.cost, enum.best)  # the program as `mdl run` costs it
    assert close(r.learned_cost, enum.best)
    assert r.optimal
    assert len(r.program) <= N
    if problem(key).learn.exactly:
        assert len(r.program) == N or r.trace.status == "goal"


def test_the_inline_problems_are_not_trivial():
    """Each designed problem has an optimum that runs modes, and the rule it is about bites."""
    for name in INLINE:
        enum = oracle(f"inline:{name}", 3)
        assert len(enum.argmin) > 0, name
        assert enum.best < float(enum.costs[0]) or name == "exactly", name  # costs[0]: stop at once
    goal = learned("inline:goal", 3, "dp")
    assert goal.trace.status == "goal"
    assert len(learned("inline:negative", 3, "dp").program) == 3
    chi = oracle("inline:chi", 3)
    assert np.isinf(chi.costs).any()
    assert learned("inline:chi", 3, "dp").stats.chi > 0


# ---- 2. Q-learning, biased exploration, pruning -----------------------------------------------
SHIPPED = [("planar", 4), ("planar", 5), ("planar_travel", 3), ("maze", 40), ("maze45", 12)]


@pytest.mark.parametrize("key, N", SHIPPED, ids=[f"{k}-N{n}" for k, n in SHIPPED])
def test_q_learning_agrees_with_dp(key, N):
    dp, q = learned(key, N, "dp"), learned(key, N, "q")
    assert q.status == "ok" and q.converged and q.optimal
    assert close(q.cost, dp.cost) and close(q.exact_cost, dp.exact_cost)
    assert q.updates > 0 and dp.updates == 0
    assert (q.states, q.distinct, q.pairs) == (dp.states, dp.distinct, dp.pairs)


@pytest.mark.parametrize("name, N", [("maze", 40), ("maze45", 12), ("planar", 4)])
def test_biased_exploration_reaches_the_optimum(name, N):
    model = variant(name, "learn {\n  exploration: biased\n  confidence: 0.5\n}")
    assert model.learn.exploration == "biased" and model.learn.confidence == 0.5
    r = learn(model, N, "q", 0)
    assert r.status == "ok" and r.optimal
    assert close(r.cost, learned(name, N, "dp").cost)


@pytest.mark.parametrize("name, N", [("maze", 40), ("maze45", 12)])
def test_bound_pruning_keeps_the_optimum_with_fewer_states(name, N):
    """Regression: goal nodes were dropped before the pruner saw them, so a program that
    ends on the goal never bounded the optimum and the mazes were not pruned at all."""
    full = learned(name, N, "dp")
    r = learn(variant(name, "learn { prune: bound }"), N, "dp", 0)
    assert r.optimal and close(r.cost, full.cost) and close(r.exact_cost, full.exact_cost)
    assert r.stats.pruned > 0
    assert r.states < full.states  # (state, depth) nodes: maze 3200 -> 1198, maze45 1120 -> 620
    # Transitions are integrated once per distinct state: maze reaches all 100 cells
    # either way (495 transitions); maze45 expands fewer cells (4455 -> 3015).
    assert r.stats.integrated <= full.stats.integrated
    if name == "maze45":
        assert r.stats.integrated < full.stats.integrated
    q = learn(variant(name, "learn { prune: bound }"), N, "q", 0)
    assert q.optimal and close(q.cost, full.cost)


@pytest.mark.slow
def test_bound_pruning_with_a_per_mode_discount():
    """The pruner weights the k-th mode gamma^k, as the interpreter and the DP do."""
    rows = ["....G", ".###.", ".....", ".###.", "S...."]
    base = shrunk_maze("maze", rows)
    for gamma in (0.5, 0.9):
        model = dataclasses.replace(base, cost=dataclasses.replace(base.cost, discount=gamma))
        full = learn(model, 10, "dp", 0)
        assert close(learn(model, 8, "dp", 0).exact_cost, enumerate_programs(model, 8).best)
        pruned = learn(with_learn(model, prune="bound"), 10, "dp", 0)
        assert close(pruned.exact_cost, full.exact_cost), gamma
        assert pruned.stats.pruned > 0


@pytest.mark.slow
def test_bound_pruning_with_exactly():
    """Regression: with ``exactly`` a stop before N is no program, so its cost must not
    bound the optimum (stopping at x0 cost sqrt(2) < 3 modes at 1 each: everything was
    pruned and no program was left)."""
    text = INLINE["exactly"].replace("cost { terminal: norm(x) }", "cost {\n  mode: 1\n  terminal: norm(x)\n}")
    model = mdl.check(text, file="exactly_mode_cost.mdl")
    enum = enumerate_programs(model, 3)
    assert 3 < enum.best < 5
    for method in ("dp", "q"):
        pruned = learn(with_learn(model, prune="bound"), 3, method, 0)
        assert pruned.status == "ok" and close(pruned.exact_cost, enum.best) and close(pruned.cost, enum.best)
    # Goal nodes end a program of fewer than N modes, and do bound it.
    model = with_learn(shrunk_maze("maze45", SMALL_MAZE), exactly=True, prune="bound")
    enum = enumerate_programs(model, 4)
    r = learn(model, 4, "dp", 0)
    assert close(r.exact_cost, enum.best) and r.trace.status == "goal" and r.stats.pruned > 0


def test_different_seeds_give_the_same_optimum():
    costs = {learn(shipped("maze45"), 12, "q", seed).cost for seed in (0, 1, 2)}
    assert costs == {learned("maze45", 12, "dp").cost}
    for seed in (1, 2):
        r = learn(shipped("planar"), 5, "q", seed)
        assert r.optimal and close(r.cost, learned("planar", 5, "dp").cost)


# ---- 3. the mazes of Section 2.3 --------------------------------------------------------------
MOVES = {"north": (0, 1), "south": (0, -1), "east": (1, 0), "west": (-1, 0), "still": (0, 0)}


def grid_of(model):
    g = model.grids["maze"]
    return np.asarray(g.cells, dtype=bool), tuple(g.start), tuple(g.goal)


def step(cell, move, size):
    dx, dy = MOVES[move]
    return min(max(cell[0] + dx, 0), size - 1), min(max(cell[1] + dy, 0), size - 1)


def dijkstra(start, goal, edges):
    """Cheapest path by (cost, steps, modes); ``edges(cell)`` yields (cell', cost, steps)."""
    best = {start: (0, 0, 0)}
    heap = [(0, 0, 0, start)]
    while heap:
        c, s, m, cell = heapq.heappop(heap)
        if best.get(cell, (math.inf,)) < (c, s, m):
            continue
        if cell == goal:
            return c, s, m
        for nxt, dc, ds in edges(cell):
            key = (c + dc, s + ds, m + 1)
            if key < best.get(nxt, (math.inf, math.inf, math.inf)):
                best[nxt] = key
                heapq.heappush(heap, (*key, nxt))
    return None


def primitive_edges(walls, goal):
    """The paper's c(x, u): 0 for a step onto the goal, 100 onto a wall, 1 otherwise."""
    size = walls.shape[0]

    def edges(cell):
        for move in MOVES:
            nxt = step(cell, move, size)
            yield nxt, 0 if nxt == goal else 100 if walls[nxt] else 1, 1
    return edges


def mode_edges(walls, m_max):
    """maze45's cost of a mode (move, go[m]): 1, plus 100 for each step that lands on a wall."""
    size = walls.shape[0]

    def edges(cell):
        for move in MOVES:
            here, wall = cell, 0
            for m in range(1, m_max + 1):
                here = step(here, move, size)
                wall += bool(walls[here])
                yield here, 1 + 100 * wall, m
    return edges


def walk(model, program):
    """Cells visited by a learned program on the grid (from the trace), and steps taken."""
    trace = simulate(model, program)
    return [tuple(int(round(v)) for v in s.state) for s in trace.segments], sum(s.duration for s in trace.segments)


def test_maze_primitive_moves_give_a_shortest_path():
    model = shipped("maze")
    walls, start, goal = grid_of(model)
    assert start == (0, 0) and goal == (9, 9) and not walls[start] and not walls[goal]
    cost, steps, _ = dijkstra(start, goal, primitive_edges(walls, goal))
    assert (cost, steps) == (19, 20)  # 20 steps, none on a wall, the last one free
    for method in ("dp", "q"):
        r = learned("maze", 40, method)
        cells, n = walk(model, r.program)
        assert r.trace.status == "goal" and cells[-1] == goal
        assert r.cost == cost and len(r.program) == steps == n
        assert not any(walls[c] for c in cells)


def test_maze45_gives_a_fewest_mode_string():
    """On the shipped map the fewest-mode string (6 modes) is no shortest path: every
    6-mode string that crosses no wall takes at least 22 steps, against 20 with primitive
    moves (the paper's remark that its Fig. 2(b) string "happens to be" shortest depends
    on its map)."""
    model = shipped("maze45")
    walls, start, goal = grid_of(model)
    cost, steps, modes = dijkstra(start, goal, mode_edges(walls, 9))
    # The cheapest string crosses no wall, so its cost is its number of modes.
    assert (cost, modes, steps) == (6, 6, 22)
    fewest = _bfs_modes(walls, start, goal, 9)
    assert fewest == 6
    prim = learned("maze", 40, "dp")
    for method in ("dp", "q"):
        r = learned("maze45", 12, method)
        cells, n = walk(model, r.program)
        assert r.trace.status == "goal" and cells[-1] == goal
        assert r.cost == 6 and len(r.program) == fewest
        assert n >= steps == 22 > len(prim.program) == 20  # fewer modes, more steps


def _bfs_modes(walls, start, goal, m_max):
    """Fewest modes from start to goal over wall-free modes (breadth-first over strings)."""
    size = walls.shape[0]
    seen, frontier, depth = {start}, [start], 0
    while frontier:
        if goal in frontier:
            return depth
        depth += 1
        nxt = []
        for cell in frontier:
            for move in MOVES:
                here = cell
                for _ in range(m_max):
                    here = step(here, move, size)
                    if walls[here]:
                        break
                    if here not in seen:
                        seen.add(here)
                        nxt.append(here)
        frontier = nxt
    return None


# A staircase of six one-cell modes is the shortest path (7 steps); a detour of three
# straight runs up, across and down is the fewest-mode string (11 steps).  The two routes
# meet only at S and G, so no mix of them is shorter in either measure.
STAIRCASE = [
    ".....#",
    ".###.#",
    ".###G#",
    ".##..#",
    ".#..##",
    "S..###",
]


def test_shortest_path_and_fewest_modes_differ():
    prim_model = shrunk_maze("maze", STAIRCASE)
    modes_model = shrunk_maze("maze45", STAIRCASE)
    walls, start, goal = grid_of(prim_model)
    p_cost, p_steps, _ = dijkstra(start, goal, primitive_edges(walls, goal))
    assert (p_cost, p_steps) == (6, 7)
    m_cost, _, m_modes = dijkstra(start, goal, mode_edges(walls, 5))
    assert (m_cost, m_modes) == (3, 3) and _bfs_modes(walls, start, goal, 5) == 3
    prim = learn(prim_model, 12, "q", 0)
    fewest = learn(modes_model, 6, "q", 0)
    assert prim.optimal and fewest.optimal
    assert prim.cost == p_cost and len(prim.program) == p_steps == 7
    _, prim_steps = walk(prim_model, prim.program)
    cells, fewest_steps = walk(modes_model, fewest.program)
    assert fewest.cost == 3 and len(fewest.program) == 3 and cells[-1] == goal
    assert fewest_steps == 11 > prim_steps == 7  # fewer modes, more steps
    assert [modes_model.mode_name(m) for m in fewest.program] == ["(north, go[5])", "(east, go[4])",
                                                                 "(south, go[2])"]
    # The primitive optimum as modes: six runs of one direction, against three.
    runs = 1 + sum(a.law.key != b.law.key for a, b in zip(prim.program, prim.program[1:]))
    assert runs == 6


# ---- 4. the state count of Section 3.1 --------------------------------------------------------
@pytest.mark.slow
def test_planar_state_count():
    """The paper counts 2 * sum_{i=0}^{5} 5^i = 7812 reachable states at N = 5; mdl reports
    7808 distinct states.  The difference, worked out here from the exhaustive run:

    * Depth 0 is the one state x0, not 2 * 5^0 = 2: the paper's argument gives 7811.
    * That argument: both flows are autonomous and each family's levels are nested
      (x_i^2 < delta^j), so (k1, xi1[j]) (k1, xi1[j']) ends where (k1, xi1[max(j, j')])
      does -- a repeat of a law with a lower or equal level is a no-op.  Every string thus
      reduces to one whose laws alternate, and there are 2 * 5^i of those with i modes;
      their end states are all different, so 1 + sum_{i=1}^{5} 2 * 5^i = 7811 states.
    * mdl merges states that agree within ``merge_tol`` = 1e-6 (hash-grid cells of that
      width in sign(x) log(1 + |x|)).  Five pairs of those 7811 states lie closer than
      that, all at depth 5: (k1, xi1[3]) (k2, xi2[4]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[j])
      and (k1, xi1[5]) (k2, xi2[5]) (k1, xi1[3]) (k2, xi2[2]) (k1, xi1[j]), j = 1..5, end
      about 4.4e-7 apart relative to |x| (x1 near 17.9, 20.6, 23.8, 27.5, 31.8).  Under
      k1, H = x2 (x1 + 0.05 x2) is conserved and a mode to level j ends at
      x2 = delta^(j/2), x1 = H / x2 - 0.05 x2: the two 4-mode prefixes end at different
      states, (0.866, 10.964) and (0.75, 11.641), whose H agree to 4.6e-7 by coincidence,
      so the last mode maps them to five nearly equal pairs.  Three of the pairs (j = 1,
      2, 3) fall into one cell and merge; two (j = 4, 5) straddle a cell boundary and stay
      apart.  7811 - 3 = 7808.
    * With merge_tol = 1e-7 no pair merges and mdl reports 7811; the states of one
      reduced string agree to about 2e-9 (the integrator), far inside either tolerance.
    """
    model = shipped("planar")
    enum_x, strings = _planar_end_states()
    assert len(strings) == sum(10 ** i for i in range(6))  # every string, no merging

    def reduced(s):
        out = []
        for a in s:
            law, level = divmod(a, 5)
            if out and out[-1][0] == law:
                out[-1] = (law, max(out[-1][1], level))
            else:
                out.append((law, level))
        return tuple(out)

    classes: dict[tuple, list[int]] = {}
    for i, s in enumerate(strings):
        classes.setdefault(reduced(s), []).append(i)
    assert len(classes) == 1 + sum(2 * 5 ** i for i in range(1, 6)) == 7811 == 2 * sum(5 ** i for i in range(6)) - 1
    # One reduced string, one state (to the integrator's accuracy).
    spread = max(float(np.abs(enum_x[v] - enum_x[v[0]]).max()) for v in classes.values())
    assert spread < 1e-8
    keys = list(classes)
    reps = np.array([classes[c][0] for c in keys])
    phi = np.sign(enum_x[reps]) * np.log1p(np.abs(enum_x[reps]))
    tol = model.learn.merge_tol
    assert tol == 1e-6
    # Pairs of different reduced strings whose states agree within the tolerance.
    order = np.argsort(phi[:, 0])
    close_pairs = []
    for a in range(len(order)):
        for b in range(a + 1, len(order)):
            i, j = order[a], order[b]
            if phi[j, 0] - phi[i, 0] >= tol:
                break
            if abs(phi[j, 1] - phi[i, 1]) < tol:
                close_pairs.append((i, j))
    names = [model.mode_name(m) for m in model.modes]
    shown = sorted(
        (tuple(" ".join(f"(k{law + 1}, xi{law + 1}[{lv + 1}])" for law, lv in keys[i]) for i in pair),
         tuple(enum_x[reps[i]].round(6) for i in pair))
        for pair in close_pairs)
    for pair in shown:
        print(pair)  # pytest -s shows the strings and their states
    assert len(close_pairs) == 5 and names[0] == "(k1, xi1[1])"
    prefixes = {frozenset((keys[i][:4], keys[j][:4])) for i, j in close_pairs}
    assert prefixes == {frozenset((((0, 2), (1, 3), (0, 2), (1, 0)), ((0, 4), (1, 4), (0, 2), (1, 1))))}
    assert sorted(keys[i][4] for i, _ in close_pairs) == [(0, lv) for lv in range(5)]
    same_cell = [p for p in close_pairs if (np.floor(phi[p[0]] / tol) == np.floor(phi[p[1]] / tol)).all()]
    assert sorted(keys[i][4][1] for i, _ in same_cell) == [0, 1, 2]  # j = 1, 2, 3
    # The conserved quantity of k1 explains the coincidence.
    pa, pb = (enum_x[strings.index(s)] for s in ((2, 8, 2, 5), (4, 9, 2, 6)))
    h = lambda x: x[1] * (x[0] + 0.05 * x[1])
    assert np.abs(pa - pb).max() > 0.1 and abs(h(pa) / h(pb) - 1) < 1e-6

    r = learned("planar", 5, "dp")
    assert r.distinct == 7811 - len(same_cell) == 7808
    assert r.stats.per_depth[0] == 1
    fine = learn(with_learn(model, merge_tol=1e-7), 5, "dp", 0)
    assert fine.distinct == 7811
    assert close(fine.cost, r.cost)
    # Finer still, the integrator's error (~2e-9 between the end states of strings that
    # reduce to one) splits states: 4 more than the argument allows (the figure of docs/paper.md).
    finer = learn(with_learn(model, merge_tol=1e-9), 5, "dp", 0)
    assert finer.distinct == 7815
    assert close(finer.cost, r.cost)


def test_fig3_caption_string_is_not_the_optimum():
    """Design §3: the left string of the Fig. 3 caption ends far from the origin for the
    model as stated (x_f near (-31.4, -0.49)), so it is no oracle; the exhaustive optimum
    over all 111111 strings is what the tests compare with."""
    model = shipped("planar")
    by_key = {m.key: m for m in model.modes}
    caption = ["(k1, xi1[3])", "(k2, xi2[5])", "(k1, xi1[5])", "(k2, xi2[3])", "(k1, xi1[5])"]
    trace = simulate(model, tuple(by_key[k] for k in caption))
    assert trace.status == "ok" and trace.cost > 30
    assert oracle("planar", 5).best < 0.5 < trace.cost


@functools.cache
def _planar_end_states():
    """End state of every string of at most 5 modes of planar (no merging), and the strings."""
    model = shipped("planar")
    system = CompiledSystem(model)
    modes = [system.mode(m) for m in model.modes]
    X, S = model.system.x0[None, :].astype(float), [()]
    xs, ss = [X], list(S)
    for _ in range(5):
        X = np.concatenate([run_mode(cm, X, model.simulate).x for cm in modes])
        S = [s + (a,) for a in range(len(modes)) for s in S]
        xs.append(X)
        ss.extend(S)
    return np.concatenate(xs), ss


# ---- 6. bad input and limits ------------------------------------------------------------------
@pytest.mark.parametrize("N", [0, -3])
def test_horizon_below_one_is_a_usage_error(N):
    with pytest.raises(mdl.UsageError) as err:
        learn(shipped("maze45"), N, "dp")
    assert err.value.exit_code == mdl.ExitCode.USAGE
    assert "horizon must be a whole number of at least 1" in err.value.message


@pytest.mark.parametrize("what, value", [("seed", -1), ("seed", 1.5), ("max_states", 0), ("method", "sarsa")])
def test_learning_arguments_out_of_range_are_usage_errors(what, value):
    problem = mdl.Problem(shipped("maze45"))
    with pytest.raises(mdl.UsageError):
        problem.learn(**{what: value})


def test_horizon_zero_in_the_file_is_a_check_error():
    with pytest.raises(mdl.CheckError) as err:
        variant("maze45", "learn { horizon: 0 }")
    assert "'horizon' must be at least 1, got 0" in err.value.render()


def test_no_modes():
    text = "problem p\nsystem continuous {\n  state x = [1, 1]\n  input u[2]\n  flow x' = u\n}\n" \
           "cost { terminal: norm(x) }\n"
    with pytest.raises(mdl.MdlError) as err:
        learn(mdl.check(text, file="p.mdl"), 3, "dp")
    assert "declares no modes" in err.value.message
    assert err.value.exit_code == mdl.ExitCode.BAD_INPUT


WALLED_IN = [
    "..#G",
    "..##",
    "....",
    "S...",
]


@pytest.mark.parametrize("method", ["dp", "q"])
def test_goal_out_of_reach_is_incomplete(method):
    """maze45 on a map whose goal is walled in (crossing walls costs, but the horizon is
    too short to get there): the best program stops short, and the status says so."""
    model = shrunk_maze("maze45", WALLED_IN, steps=1)
    r = learn(model, 3, method, 0)
    assert r.status == "incomplete"
    assert "no program of at most 3 modes ends on the goal set" in r.message
    assert r.exact_cost == 1000 and r.cost == 1000 and r.optimal
    reach = learn(model, 6, method, 0)  # through the wall: 5 modes, 100 for the wall cell
    assert reach.status == "ok" and reach.trace.status == "goal"


def test_no_finite_program_is_incomplete():
    """Every mode ends in chi-infinity and stopping early is not allowed."""
    text = INLINE["exactly"].replace("modes (k1, xi1[1..3]), (k2, xi2[1..3])",
                                     "interrupt never: x[1] < -100\nmodes (k1, never)")
    r = learn(mdl.check(text + "simulate { time_limit: 2 }\n", file="chi.mdl"), 2, "dp", 0)
    assert r.status == "incomplete" and "no program of at most 2 modes has a finite cost" in r.message
    assert math.isinf(r.exact_cost)


def test_state_limit_keeps_the_best_program_over_the_part_explored():
    r = learn(shipped("planar"), 3, "dp", max_states=100)
    assert r.status == "incomplete" and r.stopped == "state_limit" and not r.optimal
    assert "more than 100 distinct states" in r.message and "raise --max-states" in r.message
    assert r.distinct > 100  # the chunk that passed the limit is kept whole
    # A real program: its run costs what the graph says, and no less than the optimum
    # over everything (a part of the graph can only be worse).
    model = shipped("planar")
    assert math.isclose(r.learned_cost, r.exact_cost, rel_tol=1e-12)
    assert math.isclose(simulate(model, r.program).cost, r.cost, rel_tol=1e-12)
    assert learn(model, 3, "dp").exact_cost <= r.exact_cost + 1e-12


def test_explore_alone_still_raises_the_state_limit():
    from mdl.learn.explorer import Explorer, StateLimit, explore

    model = shipped("planar")
    ex = Explorer(model, max_states=100)
    with pytest.raises(StateLimit) as err:
        explore(ex, 3)
    assert err.value.exit_code == mdl.ExitCode.RUNTIME and err.value.reached > 100


def test_update_budget_runs_out():
    model = variant("maze", "learn { updates: 100 }")
    r = learn(model, 40, "q", 0)
    assert r.status == "incomplete" and not r.converged
    assert r.updates == 100  # the budget is not overrun by a whole round of draws
    assert "update budget of 100 ran out" in r.message
    assert r.exact_cost == 19 and not r.optimal  # the best program so far, and the verdict


@pytest.mark.slow
@pytest.mark.parametrize("name, N", [("planar", 6), ("unicycle", 4)])  # exact affine modes; Runge-Kutta ones
def test_worker_processes_give_the_same_result(name, N):
    # learn.workers: 2 (frontiers past the pool's threshold): spawned workers, each
    # compiling the model again and running the core on one thread, give the same graph
    # and program as one process (the core's rows do not depend on their batch).  A
    # forked pool used to die here, when the core ran on numba's OpenMP threads; the
    # workers are still spawned (explorer.Explorer._workers).
    path = PROGRAMS / f"{name}.mdl"
    text = path.read_text()
    one = learn(mdl.check(text, file=str(path)), horizon=N)
    two = learn(mdl.check(text.replace("learn {", "learn { workers: 2", 1), file=str(path)), horizon=N)
    assert two.program == one.program or [m.key for m in two.program] == [m.key for m in one.program]
    assert (two.states, two.distinct, two.cost) == (one.states, one.distinct, one.cost)


def test_a_pool_that_breaks_leaves_the_work_to_this_process(monkeypatch, caplog):
    from concurrent.futures.process import BrokenProcessPool

    from mdl.learn import explorer

    class Breaking:
        """A pool whose workers return the first part of a chunk, then die."""

        def expand(self, parts, budget=None):
            parts = list(parts)
            yield explorer.expand_chunk(self.system, parts[0], tuple(range(self.A)), self.sim)
            raise BrokenProcessPool("a worker was killed")

        def close(self):
            pass

    def workers(self, pairs):
        if self._pool is None and not getattr(self, "_broke", False):
            self._broke = True
            pool = Breaking()
            pool.system, pool.A, pool.sim = self.system, self.A, self.sim
            self._pool, self._nworkers = pool, 2
        return self._pool

    model = shipped("planar")
    one = learn(model, 4, "dp", 0)
    monkeypatch.setattr(explorer.Explorer, "_workers", workers)
    # The command line's notice handler stops propagation (a CLI test may have run first).
    monkeypatch.setattr(logging.getLogger("mdl"), "propagate", True)
    with caplog.at_level("WARNING", logger="mdl"):
        two = learn(model, 4, "dp", 0)
    assert "the worker processes stopped (a worker was killed)" in caplog.text
    assert (two.states, two.distinct, two.pairs, two.cost) == (one.states, one.distinct, one.pairs, one.cost)
    assert [m.key for m in two.program] == [m.key for m in one.program]


@pytest.mark.slow
def test_a_cluster_gets_every_batch_of_every_frontier():
    # A stand-in for cluster.RayFarm that expands here and counts: every chunk of a large
    # frontier goes to the cluster (once only the first chunk of each frontier did), and
    # the graph is that of one process.
    from mdl.learn import explorer

    class Counting:
        workers, pairs = 2, 0

        def __init__(self, ex_model):
            self.model = ex_model

        def expand(self, parts):
            for X in parts:
                self.pairs += X.shape[0] * len(self.model.modes)
                yield explorer.expand_chunk(system, X, tuple(range(len(self.model.modes))), self.model.simulate)

        def close(self):
            pass

    model = shipped("planar")
    alone = explorer.Explorer(model)
    explorer.explore(alone, 7)
    system = alone.system
    farm = Counting(model)
    spread = explorer.Explorer(model, system, farm=farm)
    explorer.explore(spread, 7)
    assert max(alone.stats.per_depth[:-1]) > 2 * explorer.CHUNK // len(model.modes)  # frontiers of 3+ chunks
    assert farm.pairs == spread.stats.integrated == alone.stats.integrated
    assert np.array_equal(spread.table.next[: alone.size], alone.table.next[: alone.size])


def test_the_transition_table_grows_in_place_or_copies_a_column_referred_to(monkeypatch):
    from mdl.learn import table as tables

    copies = []
    grown = tables.grown
    monkeypatch.setattr(tables, "grown", lambda a, *args: copies.append(a.shape) or grown(a, *args))
    table = TransitionTable(3, capacity=16)
    table.clear(slice(0, 16))

    def rows(k, tau):
        return dict(tau=np.full((k, 3), tau), cost=np.zeros((k, 3)), cause=np.zeros((k, 3), np.int8),
                    rate=np.ones((k, 3)))

    table.store(np.arange(16), np.arange(48).reshape(16, 3), **rows(16, 0.5))
    view = table.next[:4]  # a view: its column cannot be resized in place
    table.reserve(100)
    assert copies == [(16, 3), (16,)] and np.all(view == np.arange(12).reshape(4, 3))  # copied, both
    assert table.next.shape[0] >= 100 and table.row.shape[0] >= 100
    assert np.array_equal(table.next[:16], np.arange(48).reshape(16, 3))
    table.clear(slice(16, 100))
    assert np.all(table.next[16:100] == table.FILL[0][2]) and np.all(table.row[16:100] == -1)
    every = np.arange(100)
    assert np.all(np.isnan(table.column("rate", every)[16:])) and np.all(table.column("tau", every)[16:] == 0)
    table.store(np.arange(16, 40), np.zeros((24, 3), dtype=np.int64), **rows(24, 2.0))  # 16 rows grow to 40
    assert len(copies) == 2 and table.tau.shape[0] >= 40  # in place: nothing refers to it
    assert table.rows == 40 and np.all(table.column("tau", every[:16]) == 0.5)
    assert np.all(table.column("tau", every[16:40]) == 2.0) and table.at("tau", 20, 1) == 2.0

# ---- ties: of the optimal programs, the one with the fewest modes ----------------------------


@pytest.mark.parametrize("method", ["dp", pytest.param("q", marks=pytest.mark.slow)])  # q: about 10 s
def test_a_longer_horizon_adds_no_mode_that_changes_nothing(method):
    """At N = 8 the planar optimum is the N = 7 one: a no-op (k1, xi1[1]) (k1, xi1[1]) tied
    with it to the last bit and came first in mode order, so N = 8 printed 8 modes. Of the
    programs whose costs agree, the one with the fewest modes."""
    p = mdl.load(PROGRAMS / "planar.mdl")
    seven = p.learn(horizon=7, method="dp")
    eight = p.learn(horizon=8, method=method)
    assert eight.optimal and eight.cost == seven.cost
    assert [m.key for m in eight.program] == [m.key for m in seven.program]
    assert not any(s.cause == "noop" for s in eight.trace.segments)


def test_costs_within_the_tie_tolerance_take_the_fewest_modes():
    """Two routes to the same cost up to rounding (1e-12 apart, within dp.TIE): the
    shorter string wins, though the longer one is first in mode order and a hair cheaper."""
    text = """
system continuous { state x = 0  input u  flow x' = u }
law go: u = 1
interrupt at[j in 1..2]: t >= j * 0.5
interrupt far: t >= 1 - 1e-12
modes (go, at[1]), (go, far)
cost { terminal: (x - 1)^2 }
learn { horizon: 2 }
"""
    p = mdl.load(text)
    r = p.learn(method="dp")
    two = p.run("(go, at[1]) (go, at[1])")
    assert two.cost < r.cost  # (the two-mode string is the exact optimum by 1e-24)
    assert [m.key for m in r.program] == ["(go, far)"] and r.optimal


@pytest.mark.parametrize("method", ["dp", "q"])
def test_ties_do_not_add_up_to_a_worse_program(method):
    """Each mode of (a) costs 1.9e-9 more than (b)'s, within the tie of one node's value,
    but three of them pass the tie of the program's: the program read is the optimum."""
    p = mdl.load("""
system discrete { state x = [0, 0]  input u[2]  next x = x + u }
law a: u = [1, 0]
law b: u = [0, 1]
interrupt once: steps >= 1
modes (a, once), (b, once)
cost { running: 1 + 1.9e-9 * u[1]  terminal: 0 }
learn { horizon: 3  exactly: true }
""")
    r = p.learn(method=method)
    assert r.optimal and r.cost == 3.0 and [m.key for m in r.program] == ["(b, once)"] * 3
