"""Q-learning's compiled code (kernels.py): one round of draws, in order, and the test of
its convergence, as C functions (the layouts ``q_round`` and ``q_compare`` of calls.py).
"""

from __future__ import annotations

import numpy as np

from ..base.compiled import c_array1, c_array2, c_array3, c_float, njit, prefetch
from ..model.ir import discount_weight
from .calls import LAYOUTS
from .qloop import AHEAD as Q_AHEAD
from .qloop import BIG, CHI_NODE, COST, ENDS, SUCC, TERM, UNSET, VISITS
from .table import UNKNOWN

_OPTIONS = dict(linked=True, nogil=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
_linked = njit(**_OPTIONS)
# (numba's IR inlining: a compiled call that takes an array row builds the row's array
# structure, about 18 ns, most of a hash and half of the merge)
_inline = njit(inline="always", **_OPTIONS)
# The one discount rule (mdl/model/ir.py), compiled into the loop.
_weight = njit(inline="always", **_OPTIONS)(discount_weight)
i8, i4, f8, b1 = np.int64, np.int32, np.float64, np.bool_


# One function: the loop keeps its place in the draws, and the requests ahead and the
# update of each draw share it; calls per draw would cost what the requests save.
@_linked
def run_round(draws, nodes, count, graph, rule, fresh):
    """One round of draws, in order: successor lookup (adding unseen (state, depth) nodes
    with Q = init), then the update law of §2.2.  Returns (node count, eligible new nodes
    written to ``fresh``).  The arrays must have room for every new node.  Visits are
    counted in floats: exact to 2^53, and 1 / visits is the same number as from an int.

    ``draws`` = (pick, acts): the nodes and modes drawn; ``nodes`` = (xid, depth, W,
    lookup, Q, P): the node table (qlearn._Nodes), ``count`` its nodes in use; ``graph``
    = (next, row, cost, tau, terminal, goal): the explored graph (Explorer); ``rule`` =
    (N, gamma, by_time, schedule, alpha0, exactly, init): the learning's settings."""
    pick, acts = draws
    node_xid, node_depth, W, lookup, Q, P = nodes
    nxt, row, cost, tau, terminal, goal = graph
    N, gamma, by_time, schedule, alpha0, exactly, init = rule
    A = Q.shape[1]
    n_fresh = 0
    n = pick.size
    w = _weight(gamma, by_time, 1, 0.0)  # per mode: the same for every pair
    for i in range(n):
        if i + Q_AHEAD < n:
            s2, a2 = pick[i + Q_AHEAD], acts[i + Q_AHEAD]
            prefetch(P, (s2 * A + a2) * 4)
            prefetch(Q, s2 * A + a2)
        if i + Q_AHEAD // 2 < n:
            t2 = P[pick[i + Q_AHEAD // 2], acts[i + Q_AHEAD // 2], SUCC]
            if t2 >= 0.0:
                u2 = int(t2)
                prefetch(Q, u2 * A)
                prefetch(Q, u2 * A + A - 1)
        s, a = pick[i], acts[i]
        t = P[s, a, SUCC]
        if t == UNSET:  # the pair's first draw: look up its successor once
            x, k = node_xid[s], node_depth[s]
            nx = nxt[x, a]
            if nx == UNKNOWN:  # not integrated (q_learn integrates every draw first): not kept
                t = CHI_NODE
            elif nx < 0:
                t = P[s, a, SUCC] = CHI_NODE
            else:
                ends = k + 1 >= N or goal[nx]
                u = lookup[nx, k + 1]
                if u < 0:
                    u = count
                    count += 1
                    node_xid[u] = nx
                    node_depth[u] = k + 1
                    lookup[nx, k + 1] = u
                    for b in range(A):
                        Q[u, b] = init
                        P[u, b, VISITS] = 0.0
                        P[u, b, SUCC] = UNSET
                    if not ends:
                        fresh[n_fresh] = u
                        n_fresh += 1
                rx = row[x]  # the transitions of x (expanded: its successor is known)
                P[s, a, COST] = cost[rx, a]
                P[s, a, TERM] = terminal[nx]
                if by_time:  # (the duration is read only when it matters)
                    W[s, a] = _weight(gamma, by_time, 1, tau[rx, a])
                t = P[s, a, SUCC] = ENDS if ends else float(u)
        if t == CHI_NODE:
            target = np.inf
        else:
            if t == ENDS:
                v = P[s, a, TERM]
            else:
                u = int(t)
                v = np.inf if exactly else P[s, a, TERM]
                for b in range(A):
                    v = min(v, Q[u, b])
            target = P[s, a, COST] + (W[s, a] if by_time else w) * v
        visits = P[s, a, VISITS] + 1.0
        P[s, a, VISITS] = visits
        if schedule == 0:
            alpha = alpha0
        elif schedule == 1:
            alpha = 1.0 / visits
        else:
            alpha = 1.0 / np.sqrt(visits)
        old = Q[s, a]
        if np.isinf(target) or alpha == 1.0:
            new = target
        else:
            new = old + alpha * (target - old)
        if new > BIG:
            new = np.inf if np.isinf(target) else BIG
        Q[s, a] = new
    return count, n_fresh


@_linked
def compare_q(Q, P, pool, rows, again):
    """Whether every pair of the nodes ``pool`` was visited, and, when ``again``, the
    largest change of their Q rows since ``rows`` (those rows at the last test; two
    infinite values count as no change, NaN anywhere gives NaN); ``rows[:pool.size]``
    then holds the rows now. One pass in place, where numpy made five temporaries of the
    whole pool, and a copy of it per test kept two copies alive."""
    A = Q.shape[1]
    visited = True
    moved = 0.0
    for i in range(pool.size):
        s = pool[i]
        for a in range(A):
            q = Q[s, a]
            if not P[s, a, VISITS] > 0.0:
                visited = False
            if again:
                p = rows[i, a]
                d = 0.0 if (np.isinf(q) and np.isinf(p)) else abs(q - p)
                if np.isnan(d) or np.isnan(moved):
                    moved = np.nan
                elif d > moved:
                    moved = d
            rows[i, a] = q
    return visited, moved


def q_round_c():
    L = LAYOUTS["q_round"]
    pick, acts, xid, depth, W, lookup, Q, P, count = L.at("pick", "acts", "xid", "depth", "W", "lookup", "Q", "P",
                                                          "count")
    nxt, row, cost, tau, terminal, goal = L.at("next", "row", "cost", "tau", "terminal", "goal")
    N, gamma, by_time, schedule, alpha0, exactly, init, fresh, out = L.at(
        "N", "gamma", "by_time", "schedule", "alpha0", "exactly", "init", "fresh", "out")

    def q_round(d):
        draws = (c_array1(d, pick, i8), c_array1(d, acts, i8))
        nodes = (c_array1(d, xid, i4), c_array1(d, depth, i4), c_array2(d, W, f8), c_array2(d, lookup, i4),
                 c_array2(d, Q, f8), c_array3(d, P, f8))
        graph = (c_array2(d, nxt, i4), c_array1(d, row, i4), c_array2(d, cost, f8), c_array2(d, tau, f8),
                 c_array1(d, terminal, f8), c_array1(d, goal, b1))
        rule = (d[N], c_float(d, gamma), d[by_time] != 0, d[schedule], c_float(d, alpha0), d[exactly] != 0,
                c_float(d, init))
        n, n_fresh = run_round(draws, nodes, d[count], graph, rule, c_array1(d, fresh, i8))
        result = c_array1(d, out, i8)
        result[0] = n
        result[1] = n_fresh
        return 0
    return q_round


def q_compare_c():
    Q, P, pool, rows, again, out = LAYOUTS["q_compare"].at("Q", "P", "pool", "rows", "again", "out")

    def q_compare(d):
        visited, moved = compare_q(c_array2(d, Q, f8), c_array3(d, P, f8), c_array1(d, pool, i8),
                                   c_array2(d, rows, f8), d[again] != 0)
        result = c_array1(d, out, f8)
        result[0] = 1.0 if visited else 0.0
        result[1] = moved
        return 0
    return q_compare


__all__ = ["compare_q", "q_compare_c", "q_round_c", "run_round"]
