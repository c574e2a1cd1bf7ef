"""Straight modes run in closed form: the switching time and the cost of each piece.

A mode at constant velocity through walls, stopped by a clock (the plan of
mdl/sim/compile/straight_plan.py, which says when a mode qualifies), is a straight segment
x0 + v t: it switches at the clock's threshold over the clock's rate, and its running cost
is constant between the times the segment crosses a wall, which are solved exactly (a line
against an edge by Cramer's rule, or against an axis-aligned box by slabs); the cost is the
sum of the branch values of the pieces, each read at the piece's midpoint.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import ops
from .compile.straight_plan import Plan
from .core.constants import DIVERGED, INTERRUPT, TIME_LIMIT


def _crossings(q0: np.ndarray, w: np.ndarray, tau: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(B, E) times in (0, tau) where q0 + w t crosses edge (a, b), inf where it does not."""
    e = b - a  # (E, 2)
    d = a[None, :, :] - q0[:, None, :]  # (B, E, 2)
    denom = w[:, None, 0] * e[None, :, 1] - w[:, None, 1] * e[None, :, 0]
    with np.errstate(all="ignore"):
        t = (d[..., 0] * e[None, :, 1] - d[..., 1] * e[None, :, 0]) / denom
        s = (d[..., 0] * w[:, None, 1] - d[..., 1] * w[:, None, 0]) / denom
    ok = (denom != 0) & (t > 0) & (t < tau[:, None]) & (s >= 0) & (s <= 1)
    return np.where(ok, t, np.inf)


def _slabs(q0: np.ndarray, w: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, K) open intervals of t where q0 + w t is strictly inside each box (empty: lo >= hi)."""
    lo = np.full((q0.shape[0], boxes.shape[0]), -np.inf)
    hi = np.full_like(lo, np.inf)
    with np.errstate(all="ignore"):
        for axis, (a, b) in enumerate(((0, 1), (2, 3))):
            q, r = q0[:, axis, None], w[:, axis, None]
            t1, t2 = (boxes[None, :, a] - q) / r, (boxes[None, :, b] - q) / r
            still = r == 0
            inside = (boxes[None, :, a] < q) & (q < boxes[None, :, b])
            lo = np.maximum(lo, np.where(still, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)))
            hi = np.minimum(hi, np.where(still, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)))
    return lo, hi


def _cost(p: Plan, X0: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The running cost integrated along x0 + v t over [0, tau], piece by piece (each
    piece's length weighted by the discount per time over it, when there is one)."""
    B = X0.shape[0]
    X1 = X0 + p.v[None, :]
    times, tests = [np.zeros((B, 1))], []
    for point, (a, b), boxes in zip(p.points, p.walls, p.rects):
        q0 = np.asarray(point(X0, None, None), dtype=float)
        w = np.asarray(point(X1, None, None), dtype=float) - q0  # q is affine: its rate along v
        if boxes is not None:  # boxes: where the segment is inside each, by slabs
            lo, hi = _slabs(q0, w, boxes)
            through = lo < hi
            times.append(np.where(through & (lo > 0) & (lo < tau[:, None]), lo, np.inf))
            times.append(np.where(through & (hi > 0) & (hi < tau[:, None]), hi, np.inf))
            tests.append(("boxes", lo, hi))
        else:
            times.append(_crossings(q0, w, tau, a, b))
            tests.append(("polygons", q0, w))
    T = np.sort(np.concatenate(times + [tau[:, None]], axis=1), axis=1)
    T = np.minimum(T, tau[:, None])  # no crossing: a piece of length 0 at the end
    lengths = np.diff(T, axis=1)
    row, col = np.nonzero(lengths > 0)
    mid = 0.5 * (T[row, col] + T[row, col + 1])
    bits = np.empty((row.size, len(tests)))
    for k, ((kind, u, z), polys) in enumerate(zip(tests, p.polygons)):
        if kind == "boxes":
            bits[:, k] = np.any((u[row] < mid[:, None]) & (mid[:, None] < z[row]), axis=1)
        else:
            bits[:, k] = ops.inside(polys, u[row] + z[row] * mid[:, None])
    with np.errstate(all="ignore"):
        values = np.asarray(p.locked(np.zeros((row.size, X0.shape[1])), None, bits), dtype=float).reshape(row.size)
    if p.log_rate is None:
        return np.bincount(row, weights=values * lengths[row, col], minlength=B)
    # A discount per time: the integral of gamma^t over each piece [t0, t0 + L],
    # gamma^t0 (gamma^L - 1) / ln gamma, with expm1 for the short pieces.
    r = p.log_rate
    weights = np.exp(r * T[row, col]) * np.expm1(r * lengths[row, col]) / r
    return np.bincount(row, weights=values * weights, minlength=B)


def run(p: Plan, X0: np.ndarray, time_limit: float, divergence: float) -> dict:
    """The outcome of the mode from every row of X0 (B, n), as the compiled core gives it."""
    B, n = X0.shape
    rate = 1.0 if p.coords is None else float(np.linalg.norm(p.v[list(p.coords)]))
    tau = p.threshold / rate if rate > 0 else math.inf
    fired = tau < time_limit  # a tie with the limit is the core's to decide (run_mode.run_mode)
    t_end = tau if fired else time_limit
    taus = np.full(B, t_end)
    X = X0 + t_end * p.v[None, :]
    cause = np.full(B, INTERRUPT if fired else TIME_LIMIT, dtype=np.int8)
    far = ~(np.max(np.abs(X), axis=1) <= divergence)
    cause[far] = DIVERGED
    cost = np.full(B, np.inf)
    ok = cause == INTERRUPT
    if ok.any():
        cost[ok] = _cost(p, X0[ok], taus[ok])
    return {"x": X, "tau": taus, "cost": cost, "cause": cause, "rate": np.where(ok, rate, np.nan)}


__all__ = ["run"]
