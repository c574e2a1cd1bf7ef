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

The plan is run by mdl/sim/run_straight.py; anything else runs on the compiled core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...model.ir import Apply, ClockRef, Const, InputRef, StateRef, uses, walk
from ...model.optable import affine_degree, closed_loop_degree
from .closures import compile_expr


@dataclass(frozen=True, eq=False, kw_only=True)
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
    log_rate: float | None = None  # ln gamma of a discount per time (CostModel.log_rate)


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
    if closed_loop_degree(sysm, cm.mode.law) != 0:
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
    return Plan(v=v, threshold=stop[1], coords=coords, points=tuple(points), walls=tuple(walls),
                polygons=tuple(polygons), rects=tuple(rects), locked=system.running_locked,
                log_rate=model.cost.log_rate)


__all__ = ["Plan", "plan"]
