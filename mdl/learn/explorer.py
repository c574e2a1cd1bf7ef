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
from dataclasses import dataclass

import numpy as np

from ..base.errors import MdlError, MdlRuntimeError
from ..base.stopping import Budget
from ..model.ir import Model
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_mode import NOOP
from .calls import call
from .expand import Expansion, Processes, expand_chunk, pair_bytes
from .product import build, shape
from .stats import Stats  # (learn modules import it from here too)
from .table import CHI, StateIndex, TransitionTable, grown
from .table_limits import Ledger, MemoryLimit, NodeLimit, StateLimit, batch_rows, size_text

log = logging.getLogger("mdl")
CHUNK = 1 << 16  # (state, mode) pairs per batched call of exact affine modes
# Runge-Kutta pairs cost ~10x more: smaller calls keep each well under a second, so that a
# stop (Ctrl-C, --time-limit) is honoured promptly; the size depends on the problem only,
# never on timing, so that runs stay byte-for-byte reproducible.
CHUNK_RK = 1 << 12
PARALLEL_MIN = 20_000  # pairs in one ensure() before worker processes are worth their start


class Explorer:
    """The growing state machine shared by breadth-first exploration and Q-learning."""

    def __init__(self, model: Model, system: CompiledSystem | None = None, max_states: int | None = None,
                 farm=None):
        self.model = model
        self.system = CompiledSystem.of(model, system)
        self.A = len(model.modes)
        if self.A == 0:
            # A problem without modes is bad input (exit 1), not a runtime failure.
            raise MdlError("the problem declares no modes to learn from ('modes ...' or 'mode name = ...')")
        self.sim = model.simulate
        # A node's vector: the state, or the states from every start of a start set
        # (learn/product.py), whose machine the explorer sees as a system of that width.
        width, root = shape(model, self.system)
        self.ledger = Ledger()  # the bytes of every table below, against MDL_MAX_TABLE_BYTES together
        self.index = StateIndex(width, model.learn.merge_tol, ledger=self.ledger)
        self.table = TransitionTable(self.A, ledger=self.ledger)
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
        self.index = StateIndex(xs.shape[1], self.model.learn.merge_tol, max(1024, xs.shape[0]), self.ledger)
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
                rows = self.ledger.rows("terminal", f"the terminal costs of {S} states", S, 2 * S, lambda k: 9 * k)
                self._terminal, self._goal = grown(self._terminal, rows), grown(self._goal, rows)
                self.ledger.hold("terminal", 9 * rows)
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
        todo = self.table.unexpanded(xids)
        affine = all(cm.affine is not None for cm in self.system.modes)
        # Pairs a chunk: fixed by the problem (never by timing), and within a batch's memory.
        self._pairs = batch_rows(pair_bytes(self.index.n), CHUNK if affine else CHUNK_RK)
        step = max(1, self._pairs // self.A)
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
        yield from self._here(chunk, budget)

    def _here(self, chunk: np.ndarray, budget: Budget | None):
        """(rows, Expansion) of a chunk expanded in this process, the budget looked at
        before each mode and inside them, the time of the next chunk and the wrap-up kept
        back. A state whose modes alone pass a batch's memory (10^4 modes of a
        large state) is expanded a slice of modes at a time, each slice merged in turn: the
        order of one pass. (A stop between its slices leaves the states its first slices
        found in the index, reached by no transition.)"""
        X = self.index.xs[chunk]
        watch = None if budget is None else budget.reserving(self._reserve())
        if chunk.size > 1 or self.A <= self._pairs:
            yield chunk, expand_chunk(self.system, X, tuple(range(self.A)), self.sim, watch)
            return
        parts, nxt, added = [], np.empty((1, self.A), dtype=np.int32), 0
        for a in range(0, self.A, self._pairs):
            part = expand_chunk(self.system, X, tuple(range(a, min(a + self._pairs, self.A))), self.sim, watch)
            nxt[:, a:a + self._pairs], new = self._merged(part)
            added += new
            parts.append(part)
        whole = Expansion(np.empty((1, 0, self.index.n)), *(np.concatenate([getattr(p, name) for p in parts], axis=1)
                                                            for name in ("tau", "cost", "cause", "rate")))
        yield chunk, (whole, nxt, added)

    # Seconds of exact DP per (node, mode) pair, measured here: what stopping must leave
    # for the wrap-up after exploration stops, so that --time-limit is kept.
    DP_SECONDS_PER_PAIR = 6e-8  # the values and the counts of ties (dp.counts): two passes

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

    def _merged(self, exp: Expansion) -> tuple[np.ndarray, int]:
        """The ids of the end states of an expansion (merged into the index), and how many are new."""
        t0 = time.perf_counter()
        nxt, added = self.index.merge(exp.x, exp.cause <= NOOP, CHI)
        self.stats.seconds["merge"] = self.stats.seconds.get("merge", 0.0) + time.perf_counter() - t0
        if added:
            self._grow()
        return nxt, added

    def _store(self, chunk: np.ndarray, exp) -> None:
        """A chunk's expansion merged and stored: an Expansion, or one merged already in
        slices (``_here``: the Expansion without its end states, their ids, the number new)."""
        self._merging = chunk.size  # (what a memory stop's estimate counts as expanded)
        exp, nxt, added = exp if isinstance(exp, tuple) else (exp, *self._merged(exp))
        ok = exp.cause <= NOOP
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


def _reached(nxt: np.ndarray, frontier: np.ndarray, size: int) -> np.ndarray:
    """The states that the frontier's transitions reach (chi-infinity and unknown left
    out), sorted: the next layer, in one compiled pass over the frontier's rows of the
    table, where a gather of them and a numpy unique made two copies of every pair."""
    seen = np.zeros(size, dtype=np.bool_)
    call("reached_marks", nxt, np.ascontiguousarray(frontier, dtype=np.int64), seen)
    return np.flatnonzero(seen)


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
        before = (ex.size, ex.table.rows)
        try:
            ex.ensure(frontier, tick, budget)
        except MemoryLimit as err:
            raise MemoryLimit(f"{err.what}, at depth {k + 1} of {horizon} (whose {frontier.size} states and {ex.A} "
                              f"modes need about {size_text(_layer_need(ex, frontier, *before))} of tables at "
                              "the rate of new states so far),", err.reached) from None
        layers.append(_reached(ex.table.next, frontier, ex.size))
        ex.frontier = None
        nodes = sum(int(d.size) for d in layers)
        if nodes > 2 * ex.max_states:
            raise NodeLimit(2 * ex.max_states, nodes, k + 1)
    ex.stats.per_depth = [int(d.size) for d in layers]
    ex.stats.seconds["explore"] = ex.stats.seconds.get("explore", 0.0) + time.perf_counter() - t0
    return Layers(tuple(layers))


def _layer_need(ex: Explorer, frontier: np.ndarray, size: int, rows: int) -> int:
    """The bytes of tables a layer takes when it is built whole, from what it did since
    the explorer had ``size`` states and ``rows`` expanded: the tables now, a row of
    transitions for each state of the frontier not stored yet, a row of successors for
    each new state without one, and the states still to merge making new states at the
    rate so far (each a row of successors, its state, its cell and terminal cost)."""
    left = ex.table.unexpanded(frontier).size
    merging = min(left, getattr(ex, "_merging", 0))  # (the chunk that stopped was merged, not stored)
    rate = (ex.size - size) / max(1, ex.table.rows - rows + merging)
    per_state = ex.A * 4 + 4 + 16 * ex.index.n + 8 + 9
    unplaced = max(0, ex.size - ex.table.next.shape[0]) * (ex.A * 4 + 4)
    return int(ex.ledger.total + left * ex.A * TransitionTable.ROW_BYTES + unplaced
               + rate * (left - merging) * per_state)


def partial_layers(ex: Explorer) -> Layers:
    """The layers of an exploration that stopped early: those finished, then the states
    reached so far from the frontier it was expanding (unexpanded pairs lead nowhere)."""
    layers = list(ex.layers) or [np.array([ex.root], dtype=np.int64)]
    frontier = ex.frontier
    if frontier is not None and frontier.size:
        reached = _reached(ex.table.next, frontier, ex.size)  # a pass over the rows, not a copy of them
        if reached.size:
            layers.append(reached)
    ex.stats.per_depth = [int(d.size) for d in layers]
    return Layers(tuple(layers))
