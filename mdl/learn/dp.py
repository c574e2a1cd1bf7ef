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
from .found import graph_cost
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
    value = float(at_layer(np.array([ex.root]), depth[0], V[0])[0])
    return Solution(value, program_of(ex, layers, V, exactly, value), tuple(V))


def program_of(ex: Explorer, layers: Layers, V, exactly: bool, value: float) -> tuple[int, ...]:
    """The program the values ``V`` (per layer, ``solve``'s) give: ``read_program``."""
    depth = layers.depth
    return read_program(ex, layers, lambda k, part: successor_values(ex, part, V[k + 1], depth[k + 1]), exactly, value)


# Costs that agree within this, relative to the value they are compared with, are one cost
# to the reading: the rounding of two paths to one state must not decide between them.
TIE = 1e-9
NONE = np.iinfo(np.int32).max  # the count of a node from which nothing is within the tie


def within(cost: float, value: float) -> bool:
    """Whether a cost is the value within the tie (the verdict ``optimal`` uses it too)."""
    return bool(cost <= value + TIE * (1 + abs(value)))


def counts(ex: Explorer, layers: Layers, rows_of, exactly: bool) -> list[np.ndarray]:
    """C[k][i]: the modes to the end from node (layers.depth[k][i], k) by the choices within
    ``TIE`` of each node's value, the fewest of them: 0 where stopping (or a goal past the
    root, or depth N) is within, else 1 + the least count of a successor reached by a mode
    within. ``rows_of(k, ids)`` gives the nodes' Q rows (DP's, or Q-learning's)."""
    depth = layers.depth
    N = len(depth) - 1
    C: list[np.ndarray] = [np.empty(0, dtype=np.int32)] * (N + 1)
    C[N] = np.zeros(depth[N].size, dtype=np.int32)
    rows = batch_rows(PAIR_BYTES * ex.A, ROWS)
    for k in range(N - 1, -1, -1):
        xs = depth[k]
        C[k] = np.empty(xs.size, dtype=np.int32)
        for i in range(0, xs.size, rows):
            part = xs[i:i + rows]
            q = rows_of(k, part)
            terminal, goal = ex.terminal[part], ex.goal[part]
            value = node_values(q, terminal, goal, k, exactly)
            with np.errstate(invalid="ignore", over="ignore"):
                tie = value + TIE * (1 + np.abs(value))
            stop = np.zeros(part.size, dtype=bool) if exactly else terminal <= tie
            if k > 0:
                stop |= goal
            after = at_layer(ex.table.next[part], depth[k + 1], C[k + 1].astype(float))
            near = np.where((q <= tie[:, None]) & np.isfinite(after), after, np.inf).min(axis=1)
            C[k][i:i + rows] = np.where(stop | ~np.isfinite(value), 0, np.minimum(near + 1, NONE)).astype(np.int32)
    return C


def read_program(ex: Explorer, layers: Layers, rows_of, exactly: bool, value: float) -> tuple[int, ...]:
    """The program read off Q rows (``rows_of`` as in ``counts``) worth ``value`` from the
    root: of the choices within ``TIE`` of each node's value, the fewest modes to the end,
    then the first in mode order (``walk``); and should the ties add up along the string to
    more than one tie of ``value``, the exact best at every node instead (a tie then goes to
    the first mode in order)."""
    depth = layers.depth
    N = len(depth) - 1
    C = counts(ex, layers, rows_of, exactly)

    def q_of(k, x):
        return rows_of(k, np.array([x]))[0]

    def count_of(k, x):
        return float(at_layer(np.array([x]), depth[k], C[k].astype(float))[0])

    def node_of(x):
        return ex.terminal[x], ex.goal[x], ex.table.next[x]

    program = walk(ex.root, q_of, node_of, N, exactly, count_of)
    if np.isfinite(value) and not within(graph_cost(ex, program), value):
        program = walk(ex.root, q_of, node_of, N, exactly)
    return program


def walk(root: int, q_of, node_of, N: int, exactly: bool, count_of=None) -> tuple[int, ...]:
    """The program read off values, over any store of the nodes: ``q_of(k, x)`` the Q row
    of state x at depth k, ``node_of(x)`` its (terminal cost, goal flag, successor per
    mode); a negative successor is chi-infinity, or not integrated (a stopped exploration).

    With ``count_of(k, x)`` (``counts``): at each node, of the choices within ``TIE`` of its
    value, stopping if it is one, else the mode whose successor has the fewest modes to the
    end, the first in mode order: so a mode that changes nothing (a no-op tied with the next
    real mode, the N + 1 optimum that is the N optimum and one more mode) is never chosen.
    Without: the exact best at each node, the first in mode order, stopping on a tie.
    """
    out: list[int] = []
    x = root
    for k in range(N):
        terminal, goal, nxt = node_of(x)
        if k > 0 and goal:
            break
        q = np.asarray(q_of(k, x), dtype=float)
        if count_of is None:
            a = int(np.argmin(q))
            if not np.isfinite(q[a]) or (not exactly and terminal <= q[a]):
                break
        else:
            value = float(q.min()) if exactly else min(float(q.min()), float(terminal))
            if not np.isfinite(value):
                break
            tie = value + TIE * (1 + abs(value))
            if not exactly and terminal <= tie:
                break
            choices = [(count_of(k + 1, int(nxt[a])), int(a)) for a in np.flatnonzero(q <= tie) if nxt[a] >= 0]
            if not choices:
                break
            a = min(choices)[1]
        out.append(a)
        x = int(nxt[a])
        if x < 0:
            break
    return tuple(out)
