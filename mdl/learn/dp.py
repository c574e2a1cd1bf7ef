"""Exact dynamic programming on the layered graph, and reading a program off values.

V_N(x) = terminal(x); for k < N, V_k(x) = min(terminal(x), min_s [c(x, s) + w(x, s)
V_{k+1}(x')]) where w is gamma (per mode) or gamma^tau (per time); a goal node (k >= 1)
ends the program: V = terminal.  Without ``exactly``, stopping early is allowed and is
preferred on ties, which gives the shortest optimal string.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .explorer import Explorer, Layers


def successor_values(ex: Explorer, xids: np.ndarray, V_next: np.ndarray) -> np.ndarray:
    """Q(x, s) = c + w V_{k+1}(x') for rows xids, with chi-infinity at inf."""
    nxt = ex.table.next[xids]
    v = np.where(nxt >= 0, V_next[np.maximum(nxt, 0)], np.inf)
    return q_values(ex.model, ex.table.cost[xids], ex.table.tau[xids], v)


def q_values(model, cost: np.ndarray, tau: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Q = c + w v from the rows' costs, durations and successor values v (inf for
    chi-infinity), NaN read as inf: the one rule, wherever the rows live (cluster shards too)."""
    w = np.broadcast_to(model.cost.weight(1, tau), cost.shape)
    with np.errstate(invalid="ignore", over="ignore"):
        q = cost + w * v
    return np.where(np.isnan(q), np.inf, q)


def node_values(q: np.ndarray, terminal: np.ndarray, goal: np.ndarray, k: int, exactly: bool) -> np.ndarray:
    """V_k of nodes from their Q rows: the best mode, or stopping (unless ``exactly``);
    a goal node past the root ends its program."""
    best = q.min(axis=1)
    if not exactly:
        best = np.minimum(best, terminal)
    if k > 0:
        best = np.where(goal, terminal, best)
    return best


@dataclass(frozen=True)
class Solution:
    """Exact values on the layered graph and the optimal program read off them."""

    value: float
    program: tuple[int, ...]  # mode indices
    V: tuple[np.ndarray, ...]  # V[k][xid] over all distinct states; inf off layer k


def solve(ex: Explorer, layers: Layers, exactly: bool = False) -> Solution:
    N = len(layers.depth) - 1
    S = ex.size
    V = [np.full(S, np.inf) for _ in range(N + 1)]
    last = layers.depth[N]
    V[N][last] = ex.terminal[last]
    for k in range(N - 1, -1, -1):
        xs = layers.depth[k]
        if xs.size == 0:
            continue
        q = successor_values(ex, xs, V[k + 1])
        V[k][xs] = node_values(q, ex.terminal[xs], ex.goal[xs], k, exactly)
    program = read_program(ex, lambda k, x: successor_values(ex, np.array([x]), V[k + 1])[0], N, exactly)
    return Solution(float(V[0][ex.root]), program, tuple(V))


def read_program(ex: Explorer, q_of, N: int, exactly: bool) -> tuple[int, ...]:
    """Greedy program from the root: the lowest Q (first on ties), stopping when stopping
    is at least as good (or at a goal, or at depth N)."""
    return walk(ex.root, q_of, lambda x: (ex.terminal[x], ex.goal[x], ex.table.next[x]), N, exactly)


def walk(root: int, q_of, node_of, N: int, exactly: bool) -> tuple[int, ...]:
    """``read_program`` over any store of the nodes: ``q_of(k, x)`` the Q row of state x
    at depth k, ``node_of(x)`` its (terminal cost, goal flag, successor per mode); a
    negative successor is chi-infinity, or not integrated (a stopped exploration)."""
    out: list[int] = []
    x = root
    for k in range(N):
        terminal, goal, nxt = node_of(x)
        if k > 0 and goal:
            break
        q = np.asarray(q_of(k, x))
        a = int(np.argmin(q))
        if not np.isfinite(q[a]):
            break
        if not exactly and terminal <= q[a]:
            break
        out.append(a)
        x = int(nxt[a])
        if x < 0:
            break
    return tuple(out)
