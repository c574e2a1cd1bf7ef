"""Exact dynamic programming on the layered graph, and reading a program off values.

V_N(x) = terminal(x); for k < N, V_k(x) = min(terminal(x), min_s [c(x, s) + w(x, s)
V_{k+1}(x')]) where w is gamma (per mode) or gamma^tau (per time); a goal node (k >= 1)
ends the program: V = terminal.  Without ``exactly``, stopping early is allowed.  The
program read off the values is, of the optimal ones, the one with the fewest modes
(``walk``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .explorer import Explorer, Layers
from .table_limits import batch_rows


ROWS = 1 << 16  # nodes solved at a time: the temporaries of a layer of millions stay small
PAIR_BYTES = 100  # the temporaries of one (node, mode) pair in successor_values: ids, values, costs, Q


def at_layer(ids: np.ndarray, layer: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The values of states ``ids`` in a layer (its sorted ids, ``values`` beside them):
    inf for an id that is not in the layer, or negative (chi-infinity, not integrated)."""
    if layer.size == 0:
        return np.full(ids.shape, np.inf)
    pos = np.minimum(np.searchsorted(layer, ids), layer.size - 1)
    return np.where((ids >= 0) & (layer[pos] == ids), values[pos], np.inf)


def successor_values(ex: Explorer, xids: np.ndarray, V_next: np.ndarray, next_layer: np.ndarray) -> np.ndarray:
    """Q(x, s) = c + w V_{k+1}(x') for rows xids, with chi-infinity at inf (``V_next``
    beside the ids of layer k + 1, ``next_layer``)."""
    v = at_layer(ex.table.next[xids], next_layer, V_next)
    return q_values(ex.model, ex.table.column("cost", xids), ex.table.column("tau", xids), v)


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
    # V[k][i]: the value of node (layers.depth[k][i], k): 8 bytes a node, where an array
    # over every distinct state per depth took 8 (N + 1) bytes a state.
    V: tuple[np.ndarray, ...]


def solve(ex: Explorer, layers: Layers, exactly: bool = False) -> Solution:
    N = len(layers.depth) - 1
    depth = layers.depth
    V: list[np.ndarray] = [np.empty(0)] * (N + 1)
    V[N] = ex.terminal[depth[N]]
    rows = batch_rows(PAIR_BYTES * ex.A, ROWS)  # a batch's memory, with 10^4 modes too
    for k in range(N - 1, -1, -1):
        xs = depth[k]
        V[k] = np.empty(xs.size)
        for i in range(0, xs.size, rows):
            part = xs[i:i + rows]
            q = successor_values(ex, part, V[k + 1], depth[k + 1])
            V[k][i:i + rows] = node_values(q, ex.terminal[part], ex.goal[part], k, exactly)
    program = read_program(ex, lambda k, x: successor_values(ex, np.array([x]), V[k + 1], depth[k + 1])[0], N,
                           exactly)
    return Solution(float(at_layer(np.array([ex.root]), depth[0], V[0])[0]), program, tuple(V))


def read_program(ex: Explorer, q_of, N: int, exactly: bool) -> tuple[int, ...]:
    """The optimal program from the root with the fewest modes (``walk``)."""
    return walk(ex.root, q_of, lambda x: (ex.terminal[x], ex.goal[x], ex.table.next[x]), N, exactly)


# Costs that agree within this (relative to the node's value) are one cost to the reading:
# the rounding of two paths to one state must not decide between them.
TIE = 1e-9


def walk(root: int, q_of, node_of, N: int, exactly: bool) -> tuple[int, ...]:
    """The program read off values, over any store of the nodes: ``q_of(k, x)`` the Q row
    of state x at depth k, ``node_of(x)`` its (terminal cost, goal flag, successor per
    mode); a negative successor is chi-infinity, or not integrated (a stopped exploration).

    Of the programs that are optimal at every node they pass (within ``TIE``), the one with
    the fewest modes, and of those the first in mode order: breadth-first over the choices
    within ``TIE`` of each node's best, stopping at the first node where stopping is (or
    the goal, or depth N). So a mode that changes nothing (a no-op whose Q ties with the
    next real mode's, the N + 1 optimum that is the N optimum and one more mode) is never
    part of a learned program.
    """
    frontier: list[tuple[int, tuple[int, ...]]] = [(root, ())]
    for k in range(N + 1):
        later, seen = [], set()
        for x, path in frontier:
            terminal, goal, nxt = node_of(x)
            if (k > 0 and goal) or k == N:
                return path
            q = np.asarray(q_of(k, x), dtype=float)
            best = float(q.min()) if q.size else np.inf
            value = best if exactly else min(best, float(terminal))
            if not np.isfinite(value):
                if exactly or not np.isfinite(terminal):
                    return path  # nothing finite from here: stop (the program's cost says so)
                continue
            tie = value + TIE * (1 + abs(value))
            if not exactly and terminal <= tie:
                return path
            for a in np.flatnonzero(q <= tie):
                y = int(nxt[a])
                if y >= 0 and y not in seen:
                    seen.add(y)
                    later.append((y, path + (int(a),)))
        if not later:
            return frontier[0][1]
        frontier = later
    return frontier[0][1]
