"""Q-learning's inner loop, compiled: one round of draws, in order (``run_round``; the
compiled code is kernels.py, called through calls.py).

The loop is bound by memory access: each draw reads its pair's row and its successor's Q
row, at random places in tables of millions of rows. So a pair keeps what its first draw
looked up, and the memory of the draws ahead is asked for before their turn.
"""

from __future__ import annotations

import numpy as np

from .calls import call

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


def run_round(draws, nodes, count, graph, rule, fresh):
    """One round of draws, in order: successor lookup (adding unseen (state, depth) nodes
    with Q = init), then the update law of §2.2 (compiled: kernels.run_round).  Returns
    (node count, eligible new nodes written to ``fresh``).  The arrays must have room for
    every new node.

    ``draws`` = (pick, acts): the nodes and modes drawn; ``nodes`` = (xid, depth, W,
    lookup, Q, P): the node table (qlearn._Nodes), ``count`` its nodes in use; ``graph``
    = (next, row, cost, tau, terminal, goal): the explored graph (Explorer); ``rule`` =
    (N, gamma, by_time, schedule, alpha0, exactly, init): the learning's settings."""
    out = np.empty(2, dtype=np.int64)
    pick, acts = (np.ascontiguousarray(a, dtype=np.int64) for a in draws)
    call("q_round", pick, acts, *nodes, count, *graph, *rule, fresh, out)
    return int(out[0]), int(out[1])


def compare_q(Q, P, pool, rows, again):
    """Whether every pair of the nodes ``pool`` was visited, and, when ``again``, the
    largest change of their Q rows since ``rows`` (those rows at the last test; two
    infinite values count as no change, NaN anywhere gives NaN); ``rows[:pool.size]``
    then holds the rows now (compiled: kernels.compare_q)."""
    out = np.empty(2)
    call("q_compare", Q, P, np.ascontiguousarray(pool, dtype=np.int64), rows, again, out)
    return bool(out[0]), float(out[1])


__all__ = ["BIG", "SUCC", "UNSET", "VISITS", "compare_q", "run_round"]
