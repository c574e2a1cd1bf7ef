"""Q-learning's inner loop, compiled: one round of draws, in order (``run_round``).

The loop is bound by memory access: each draw reads its pair's row and its successor's Q
row, at random places in tables of millions of rows. So a pair keeps what its first draw
looked up, and the memory of the draws ahead is asked for before their turn.
"""

from __future__ import annotations

import numpy as np

from ..base import compiled
from ..base.compiled import njit
from ..base.compiled import prefetch as _prefetch
from ..model import ir
from ..model.ir import discount_weight
from . import table
from .table import UNKNOWN

# The one discount rule (mdl/model/ir.py), compiled into the loop.
_weight = njit(inline="always")(discount_weight)

BIG = 1e300  # the pessimistic initial value: above any finite cost


# A pair's columns in ``_Nodes.P``: its visits, then what its first draw looked up and
# keeps: the cost of its transition, its successor (UNSET before the first draw, CHI_NODE
# for chi-infinity, ENDS when reaching it ends the program, at depth N or on the goal, or
# else the successor's node) and the successor's terminal cost. Later draws read that one
# cache line where they read five (the node's state and depth, the transition, the node
# lookup, the terminal cost), and a draw whose successor ends reads nothing else: at the
# deepest layers, most of the draws. The discount weight is kept apart (``W``), and only
# when it depends on the duration; else it is one number.
VISITS, COST, SUCC, TERM = range(4)
UNSET, CHI_NODE, ENDS = -2.0, -1.0, -3.0


# Draws ahead whose memory is asked for before their turn: a draw's pair, then (half as
# far ahead, once the pair's line has come) its successor's row. The loop waits on memory,
# and a draw's successor is known only from its pair: fetched in turn, each draw waited for
# three misses one after the other. The requests change no number.
AHEAD = 16


# One function: the loop keeps its place in the draws, and the requests ahead and the
# update of each draw share it; calls per draw would cost what the requests save.
@njit(nogil=True)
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
        if i + AHEAD < n:
            s2, a2 = pick[i + AHEAD], acts[i + AHEAD]
            _prefetch(P, (s2 * A + a2) * 4)
            _prefetch(Q, s2 * A + a2)
        if i + AHEAD // 2 < n:
            t2 = P[pick[i + AHEAD // 2], acts[i + AHEAD // 2], SUCC]
            if t2 >= 0.0:
                u2 = int(t2)
                _prefetch(Q, u2 * A)
                _prefetch(Q, u2 * A + A - 1)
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


@njit(nogil=True)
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


# The loop compiles in the discount rule of mdl/model/ir.py, the prefetch of
# mdl/base/compiled.py and UNKNOWN of table.py: its stamp covers them (base/compiled.py, Stamp).
STAMP = compiled.Stamp("mdl-qloop.sha256", [__name__], imports=[compiled, ir, table])
drop_stale_loop = STAMP.drop_stale


__all__ = ["BIG", "SUCC", "UNSET", "VISITS", "compare_q", "drop_stale_loop", "run_round"]
