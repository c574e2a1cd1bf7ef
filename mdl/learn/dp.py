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


def discount_weights(ex: Explorer, xids: np.ndarray) -> np.ndarray:
    """The weight of V_{k+1} after one mode from each of ``xids``: (len(xids), A)."""
    w = ex.model.cost.weight(1, ex.table.tau[xids])
    return np.broadcast_to(w, (xids.size, ex.A))


def successor_values(ex: Explorer, xids: np.ndarray, V_next: np.ndarray) -> np.ndarray:
    """Q(x, s) = c + w V_{k+1}(x') for rows xids, with chi-infinity at inf."""
    nxt = ex.table.next[xids]
    v = np.where(nxt >= 0, V_next[np.maximum(nxt, 0)], np.inf)
    with np.errstate(invalid="ignore", over="ignore"):
        q = ex.table.cost[xids] + discount_weights(ex, xids) * v
    return np.where(np.isnan(q), np.inf, q)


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
        best = q.min(axis=1)
        if not exactly:
            best = np.minimum(best, ex.terminal[xs])
        if k > 0:
            at_goal = ex.goal[xs]
            best = np.where(at_goal, ex.terminal[xs], best)
        V[k][xs] = best
    program = read_program(ex, lambda k, x: successor_values(ex, np.array([x]), V[k + 1])[0], N, exactly)
    return Solution(float(V[0][ex.root]), program, tuple(V))


def read_program(ex: Explorer, q_of, N: int, exactly: bool) -> tuple[int, ...]:
    """Greedy program from the root: the lowest Q (first on ties), stopping when stopping
    is at least as good (or at a goal, or at depth N)."""
    out: list[int] = []
    x = ex.root
    for k in range(N):
        if k > 0 and ex.goal[x]:
            break
        q = np.asarray(q_of(k, x))
        a = int(np.argmin(q))
        if not np.isfinite(q[a]):
            break
        if not exactly and ex.terminal[x] <= q[a]:
            break
        out.append(a)
        x = int(ex.table.next[x, a])
        if x < 0:  # chi-infinity, or not integrated (a stopped exploration)
            break
    return tuple(out)
