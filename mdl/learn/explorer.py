"""The Lebesgue-sampled state machine: states reachable with at most N modes.

States are merged by a hash grid in the coordinates phi(x) = sign(x) log(1 + |x|), whose
cells are ``merge_tol`` wide: that is an absolute tolerance near zero and a relative one
for large states (they grow past 1e30 under unstable modes).  Each distinct state is
expanded once per mode and the transition cached with its duration, cost and cause; the
graph of (state, depth) nodes is layered, so the horizon is never lost by merging.
"""

from __future__ import annotations

import logging
import os
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field

import numpy as np

from ..base.compiled import njit
from ..base.errors import MdlError, MdlRuntimeError
from ..model.ir import Model
from ..sim.run_mode import CAUSES, NOOP, TIME_LIMIT
from ..base.stopping import Budget
from .table import CHI, UNKNOWN, StateIndex, TransitionTable, grown
from .expand import Expansion, Processes, expand_chunk
from .product import build, shape
from .table_limits import MemoryLimit, NodeLimit, StateLimit
from ..sim.compile.compiled_system import CompiledSystem

log = logging.getLogger("mdl")
CHUNK = 1 << 16  # (state, mode) pairs per batched call of exact affine modes
# Runge-Kutta pairs cost ~10x more: smaller calls keep each well under a second, so that a
# stop (Ctrl-C, --time-limit) is honoured promptly; the size depends on the problem only,
# never on timing, so that runs stay byte-for-byte reproducible.
CHUNK_RK = 1 << 12
PARALLEL_MIN = 20_000  # pairs in one ensure() before worker processes are worth their start

@dataclass
class Stats:
    per_depth: list[int] = field(default_factory=list)  # (x, k) nodes per depth
    merges: int = 0  # transitions whose end state merged with a known one
    noops: int = 0
    chi: int = 0  # transitions into chi-infinity
    chi_causes: dict[str, int] = field(default_factory=dict)
    integrated: int = 0  # transitions integrated
    pruned: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    # Model time (steps, in a discrete system) of the integrated transitions, and of those
    # that ended in chi-infinity by the time limit: what a time limit costs learning.
    time_integrated: float = 0.0
    time_limited: float = 0.0

    def count(self, cause: np.ndarray, merged: int, tau: np.ndarray) -> None:
        """A batch of integrated transitions: their causes and durations, and how many of
        their end states merged with a state known before."""
        spent = np.where(np.isfinite(tau), tau, 0.0)
        self.time_integrated += float(spent.sum())
        self.time_limited += float(spent[cause == TIME_LIMIT].sum())
        self.integrated += int(cause.size)
        self.noops += int((cause == NOOP).sum())
        bad = cause[cause > NOOP]
        self.chi += int(bad.size)
        for c in np.unique(bad):
            self.chi_causes[CAUSES[c]] = self.chi_causes.get(CAUSES[c], 0) + int((bad == c).sum())
        self.merges += merged


class Explorer:
    """The growing state machine shared by breadth-first exploration and Q-learning."""

    def __init__(self, model: Model, system: CompiledSystem | None = None, max_states: int | None = None,
                 farm=None):
        self.model = model
        self.system = system or CompiledSystem(model)
        self.A = len(model.modes)
        if self.A == 0:
            # A problem without modes is bad input (exit 1), not a runtime failure.
            raise MdlError("the problem declares no modes to learn from ('modes ...' or 'mode name = ...')")
        self.sim = model.simulate
        # A node's vector: the state, or the states from every start of a start set
        # (learn/product.py), whose machine the explorer sees as a system of that width.
        width, root = shape(model, self.system)
        self.index = StateIndex(width, model.learn.merge_tol)
        self.table = TransitionTable(self.A)
        self.max_states = max_states or model.learn.max_states
        self.stats = Stats()
        self._terminal = np.empty(1024)  # by state id, with room to grow (see terminal, goal)
        self._goal = np.empty(1024, dtype=bool)
        self._known = 0  # states whose terminal cost and goal flag are set
        self._pool: Processes | None = None
        self._active = None  # where the frontier being expanded runs: _workers' choice
        self.farm = farm  # where frontiers are expanded when not here: cluster.RayFarm
        self.layers: list[np.ndarray] = []  # explore()'s finished layers
        self.frontier: np.ndarray | None = None  # the frontier it is expanding
        ids, _ = self.index.insert(root[None, :])
        self.root = int(ids[0])
        self._grow()

    @classmethod
    def assembled(cls, model: Model, system: CompiledSystem, size: int, max_states: int, stats: Stats) -> "Explorer":
        """An explorer of ``size`` states whose graph was built elsewhere (a cluster's
        shards, learn/shards.py): its table has room for them, unexpanded; ``fill``
        then gives the states."""
        ex = cls(model, system, max_states)
        ex.table.reserve(size)
        ex.table.clear(slice(0, size))
        ex.stats = stats
        return ex

    def fill(self, xs: np.ndarray, keys: np.ndarray, terminal: np.ndarray, goal: np.ndarray) -> None:
        """The states of an ``assembled`` explorer by id, with their cells, terminal costs
        and goal flags (the root, id 0, is already there)."""
        self.index = StateIndex(xs.shape[1], self.model.learn.merge_tol, max(1024, xs.shape[0]))
        _ids, fresh = self.index.cells.insert(np.ascontiguousarray(keys))
        if fresh.size != xs.shape[0]:
            raise MdlRuntimeError("the cluster's shards gave two states of one cell")
        self.index._append(xs)
        self._terminal, self._goal, self._known = terminal, goal, terminal.size

    @property
    def size(self) -> int:
        return self.index.size

    @property
    def terminal(self) -> np.ndarray:
        """The terminal cost of each state (inf where it is not finite)."""
        return self._terminal[: self._known]

    @property
    def goal(self) -> np.ndarray:
        """Whether each state lies on the goal."""
        return self._goal[: self._known]

    def _grow(self) -> None:
        S = self.index.size
        self.table.reserve(S)
        old = self._known
        if S > old:
            self.table.clear(slice(old, S))
            X = self.index.xs[old:S]
            with np.errstate(all="ignore"):
                term = self.system.terminal_cost(X)
                goal = self.system.at_goal(X)
            if S > self._terminal.size:  # doubling: joining per chunk copied every state per chunk
                self._terminal, self._goal = grown(self._terminal, 2 * S), grown(self._goal, 2 * S)
            self._terminal[old:S] = np.where(np.isfinite(term), term, np.inf)
            self._goal[old:S] = goal
            self._known = S

    def ensure(self, xids: np.ndarray, progress=None, budget: Budget | None = None) -> None:
        """Integrate every mode from the given distinct states that has not been yet.

        ``progress(done, total)`` after each chunk: states expanded so far of those to do.

        ``budget`` is checked before each chunk and watched inside its modes; a stop raises
        ``Stopped`` with every finished chunk stored, so the graph explored so far stays
        consistent.
        """
        xids = _sorted_unique(xids, self.size)
        todo = xids[(self.table.next[xids] == UNKNOWN).any(axis=1)]
        affine = all(cm.affine is not None for cm in self.system.modes)
        step = max(1, (CHUNK if affine else CHUNK_RK) // self.A)
        chunks = [todo[i:i + step] for i in range(0, todo.size, step)]
        self._active = self._workers(todo.size * self.A)
        done = 0
        if progress is not None:
            progress(0, todo.size)  # a depth begins
        for chunk in chunks:  # a chunk at a time, so that a stop waits for one chunk only
            if budget is not None:
                budget.check(self._reserve())
            t0 = time.perf_counter()
            for part, exp in self._expansions(chunk, budget):
                self._store(part, exp)
                done += part.size
                if progress is not None:
                    progress(done, todo.size)
            self._last_chunk = time.perf_counter() - t0

    def _expansions(self, chunk: np.ndarray, budget: Budget | None = None):
        """(rows, Expansion) of a chunk: split between the workers in use, or here.

        Each row's result does not depend on the other rows of its batch, so splitting a
        frontier between processes changes nothing but the time. A pool that breaks (a
        worker that cannot start, e.g. from a script on stdin, or is killed) leaves the
        rest of the work to this process, with a notice.
        """
        pool = self._active
        if pool is not None:
            parts = [c for c in np.array_split(chunk, self._nworkers) if c.size]
            finished = 0
            try:
                xs = [self.index.xs[c] for c in parts]
                for part, exp in zip(parts, pool.expand(xs) if pool is self.farm else pool.expand(xs, budget)):
                    if exp is None:  # a worker stopped by the time limit
                        budget.check()
                    yield part, exp
                    finished += 1
                return
            except BrokenProcessPool as err:
                log.warning("the worker processes stopped (%s); the exploration goes on in this process",
                            err or type(err).__name__)
                self.close()
                self._active = None  # the rest of this frontier here too
                chunk = np.concatenate(parts[finished:])
        yield chunk, expand_chunk(self.system, self.index.xs[chunk], tuple(range(self.A)), self.sim, budget)

    # Seconds of exact DP per (node, mode) pair, measured here: what stopping must leave
    # for the wrap-up after exploration stops, so that --time-limit is kept.
    DP_SECONDS_PER_PAIR = 2e-8

    def _reserve(self) -> float:
        """Time to keep before a deadline: the next chunk (as long as the last) and the DP."""
        nodes = sum(int(d.size) for d in self.layers) + (0 if self.frontier is None else int(self.frontier.size))
        return getattr(self, "_last_chunk", 0.0) + self.DP_SECONDS_PER_PAIR * nodes * self.A + 0.05

    def _workers(self, pairs: int):
        """Where a frontier's batches run: the cluster (``farm``, whatever the size), a pool
        of worker processes for large frontiers (``learn.workers``), or None (here).

        Processes are started by ``spawn``: a process that has run the compiled core has
        threads (sim/core/threads.py, numba's and LLVM's state), and forking a process with
        threads is not safe.  Each worker compiles the model again from its pickled
        checked form and runs the core on one thread.
        """
        if self.farm is not None:
            self._nworkers = self.farm.workers
            return self.farm
        self._nworkers = min(os.cpu_count() or 1, self.model.learn.workers or os.cpu_count() or 1)
        if self._nworkers < 2 or pairs < PARALLEL_MIN:
            return None
        if self._pool is None:
            self._pool = Processes(self._nworkers, self.model, self.sim, build)
        return self._pool

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def _store(self, chunk: np.ndarray, exp: Expansion) -> None:
        ok = exp.cause <= NOOP
        t0 = time.perf_counter()
        nxt, added = self.index.merge(exp.x, ok, CHI)
        self.stats.seconds["merge"] = self.stats.seconds.get("merge", 0.0) + time.perf_counter() - t0
        if added:
            self._grow()
        self.table.store(chunk, nxt, tau=exp.tau, cost=np.where(ok, exp.cost, np.inf), cause=exp.cause,
                         rate=exp.rate)
        self.stats.count(exp.cause, int(ok.sum()) - added, exp.tau)
        # Raised after the chunk is stored: the graph so far stays whole for a partial answer.
        if self.index.size > self.max_states:
            raise StateLimit(self.max_states, self.index.size)


def _sorted_unique(ids: np.ndarray, size: int) -> np.ndarray:
    """np.unique of the state ids among ``ids`` (negative ones, chi-infinity and unknown,
    dropped), by a mark per state: O(ids + states) where a sort of millions is not."""
    if ids.size and np.all(ids[1:] > ids[:-1]) and ids[0] >= 0:
        return ids.astype(np.int64, copy=False)  # a layer already: sorted, unique
    seen = np.zeros(size, dtype=bool)
    seen[ids[ids >= 0]] = True
    return np.flatnonzero(seen)


@njit(nogil=True)
def _reached_marks(nxt, frontier, seen) -> int:
    count = 0
    for x in frontier:
        for a in range(nxt.shape[1]):
            y = nxt[x, a]
            if y >= 0 and not seen[y]:
                seen[y] = True
                count += 1
    return count


@njit(nogil=True)
def _collect(seen, count):
    out = np.empty(count, dtype=np.int64)
    k = 0
    for y in range(seen.size):
        if seen[y]:
            out[k] = y
            k += 1
    return out


def _reached(nxt: np.ndarray, frontier: np.ndarray, size: int) -> np.ndarray:
    """The states that the frontier's transitions reach (chi-infinity and unknown left
    out), sorted: the next layer, in one compiled pass over the frontier's rows of the
    table, where a gather of them and a numpy unique made two copies of every pair."""
    seen = np.zeros(size, dtype=np.bool_)
    return _collect(seen, _reached_marks(nxt, np.ascontiguousarray(frontier, dtype=np.int64), seen))


@dataclass(frozen=True)
class Layers:
    """The layered graph: distinct-state ids present at each depth 0..N."""

    depth: tuple[np.ndarray, ...]

    @property
    def nodes(self) -> int:
        return sum(int(d.size) for d in self.depth)


def explore(ex: Explorer, horizon: int, progress=None, prune=None, budget: Budget | None = None) -> Layers:
    """Breadth-first: expand each whole frontier by all modes in batched calls.

    ``progress(done, total, depth)`` after each batch: frontier states expanded at the
    depth being built (1 to ``horizon``).

    ``prune`` (optional) maps (depth, xids of the whole layer, ends) to a keep-mask, for
    bound pruning; ``ends`` marks the goal nodes, which end their program.  The layers
    finished so far are kept in ``ex.layers``, for ``partial_layers`` after a stop.
    """
    t0 = time.perf_counter()
    layers = ex.layers = [np.array([ex.root], dtype=np.int64)]
    for k in range(horizon):
        layer = layers[-1]
        ends = ex.goal[layer] if k > 0 else np.zeros(layer.size, dtype=bool)  # a goal ends the program
        keep = ~ends
        if prune is not None and layer.size:
            # The pruner sees the goal nodes too: a program that ends on the goal is the
            # best upper bound there is (filtering them out first left the mazes unpruned).
            bound = prune(k, layer, ends)
            ex.stats.pruned += int((keep & ~bound).sum())
            keep &= bound
        frontier = layer[keep]
        ex.frontier = frontier
        tick = None if progress is None else (lambda done, total, depth=k + 1: progress(done, total, depth))
        try:
            ex.ensure(frontier, tick, budget)
        except MemoryLimit as err:
            # Say what the layer being built would need at most: every pair a new state.
            most = ex.table.nbytes(ex.size + frontier.size * ex.A, ex.table.rows + frontier.size)
            raise MemoryLimit(f"{err.what}, at depth {k + 1} of {horizon} (whose {frontier.size} states and "
                              f"{ex.A} modes could need up to {most / 2**30:.2f} GiB),", err.reached) from None
        layers.append(_reached(ex.table.next, frontier, ex.size))
        ex.frontier = None
        nodes = sum(int(d.size) for d in layers)
        if nodes > 2 * ex.max_states:
            raise NodeLimit(2 * ex.max_states, nodes, k + 1)
    ex.stats.per_depth = [int(d.size) for d in layers]
    ex.stats.seconds["explore"] = ex.stats.seconds.get("explore", 0.0) + time.perf_counter() - t0
    return Layers(tuple(layers))


def partial_layers(ex: Explorer) -> Layers:
    """The layers of an exploration that stopped early: those finished, then the states
    reached so far from the frontier it was expanding (unexpanded pairs lead nowhere)."""
    layers = list(ex.layers) or [np.array([ex.root], dtype=np.int64)]
    frontier = ex.frontier
    if frontier is not None and frontier.size:
        nxt = ex.table.next[frontier].ravel()
        reached = np.unique(nxt[nxt >= 0])
        if reached.size:
            layers.append(reached)
    ex.stats.per_depth = [int(d.size) for d in layers]
    return Layers(tuple(layers))
