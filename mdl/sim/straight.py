"""Modes that move at constant velocity through walls: switching time and cost in closed form.

The continuous maze (the paper's Fig. 5) moves a point at constant velocity, stops it by a
clock (``dist >= j``, ``t >= 1``) and charges a running cost that jumps at every wall
(``if inside(p, walls) then 100 else 1``).  Integrating that with Runge-Kutta steps cut at
16 sampled points per step and bisected is slow and exact only to the cut tolerance.  For
such a mode the run is a straight segment x0 + v t: its switching time is the clock's
threshold over the clock's rate, and the running cost is constant between the times the
segment crosses a polygon's edge, which are solved exactly (a line against a segment, by
Cramer's rule); the cost is the sum of the branch values of the pieces, each read at the
piece's midpoint.  A mode qualifies (``plan``) when

* its closed loop's field is a constant (every flow of degree 0 once the law is put in),
* its interrupt is one comparison ``clock > c`` or ``clock >= c`` (or ``c < clock``,
  ``c <= clock``) of the time in the mode or of a distance clock with a constant c > 0, so
  it does not hold at entry and holds first at c / rate,
* the running cost has tests, every test is ``inside(q, obstacle)`` of a point q affine in
  the state, and with the tests locked the running cost reads no state (its branches are
  numbers).

Anything else runs on the compiled core, as before; no shipped problem but the continuous
maze has a running cost with tests, so none of their results changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import ops
from ..model.ir import Apply, ClockRef, Const, InputRef, StateRef, walk
from ..model.typecheck import uses
from .compiler import affine_degree, compile_expr
from .constants import DIVERGED, INTERRUPT, TIME_LIMIT


@dataclass(frozen=True, eq=False)
class Plan:
    """What a straight mode needs: its velocity, when it stops, and its walls."""

    v: np.ndarray  # (n,) the constant field
    threshold: float  # the clock's value where the interrupt first holds
    coords: tuple[int, ...] | None  # the distance clock's coordinates; None for the time in the mode
    points: tuple  # per test: the compiled point q(x) (B, 2)
    walls: tuple  # per test: (a, b) edge ends, (E, 2) each
    polygons: tuple  # per test: the obstacle's polygons (as ops.inside takes them)
    rects: tuple  # per test: (K, 4) rows x0, x1, y0, y1 when every polygon is an axis-aligned box, else None
    locked: object  # the running cost with its tests read from columns (B, k) of bits


def _clock_threshold(cm):
    """(clock index, c) of an interrupt ``clock > c``-like with c > 0, else None."""
    ir = cm.mode.interrupt.cond
    if not (isinstance(ir, Apply) and ir.op == "cmp" and ir.data in ("<", "<=", ">", ">=")):
        return None
    a, b = ir.args
    if ir.data in ("<", "<="):
        a, b = b, a  # c < clock: the clock is the larger side
    if not (isinstance(a, ClockRef) and isinstance(b, Const)):
        return None
    c = float(b.value)
    return (a.index, c) if math.isfinite(c) and c > 0 else None


def _boxes(polygons) -> np.ndarray | None:
    """(K, 4) x0, x1, y0, y1 of polygons that are all axis-aligned rectangles, else None."""
    rows = []
    for p in polygons:
        xs, ys = np.unique(p[:, 0]), np.unique(p[:, 1])
        corners = {(float(x), float(y)) for x, y in p}
        if len(p) != 4 or len(xs) != 2 or len(ys) != 2 or corners != {(x, y) for x in xs for y in ys}:
            return None
        rows.append((xs[0], xs[1], ys[0], ys[1]))
    return np.array(rows, dtype=float)


def _walls(polygons) -> tuple[np.ndarray, np.ndarray]:
    a = np.vstack([p for p in polygons])
    b = np.vstack([np.roll(p, -1, axis=0) for p in polygons])
    return a, b


def plan(cm) -> Plan | None:
    """The plan of a straight mode (see the module's docstring), or None."""
    system = cm.system
    model = system.model
    sysm = model.system
    tests = system.running_test_irs
    if not sysm.continuous or not tests or cm.uses_input or cm.edge:
        return None
    law = tuple((v.start, affine_degree(cm.mode.law.assigns[i])) for i, v in enumerate(sysm.inputs))
    if any(affine_degree(f, law) != 0 for f in sysm.flow):
        return None
    stop = _clock_threshold(cm)
    if stop is None:
        return None
    clock = sysm.clocks[stop[0]]
    if clock.kind not in ("time", "distance"):
        return None
    if uses(system.running_locked_ir, (StateRef, InputRef)):
        return None
    points, walls, polygons, rects = [], [], [], []
    for t in tests:
        if not (isinstance(t, Apply) and t.op == "inside" and affine_degree(t.args[0]) <= 1):
            return None
        if any(isinstance(node, (ClockRef, InputRef)) for node in walk(t.args[0])):
            return None
        points.append(compile_expr(t.args[0]))
        walls.append(_walls(t.data))
        polygons.append(t.data)
        rects.append(_boxes(t.data))
    with np.errstate(all="ignore"):
        v = np.asarray(cm.closed_loop(np.zeros((1, sysm.n))), dtype=float)[0]
    if not np.all(np.isfinite(v)):
        return None
    coords = tuple(clock.coords) if clock.kind == "distance" else None
    return Plan(v, stop[1], coords, tuple(points), tuple(walls), tuple(polygons), tuple(rects),
                system.running_locked)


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
    """The running cost integrated along x0 + v t over [0, tau], piece by piece."""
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
    return np.bincount(row, weights=values * lengths[row, col], minlength=B)


def run(p: Plan, X0: np.ndarray, time_limit: float, divergence: float) -> dict:
    """The outcome of the mode from every row of X0 (B, n), as the compiled core gives it."""
    B, n = X0.shape
    rate = 1.0 if p.coords is None else float(np.linalg.norm(p.v[list(p.coords)]))
    tau = p.threshold / rate if rate > 0 else math.inf
    fired = tau < time_limit  # a tie with the limit is the core's to decide (simulator.run_mode)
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


__all__ = ["Plan", "plan", "run"]
