"""Pruning the layered graph: bound pruning (provably safe) and a heuristic beam."""

from __future__ import annotations

import numpy as np

from ..base.errors import MdlRuntimeError
from ..model.ir import Model
from ..model.optable import bound_pruning_valid
from .explorer import Explorer
from .table_limits import batch_rows


class BoundPruner:
    """Drop frontier nodes whose cost so far already exceeds a complete program's cost.

    Valid only when every cost is provably non-negative (then the cost so far is a lower
    bound on any completion); under a discount per time the cost so far of a merged state
    is bounded from below (see ``_timed``).
    The upper bound is the best cost of a program seen so far: stopping at a node (not
    allowed when ``exactly``), or a goal node, where the program ends.
    ``beam`` > 0 adds heuristic pruning: keep only the ``beam`` most promising nodes of
    each depth by cost so far plus terminal cost (may lose the optimum; only when asked).
    """

    def __init__(self, ex: Explorer, beam: int = 0, exactly: bool = False):
        self.ex = ex
        self.beam = beam
        self.exactly = exactly
        self.g = np.zeros(1)
        self.frontier = None
        self.ub = np.inf

    def __call__(self, k: int, layer: np.ndarray, ends: np.ndarray | None = None) -> np.ndarray:
        ex = self.ex
        S = ex.size
        ends = np.zeros(layer.size, dtype=bool) if ends is None else ends
        timed = ex.model.cost.log_rate is not None
        need = (40 if timed else 16) * S  # g (and the layer before's); per time also the clocks and a real path
        ex.ledger.check("pruning", f"the costs so far of {S} states", need)
        ex.ledger.hold("pruning", need)
        if timed:
            g, stop = self._timed(k, layer)
        else:
            g = self._costs_so_far(k, S)
            stop = g[layer] + ex.model.cost.weight(k, 0.0) * ex.terminal[layer]
        # With ``exactly``, stopping before N is no program: only goal nodes bound it.
        complete = ends if self.exactly else np.ones(layer.size, dtype=bool)
        self.ub = min(self.ub, float(np.min(stop[complete], initial=np.inf)))
        keep = (g[layer] <= self.ub * (1 + 1e-12) + 1e-12) & ~ends
        if self.beam and keep.sum() > self.beam:
            order = np.argsort(np.where(keep, stop, np.inf), kind="stable")
            keep = np.zeros_like(keep)
            keep[order[: self.beam]] = True
        self.g = g
        self.frontier = layer[keep]
        return keep

    def _parts(self):
        """The frontier's rows a batch at a time (a minimum: any order)."""
        prev, rows = self.frontier, batch_rows(self.ex.A * 30)
        return (prev[i:i + rows] for i in range(0, prev.size, rows))

    def _costs_so_far(self, k: int, S: int) -> np.ndarray:
        """g: the least cost so far of each state of depth k (a discount per mode)."""
        ex = self.ex
        g = np.full(S, np.inf)
        if k == 0:
            g[ex.root] = 0.0
            return g
        # The mode taken at depth k - 1 is weighted gamma^(k-1), as in the interpreter
        # and the DP.  It was gamma^k: every cost so far shrank by gamma against the
        # terminal term, still a valid bound but a weaker one than the costs allow.
        w = ex.model.cost.weight(k - 1, 0.0)
        for part in self._parts():
            nxt = ex.table.next[part]
            step = self.g[part][:, None] + w * ex.table.column("cost", part)
            ok = nxt >= 0
            np.minimum.at(g, nxt[ok], step[ok])
        return g

    def _timed(self, k: int, layer: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(g, the cost of stopping at each node of ``layer``) under a discount per time.

        A merged state is reached by paths of different durations, and what follows it is
        weighted gamma^(its path's duration), so no one cost so far is exact.  Two are
        kept: a lower bound, each mode's cost weighted by gamma^(the longest time to its
        start state), which bounds every path's since gamma < 1 and costs are
        non-negative (what may drop a node); and one real path's cost and duration, the
        cheapest of those extended, whose stop is a program that exists (the bound ub)."""
        ex = self.ex
        cost = ex.model.cost
        S = ex.size
        g, late = np.full(S, np.inf), np.full(S, -np.inf)
        real, real_t = np.full(S, np.inf), np.zeros(S)
        if k == 0:
            g[ex.root] = late[ex.root] = real[ex.root] = 0.0
        else:
            for part in self._parts():
                nxt = ex.table.next[part]
                c, tau = ex.table.column("cost", part), ex.table.column("tau", part)
                ok = nxt >= 0
                np.minimum.at(g, nxt[ok], (self.g[part][:, None] + cost.in_mode(self.late[part])[:, None] * c)[ok])
                np.maximum.at(late, nxt[ok], (self.late[part][:, None] + tau)[ok])
                step = (self.real[part][:, None] + cost.in_mode(self.real_t[part])[:, None] * c)[ok]
                at = (self.real_t[part][:, None] + tau)[ok]
                order = np.lexsort((step, nxt[ok]))  # by state, cheapest first
                to = nxt[ok][order]
                first = np.r_[True, to[1:] != to[:-1]]
                to, step, at = to[first], step[order][first], at[order][first]
                better = step < real[to]
                real[to[better]], real_t[to[better]] = step[better], at[better]
        self.late, self.real, self.real_t = late, real, real_t
        return g, real[layer] + cost.in_mode(real_t[layer]) * ex.terminal[layer]


def pruner(model: Model, ex: Explorer, s) -> BoundPruner | None:
    if s.prune == "none":
        return None
    # The checker refuses this with a position (a file's prune: bound); a model made in
    # code can still ask for it.
    if s.prune == "bound" and not bound_pruning_valid(model.cost):
        raise MdlRuntimeError("prune: bound needs costs that are provably non-negative; "
                              "use prune: heuristic to prune anyway")
    return BoundPruner(ex, beam=s.beam if s.prune == "heuristic" else 0, exactly=s.exactly)


__all__ = ["BoundPruner", "pruner"]
