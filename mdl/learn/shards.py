"""Exploration and exact DP with the states owned by shards on a Ray cluster.

Each state belongs to the shard that the hash of its merge cell names (``cells.owners``),
and lives there: its state vector, cell, terminal cost, goal flag, transitions and values.
A layer of the exploration is five rounds of Ray tasks, one task per shard:

1. *expand*: every mode from the states first reached at the last layer (batches of
   thousands of pairs); each end state is routed to the shard of its cell;
2. *merge*: each shard merges what reaches it into its own cells, in the order of the
   arrivals' keys (the id of the state they came from, then the mode): a cell's state is
   its first arrival in that order, as in one process;
3. the driver numbers the new states: their keys (8 bytes each) are all it sees of them,
   and a new state's id is the rank of its key, so the ids are those of a run in one
   process;
4. *settle*: each shard keeps its new states and answers every arrival with the id and
   place of its state; *rows*: each expanding shard stores its transitions;
5. *present*: each shard sends every shard the states of its own that the layer reaches.

Exact DP sweeps the layers backwards over the same shards: each shard sends the values of
the states others reach (the requests are the presence lists of step 5), and each shard
computes the values of its nodes by the rules of ``dp`` (``q_values``, ``node_values``).
The program is read off by the driver from the root, a few rows at a time.

Every task is a pure function of its arguments (objects in the cluster's store, owned by
this process): a worker lost mid-layer is run again by Ray (``max_retries``), and an object
lost with its node is rebuilt from its lineage, so no state is lost or doubled. When the
graph fits this machine it is gathered, as the ``Explorer`` of one process would hold it,
for Q-learning, graph export and the report; when it does not, exact DP answers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..base.limits import limit
from ..base.stopping import Budget, Stop
from . import shard_tasks
from .cells import cells, owners
from .cluster import RETRIES, connect, gathered, shipped
from .dp import q_values, walk
from .explorer import Explorer, Layers, Stats, TransitionTable
from .found import path_cost
from .product import shape
from .shard_tasks import TASKS, by_local, new_fresh
from .table import UNKNOWN
from .table_limits import StateLimit

# -- the driver -----------------------------------------------------------------------


@dataclass
class Shard:
    """What the driver holds of one shard: references to its pieces in the store."""

    fresh: list = field(default_factory=list)  # a Fresh per layer
    rows: list = field(default_factory=list)  # a Rows per layer whose states were expanded
    layers: list = field(default_factory=list)  # local ids at each depth
    presence: list = field(default_factory=list)  # per depth k: this shard's requests of each shard at k + 1
    V: list = field(default_factory=list)


@dataclass(frozen=True)
class ShardedResult:
    """Exact DP on the sharded graph: the optimum and its program."""

    value: float
    program: tuple[int, ...]


class ShardedExplorer:
    """The layered machine of ``explore`` with its states on the shards of a Ray cluster.

    ``tasks`` replaces task functions by name (tests: a task that kills its worker).
    """

    def __init__(self, model, system, address: str | None = None, max_states: int | None = None,
                 tasks: dict | None = None, budget: Budget | None = None):
        self.model = model
        self.system = system
        self.A = len(model.modes)
        ray = self._ray = connect(address, budget)
        self.parts = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.max_states = max_states or model.learn.max_states
        self._digest, self._model = shipped(ray, model, model.simulate)
        chosen = {**{name: getattr(shard_tasks, f"{name}_task") for name in TASKS}, **(tasks or {})}
        self._t = {name: ray.remote(max_retries=RETRIES, retry_exceptions=False)(fn) for name, fn in chosen.items()}
        self.shards = [Shard() for _ in range(self.parts)]
        self._budget = None
        self.stats = Stats()
        self.size = 1
        self.per_depth: list[int] = []
        x0 = shape(model, system)[1][None, :]
        c0 = cells(x0, model.learn.merge_tol)
        self.root_shard = int(owners(c0, self.parts)[0])
        root = new_fresh(system, x0, c0, np.zeros(1, dtype=np.int64))
        empty = new_fresh(system, np.empty((0, x0.shape[1])), np.empty((0, x0.shape[1]), dtype=np.int64),
                       np.zeros(0, dtype=np.int64))
        for p, sh in enumerate(self.shards):
            sh.fresh.append(ray.put(root if p == self.root_shard else empty))
            sh.layers.append(ray.put(np.zeros(1 if p == self.root_shard else 0, dtype=np.int64)))

    def _get(self, refs):
        """ray.get, with Ray's failures (past the retries) said as a ClusterFault; while a
        budget is set (exploration), a stop it calls for (Ctrl-C, the time limit) ends the
        wait: the layer being built is dropped, the tasks left to finish on their own."""
        return gathered(self._ray, refs, self._budget)

    def explore(self, horizon: int, progress=None, budget: Budget | None = None):
        """Build layers 1..horizon; returns the StateLimit or Stopped that ended it early, or None."""
        t0 = time.perf_counter()
        self.per_depth = [1]
        self._budget = budget
        try:
            for k in range(horizon):
                if budget is not None:
                    budget.check()
                self._layer(k)
                if progress is not None:
                    progress(k + 1, self.size, self.stats.integrated)
                if self.size > self.max_states:
                    raise StateLimit(self.max_states, self.size)
        except Stop as err:
            return err
        finally:
            self._budget = None
            self.stats.per_depth = list(self.per_depth)
            self.stats.seconds["explore"] = time.perf_counter() - t0
        return None

    def _layer(self, k: int) -> None:
        """Build layer k + 1 (the module's five rounds); the shards' lists take its pieces
        only once it is whole, so a failure leaves the layers before it as they were."""
        P, A, t, n = self.parts, self.A, self._t, shape(self.model, self.system)[0]
        sh_ = self.shards
        # 1. expand the states first reached at the last layer; route their ends
        out = [t["expand"].options(num_returns=P + 1).remote(self._digest, self._model, P, k, sh.fresh[-1])
               for sh in sh_]
        # 2. merge at the owners
        merged, keys = zip(*(t["merge"].options(num_returns=2).remote(
            n, len(sh.fresh), *sh.fresh, *(out[p][1 + q] for p in range(P))) for q, sh in enumerate(sh_)))
        # 3. ids in the order of the keys, as one process gives them
        keys = self._get(list(keys))
        every = np.sort(np.concatenate(keys))
        gids = [self.size + np.searchsorted(every, kq) for kq in keys]
        # 4. the new states at their owners; the transitions at the expanding shards
        answers = [t["settle"].options(num_returns=P + 1).remote(
            self._digest, self._model, merged[q], gids[q], *sh.fresh) for q, sh in enumerate(sh_)]
        rows = [t["rows"].remote(A, out[p][0], *(answers[q][1 + p] for q in range(P))) for p in range(P)]
        # 5. the next layer: what each shard's frontier reaches
        present = [t["present"].options(num_returns=P).remote(
            P, k, sh.layers[k], len(sh.rows) + 1, *sh.fresh, *sh.rows, rows[p]) for p, sh in enumerate(sh_)]
        present = [[present[p][q] if P > 1 else present[p] for q in range(P)] for p in range(P)]
        layer = [t["union"].remote(*(present[p][q] for p in range(P))) for q in range(P)]
        size = sum(int(s.size) for s in self._get(layer))
        self._count(out, int(every.size))
        for p, sh in enumerate(sh_):
            sh.rows.append(rows[p])
            sh.fresh.append(answers[p][0])
            sh.presence.append(present[p])
            sh.layers.append(layer[p])
        self.size += int(every.size)
        self.per_depth.append(size)

    def _count(self, out, added: int) -> None:
        """The statistics of a layer, from what each expansion ran."""
        pending = self._get([o[0] for o in out])
        for pe in pending:
            self.stats.count(pe["cause"], 0, pe["tau"])
        self.stats.merges += sum(int(pe["ok"].sum()) for pe in pending) - added

    @property
    def horizon(self) -> int:
        return len(self.per_depth) - 1

    def solve(self, exactly: bool) -> ShardedResult:
        """Exact DP by backward sweeps over the shards, and the program read off it."""
        t0 = time.perf_counter()
        P, t, N = self.parts, self._t, self.horizon
        for sh in self.shards:
            sh.V = [None] * (N + 1)
            sh.V[N] = t["terminal"].remote(sh.layers[N], len(sh.fresh), *sh.fresh)
        for k in range(N - 1, -1, -1):
            answers = [t["values"].options(num_returns=P).remote(
                sh.layers[k + 1], sh.V[k + 1], *(self.shards[p].presence[k][q] for p in range(P)))
                for q, sh in enumerate(self.shards)]
            for p, sh in enumerate(self.shards):
                count = len(sh.rows)
                sh.V[k] = t["sweep"].remote(
                    self.model, k, exactly, sh.layers[k], count, *sh.fresh[:count], *sh.rows,
                    *sh.presence[k], *((answers[q][p] if P > 1 else answers[q]) for q in range(P)))
        self._get([sh.V[0] for sh in self.shards])
        value = self._value(0, self.root_shard, 0)
        program = self._read(N, exactly)
        self.stats.seconds["dp"] = time.perf_counter() - t0
        return ShardedResult(value, program)

    def _value(self, k: int, shard: int, local: int) -> float:
        sh = self.shards[shard]
        return self._get(self._t["value_at"].remote(sh.layers[k], sh.V[k], local))

    def row(self, shard: int, local: int) -> dict:
        """A state's row (``row_task``), fetched from its shard."""
        sh = self.shards[shard]
        return self._get(self._t["row"].remote(self.A, local, len(sh.fresh), *sh.fresh, *sh.rows))

    def _read(self, N: int, exactly: bool) -> tuple[int, ...]:
        """The program from the root by ``dp.walk``, one row at a time: the exact best at
        each node, a tie to the first mode in order (a graph gathered here is read as one
        process reads it, ``dp.read_program``: the fewest modes among ties)."""
        place = {0: (self.root_shard, 0)}
        rows: dict[int, dict] = {}

        def node_of(x):
            if x not in rows:
                rows[x] = self.row(*place[x])
            r = rows[x]
            for a in range(self.A):
                if r["owner"][a] >= 0:
                    place[int(r["next"][a])] = (int(r["owner"][a]), int(r["local"][a]))
            return r["terminal"], r["goal"], r["next"]

        def q_of(k, x):
            r = rows[x]  # (walk asks node_of first)
            v = np.array([self._value(k + 1, int(r["owner"][a]), int(r["local"][a])) if r["owner"][a] >= 0
                          else np.inf for a in range(self.A)])
            return q_values(self.model, r["cost"][None, :], r["tau"][None, :], v[None, :])[0]

        return walk(0, q_of, node_of, N, exactly)

    def path_cost(self, program: tuple[int, ...]) -> float:
        """The cost of a program on the sharded graph (``found.path_cost``), a row at a time."""
        def step(place, a):
            r = self.row(*place)
            return r["cost"][a], r["tau"][a], (int(r["owner"][a]), int(r["local"][a])) if r["owner"][a] >= 0 else None

        return path_cost(self.model.cost, (self.root_shard, 0), step, lambda place: self.row(*place)["terminal"],
                         program)

    def fits(self) -> bool:
        """Whether the whole graph fits this process (the transition table's limit)."""
        return self.size * self.A * TransitionTable.STATE_BYTES <= limit("table_bytes")

    def gather(self) -> tuple[Explorer, Layers, tuple[np.ndarray, ...]]:
        """The graph as one process's ``Explorer`` holds it, its layers and the DP values."""
        S, n, N = self.size, shape(self.model, self.system)[0], self.horizon
        ex = Explorer.assembled(self.model, self.system, S, self.max_states, self.stats)
        depth, V = [[] for _ in range(N + 1)], [[] for _ in range(N + 1)]
        xs, cs = np.empty((S, n)), np.empty((S, n), dtype=np.int64)
        terminal, goal = np.empty(S), np.zeros(S, dtype=bool)
        for sh in self.shards:
            fresh = self._get(sh.fresh)
            gid = np.concatenate([f.gid for f in fresh])
            xs[gid], cs[gid] = by_local(fresh, "xs"), by_local(fresh, "cells")
            terminal[gid], goal[gid] = by_local(fresh, "terminal"), by_local(fresh, "goal")
            rows = self._get(sh.rows)
            done = sum(f.gid.size for f in fresh[:len(rows)])
            nxt = by_local(rows, "next")
            run = (nxt != UNKNOWN).any(axis=1)  # the states expanded (not those on the goal)
            ex.table.store(gid[:done][run], nxt[run], **{name: by_local(rows, name)[run].astype(dtype)
                                                        for name, dtype, _ in TransitionTable.ROWS})
            layers = self._get(sh.layers)
            values = self._get(sh.V) if sh.V else [None] * (N + 1)
            for k in range(N + 1):
                depth[k].append(gid[layers[k]])
                V[k].append(values[k] if values[k] is not None else np.full(layers[k].size, np.inf))
        ex.fill(xs, cs, terminal, goal)
        order = [np.argsort(np.concatenate(d)) for d in depth]  # each layer's ids sorted, values beside
        return (ex, Layers(tuple(np.concatenate(d)[o] for d, o in zip(depth, order))),
                tuple(np.concatenate(v)[o] for v, o in zip(V, order)))

    def goal_reached(self) -> bool:
        """Whether a node past the root lies on the goal (``found.verdict``)."""
        return bool(any(self._get([self._t["reached"].remote(len(sh.layers) - 1, *sh.layers[1:], *sh.fresh)
                                   for sh in self.shards])))

    def pairs(self) -> int:
        """(node, mode) pairs that can be chosen: depth < N, not a goal node."""
        return sum(self._get([self._t["choosers"].remote(len(sh.layers) - 1, *sh.layers[:-1], *sh.fresh)
                              for sh in self.shards])) * self.A


__all__ = ["ShardedExplorer", "ShardedResult"]
