"""Q-learning with simultaneous state exploration (the paper's §3 algorithm, and §4).

Each update draws a known (state, depth) node with depth below N and a mode, integrates
the transition if it is new (cached ever after), adds the successor node if unseen, and
applies the update law of §2.2 with a "stop here" option worth the terminal cost.  Draws
come in rounds so that the new transitions of a round are integrated in one batched call;
the updates themselves then run one by one, in draw order, in a compiled loop (``run_round``).

§4 biased exploration: with probability ``confidence`` c < 1 the mode of a draw is chosen
by rank of its current Q (the lowest Q most likely, P proportional to 1/rank), otherwise
uniformly.  The paper writes P proportional to Q, which in a cost-minimising problem would
favour the worst pairs; the rank form implements the stated intent and needs no scale.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..base.stopping import Budget, Stop, Stopped
from . import table_limits
from .explorer import CHI, Explorer
from .qloop import BIG, SUCC, UNSET, VISITS, compare_q, run_round
from .table import UNKNOWN, grown
from .table_limits import Ledger, batch_rows, check_ids


@dataclass(frozen=True)
class QResult:
    Q: np.ndarray  # (nodes, A)
    node_xid: np.ndarray
    node_depth: np.ndarray
    updates: int
    converged: bool
    visited_all: bool
    message: str
    rounds: int
    seconds: float
    lookup: np.ndarray = None  # node id of (distinct state, depth), -1 where unknown
    stopped: str | None = None  # why learning was cut short (stopping.INTERRUPTED, ...)


class _Nodes:
    """(distinct state, depth) nodes with a dense lookup table and growing Q rows."""

    def __init__(self, N: int, A: int, init: float, most: int | None = None, by_time: bool = False,
                 ledger: Ledger | None = None):
        self.N, self.A, self.init = N, A, init
        # Q, and P's visits, cost, successor and its terminal cost; W's weight when per time;
        # the stationarity test's snapshot of Q (``_stationary``)
        self.pair_bytes = 8 + 4 * 8 + 8 * by_time + 8
        self.by_time = by_time
        self.most = most  # no more nodes than this (the layered graph's), when known
        self.ledger = ledger or Ledger()  # with the explorer's tables: the limit holds them together
        # Node ids, state ids and depths are int32 (table_limits.check_ids).
        self.lookup = np.empty((0, N + 1), dtype=np.int32)
        self._reserve_lookup(1024, 1024)
        # Room for every node at once when their number is known: np.empty takes no memory
        # until a row is written, and nothing is copied as the table fills.
        cap = 1024 if most is None else max(1, most)
        check_ids("the Q-table's nodes", cap)
        self.ledger.check("q", f"the Q-table of {cap} nodes x {A} modes", cap * (A * self.pair_bytes + 8))
        self.ledger.hold("q", cap * (A * self.pair_bytes + 8))
        self.xid = np.empty(cap, dtype=np.int32)
        self.depth = np.empty(cap, dtype=np.int32)
        self.W = np.empty((cap, A) if by_time else (1, 1))
        self.Q = np.empty((cap, A))  # a node's rows are set when it is added
        self.P = np.empty((cap, A, 4))
        self.count = 0

    @property
    def visits(self) -> np.ndarray:
        return self.P[:, :, VISITS]

    def _reserve_nodes(self, need: int) -> None:
        cap = self.xid.size
        if self.most is not None:
            need = min(need, self.most)
        if need <= cap:
            return
        check_ids("the Q-table's nodes", need)
        want = min(table_limits.MOST_IDS,
                   max(need, 2 * cap) if self.most is None else max(need, min(2 * cap, self.most)))
        new = self.ledger.rows("q", f"the Q-table of {need} nodes x {self.A} modes", need, want,
                               lambda k: k * (self.A * self.pair_bytes + 8))
        for name in ("xid", "depth", "Q", "P") + (("W",) if self.by_time else ()):
            setattr(self, name, grown(getattr(self, name), new, cap))  # rows are set as nodes are added
        self.ledger.hold("q", new * (self.A * self.pair_bytes + 8))

    def _reserve_lookup(self, need: int, want: int) -> None:
        # One row per state, one column per depth: a horizon of 10^6 makes rows of 4 MB.
        rows = self.ledger.rows("lookup", f"the node lookup of {need} states x {self.N + 1} depths", need, want,
                                lambda k: k * (self.N + 1) * 4)
        old = self.lookup.shape[0]
        self.lookup = grown(self.lookup, rows)
        self.lookup[old:] = -1
        self.ledger.hold("lookup", self.lookup.nbytes)

    def _reserve_states(self, S: int) -> None:
        if S > self.lookup.shape[0]:
            self._reserve_lookup(S, max(S, 2 * self.lookup.shape[0]))

    def get_or_add(self, xids: np.ndarray, depth: np.ndarray, S: int) -> tuple[np.ndarray, np.ndarray]:
        """Node ids for (xid, depth) pairs, adding unseen ones; returns (ids, new ids)."""
        self._reserve_states(S)
        ids = self.lookup[xids, depth]
        missing = ids < 0
        if not missing.any():
            return ids, np.empty(0, dtype=np.int64)
        # One integer key per pair: a 1-D unique is much faster than a row-wise one.
        keys = np.unique(xids[missing].astype(np.int64) * (self.N + 1) + depth[missing])
        px, pd = keys // (self.N + 1), keys % (self.N + 1)
        new = np.arange(self.count, self.count + keys.size)
        self._reserve_nodes(self.count + keys.size)
        self.xid[new], self.depth[new] = px, pd
        self.Q[new], self.P[new, :, VISITS], self.P[new, :, SUCC] = self.init, 0.0, UNSET
        self.lookup[px, pd] = new
        self.count += keys.size
        return self.lookup[xids, depth], new


class _Pool:
    """The eligible node ids, in order of arrival, in a buffer that doubles: joining the
    whole pool to each round's new nodes copied millions of ids per round."""

    def __init__(self, first: np.ndarray, ledger: Ledger):
        self._buf = np.array(first, dtype=np.int64)
        self._size = self._buf.size
        self.ledger = ledger

    @property
    def ids(self) -> np.ndarray:
        return self._buf[: self._size]

    def add(self, new: np.ndarray) -> None:
        need = self._size + new.size
        if need > self._buf.size:
            rows = self.ledger.rows("pool", f"the pool of {need} eligible nodes", need, max(need, 2 * self._buf.size),
                                    lambda k: 8 * k)
            grown = np.empty(rows, dtype=np.int64)
            grown[: self._size] = self._buf[: self._size]
            self._buf = grown
            self.ledger.hold("pool", grown.nbytes)
        self._buf[self._size:need] = new
        self._size = need


def _schedule(alpha: str) -> tuple[int, float]:
    if alpha == "1/k":
        return 1, 1.0
    if alpha == "1/sqrt(k)":
        return 2, 1.0
    return 0, float(alpha)


def _init_value(init: str) -> float:
    if init == "pessimistic":
        return BIG
    if init == "optimistic":
        return 0.0
    return float(init)


def q_learn(ex: Explorer, horizon: int, rng: np.random.Generator, progress=None,
            budget: Budget | None = None, nodes_at_most: int | None = None) -> QResult:
    """The paper's learning loop on a (possibly partly) explored machine.

    ``nodes_at_most``: the nodes of the layered graph when it is explored to the horizon:
    no draw can reach more nodes, or a pair not integrated yet, so the Q-table is sized
    once rather than grown, and the draws are not looked over for pairs to integrate.

    ``budget`` is checked before every round (a round is at most 2^20 updates in compiled
    code, well under a second); when it says stop, the Q-table so far is returned with
    ``stopped`` set and ``converged`` false.
    """
    t0 = time.perf_counter()
    s = ex.model.learn
    N, A = horizon, ex.A
    gamma, by_time = ex.model.cost.discount, ex.model.cost.discount_by == "time"
    nodes = _Nodes(N, A, _init_value(s.init), nodes_at_most, by_time, ex.ledger)
    schedule, alpha0 = _schedule(s.alpha)
    root, _ = nodes.get_or_add(np.array([ex.root]), np.array([0]), ex.size)
    eligible = _Pool(root, ex.ledger)  # node ids with depth < N that are not goal nodes, in order of arrival
    updates, rounds = 0, 0
    snapshot = None
    since_check = 0
    converged = visited_all = False
    message = ""
    allowed = s.updates  # the update budget of the file (0: automatic)
    biased = s.exploration == "biased"
    stopped = None
    last_round = 0.0
    while True:
        if budget is not None:
            try:
                budget.check(last_round)  # the next round takes about as long as the last
            except Stopped as stop:
                stopped, message = stop.reason, f"{stop.message} after {updates} updates"
                break
        pool = eligible.ids
        pairs = pool.size * A
        interval = s.interval or max(4 * pairs, 2000)
        limit = allowed or max(200 * pairs, 200_000)
        R = int(min(max(2 * pool.size, 4096), 1 << 20))  # large rounds: fewer numpy passes
        if allowed:
            R = min(R, limit - updates)  # a round must not overrun a budget given in the file
        pick, acts = _draw(nodes, pool, R, A, rng, biased, s.confidence)
        if nodes_at_most is None and (ex.table.next[nodes.xid[pick], acts] == UNKNOWN).any():
            # Integrate every known state not yet expanded in one batched call, not only
            # the drawn ones: the cache fills ahead, while the known set still grows by
            # draws alone, as in the paper's loop.
            known = np.unique(nodes.xid[pool])
            try:
                ex.ensure(ex.table.unexpanded(known), budget=budget)
            except Stop as stop:
                stopped, message = stop.reason, f"{stop.message} after {updates} updates"
                break
        round_start = time.perf_counter()
        fresh = _apply(nodes, ex, pick, acts, N, gamma, by_time, schedule, alpha0, s.exactly)
        last_round = time.perf_counter() - round_start
        if fresh.size:
            eligible.add(fresh)
        updates += R
        since_check += R
        rounds += 1
        if progress is not None:
            progress(updates, nodes.count)
        if since_check >= interval:
            since_check = 0
            converged, visited_all, snapshot = _stationary(nodes, eligible.ids, snapshot, s.epsilon)
            if converged:
                message = f"Q stationary over {interval} updates (max change < {s.epsilon:g}), every pair visited"
                break
        if updates >= limit:
            message = f"update budget of {limit} ran out before the Q-table became stationary"
            break
    # Views, not copies: a copy of Q was a second Q-table, past the limit that held the first.
    return QResult(nodes.Q[: nodes.count], nodes.xid[: nodes.count], nodes.depth[: nodes.count], updates, converged,
                   visited_all, message, rounds, time.perf_counter() - t0, nodes.lookup, stopped)


def _apply(nodes: _Nodes, ex: Explorer, pick, acts, N, gamma, by_time, schedule, alpha0, exactly) -> np.ndarray:
    """One round of updates in compiled code; the ids of the nodes it created."""
    R = pick.size
    nodes._reserve_states(ex.size)
    nodes._reserve_nodes(nodes.count + R)
    fresh = np.empty(R, dtype=np.int64)
    nodes.count, n_fresh = run_round(
        (pick, acts), (nodes.xid, nodes.depth, nodes.W, nodes.lookup, nodes.Q, nodes.P), nodes.count,
        (ex.table.next, ex.table.row, ex.table.cost, ex.table.tau, ex.terminal, ex.goal),
        (int(N), float(gamma), bool(by_time), int(schedule), float(alpha0), bool(exactly), float(nodes.init)), fresh,
    )
    return fresh[:n_fresh].copy()


def _draw(nodes: _Nodes, pool: np.ndarray, R: int, A: int, rng: np.random.Generator, biased: bool,
          confidence: float):
    """R (node, mode) draws of the paper's loop: a random eligible node, a random mode, or
    with probability ``confidence`` (biased exploration, §4) a mode by the rank of its Q."""
    pick = pool[rng.integers(0, pool.size, R)]
    acts = rng.integers(0, A, R)
    if biased:
        use = np.flatnonzero(rng.random(R) < confidence)
        if use.size:
            u = rng.random(use.size)  # as _by_rank drew them for all the rows at once
            rows = batch_rows(40 * A)  # its ranks, weights and sums of 10^4 modes a batch of rows at a time
            for i in range(0, use.size, rows):
                acts[use[i:i + rows]] = _by_rank(nodes.Q[pick[use[i:i + rows]]], u[i:i + rows])
    return pick, acts


def _stationary(nodes: _Nodes, pool: np.ndarray, snapshot, epsilon: float):
    """The paper's stationarity test over the eligible nodes ``pool``: every pair visited
    and no Q value moved by epsilon since the last test.  Returns (stationary, every pair
    visited, the snapshot for the next test)."""
    again = snapshot is not None and snapshot[0] == pool.size
    rows = None if snapshot is None else snapshot[1]
    if rows is None or rows.shape[0] < pool.size:  # (the pool grew: nothing to compare with)
        rows = np.empty((pool.size, nodes.A))
    visited_all, moved = compare_q(nodes.Q, nodes.P, pool, rows, again)
    return bool(visited_all and again and moved < epsilon), bool(visited_all), (pool.size, rows)


def _by_rank(Q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One mode per row, P(mode) proportional to 1 / (rank of its Q + 1), by the uniform
    draws ``u`` (one per row)."""
    ranks = np.argsort(np.argsort(Q, axis=1, kind="stable"), axis=1, kind="stable")
    w = 1.0 / (ranks + 1.0)
    cdf = np.cumsum(w, axis=1)
    u = u * cdf[:, -1]
    return (cdf < u[:, None]).sum(axis=1)


def q_program(ex: Explorer, qr: QResult, layers, exactly: bool) -> tuple[int, ...]:
    """The program under the learned Q, read as the DP's is (``dp.read_program``: of the
    choices within a tie of the best, the fewest modes)."""
    from .dp import read_program

    def rows_of(k, xs):
        known = xs < qr.lookup.shape[0]
        i = np.full(xs.size, -1, dtype=np.int64)
        i[known] = qr.lookup[xs[known], k]
        return np.where((i >= 0)[:, None], qr.Q[np.maximum(i, 0)], np.inf)

    root = rows_of(0, np.array([ex.root]))[0]
    value = float(root.min()) if exactly else min(float(root.min()), float(ex.terminal[ex.root]))
    return read_program(ex, layers, rows_of, exactly, value)


__all__ = ["CHI", "QResult", "q_learn", "q_program"]
