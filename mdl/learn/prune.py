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
    bound on any completion) and the discount does not depend on the path's duration.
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
        ex.ledger.check("pruning", f"the costs so far of {S} states", 16 * S)  # g, and the layer before's
        g = np.full(S, np.inf)
        ex.ledger.hold("pruning", 16 * S)
        if k == 0:
            g[ex.root] = 0.0
        else:
            prev = self.frontier
            # The mode taken at depth k - 1 is weighted gamma^(k-1), as in the interpreter
            # and the DP.  It was gamma^k: every cost so far shrank by gamma against the
            # terminal term, still a valid bound but a weaker one than the costs allow.
            w = ex.model.cost.weight(k - 1, 0.0)  # per mode: pruning needs it
            rows = batch_rows(ex.A * 30)  # the frontier's rows a batch at a time (a minimum: any order)
            for part in (prev[i:i + rows] for i in range(0, prev.size, rows)):
                nxt = ex.table.next[part]
                step = self.g[part][:, None] + w * ex.table.column("cost", part)
                ok = nxt >= 0
                np.minimum.at(g, nxt[ok], step[ok])
        weight_k = ex.model.cost.weight(k, 0.0)
        stop = g[layer] + weight_k * ex.terminal[layer]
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


def pruner(model: Model, ex: Explorer, s) -> BoundPruner | None:
    if s.prune == "none":
        return None
    # The checker refuses this with a position (a file's prune: bound); a model made in
    # code can still ask for it.
    if s.prune == "bound" and not bound_pruning_valid(model.cost):
        raise MdlRuntimeError("prune: bound needs costs that are provably non-negative and a per-mode "
                              "discount; use prune: heuristic to prune anyway")
    return BoundPruner(ex, beam=s.beam if s.prune == "heuristic" else 0, exactly=s.exactly)


__all__ = ["BoundPruner", "pruner"]
