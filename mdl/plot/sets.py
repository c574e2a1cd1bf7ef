"""The sets of a run's plane: the interrupt surfaces of the modes used, the goal set, and
the point a terminal cost aims at, each drawn only where it is a set of the plotted plane
(the first two state coordinates, whatever the others are)."""

from __future__ import annotations

import numpy as np

from ..model.ir import ClockRef, Model, uses
from ..sim.compile.closures import compile_margin
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_program import Trace
from .style import GOAL, MARK, distinct, point_text


def _plane(model: Model, box, size: int = 300):
    """A grid over the plotted plane (the first two state coordinates): (gx, gy, states).

    States of n > 2 are returned twice, with the other coordinates at 0 and at 0.731: a
    set is drawn only where it does not depend on them (a guard on the position of a
    unicycle, not on its heading), since one picture cannot show it otherwise.
    """
    (x0, x1), (y0, y1) = box
    gx, gy = np.meshgrid(np.linspace(x0, x1, size), np.linspace(y0, y1, size))
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    rest = model.system.n - 2
    fills = (0.0,) if rest == 0 else (0.0, 0.731)
    return gx, gy, [np.concatenate([pts, np.full((pts.shape[0], rest), v)], axis=1) for v in fills]


def _on_plane(values: list[np.ndarray], shape) -> np.ndarray | None:
    """The values on the plane when they agree for every fill of the other coordinates."""
    first = values[0]
    for other in values[1:]:
        if not np.array_equal(np.isnan(first), np.isnan(other)) or np.nanmax(np.abs(first - other), initial=0) > 1e-12:
            return None
    return first.reshape(shape)


def surfaces(ax, model: Model, trace: Trace, system: CompiledSystem, box, colours: dict[str, str] | None = None):
    """Zero contours of the margins of the interrupts used, where they are sets in the plane
    of the first two state coordinates (no clocks, no other state); each in the colour of
    the first mode that used it (``colours``: interrupt key to colour; by default the
    modes' colours of :func:`plot_trace`)."""
    if model.system.n < 2:
        return
    if colours is None:
        colours = surface_colours(trace, distinct(len(trace.segments)))
    gx, gy, planes = _plane(model, box)
    seen = set()
    for mode in trace.modes:
        key = mode.interrupt.key
        if key in seen or uses(mode.interrupt.cond, (ClockRef,)):
            continue
        seen.add(key)
        cm = system.mode(mode)
        with np.errstate(all="ignore"):
            pad = cm.layout.width - model.system.n
            m = _on_plane([np.asarray(cm.level(np.concatenate([P, np.zeros((P.shape[0], pad))], axis=1)),
                                      dtype=float) for P in planes], gx.shape)
        if m is not None and np.nanmin(m) < 0 < np.nanmax(m):
            c = colours.get(key, MARK)
            ax.contour(gx, gy, m, levels=[0.0], colors=[c], linewidths=0.8, linestyles="--", zorder=1)
            ax.plot([], [], "--", color=c, lw=0.8, label=f"surface of {key}")


def surface_colours(trace: Trace, segment_colours: list[str]) -> dict[str, str]:
    """Interrupt key to the colour of the first segment whose mode uses it."""
    out: dict[str, str] = {}
    for mode, colour in zip(trace.modes, segment_colours):
        out.setdefault(mode.interrupt.key, colour)
    return out


def goal_patch(ax, model: Model, system: CompiledSystem, box, target: np.ndarray | None = None) -> bool:
    """The goal set (cost.goal), shaded, where it is a set in the plotted plane.

    Returns whether it holds ``target`` (the target of the terminal cost): then the goal
    marks it, and a marker on top would hide a small goal (the continuous maze's disc of
    radius 0.25); the legend names the point instead.
    """
    if model.system.n < 2 or system.goal is None:
        return False
    gx, gy, planes = _plane(model, box)
    margin = compile_margin(model.cost.goal)  # smooth where the condition is, unlike its truth
    with np.errstate(all="ignore"):
        m = _on_plane([np.asarray(margin(P, None, None), dtype=float).reshape(P.shape[0]) for P in planes],
                      gx.shape)
    if m is None or not np.nanmax(m) > 0:
        return False
    holds = False
    if target is not None:
        _, _, at = _plane(model, ((target[0], target[0]), (target[1], target[1])), size=1)
        with np.errstate(all="ignore"):
            holds = all(float(np.asarray(margin(P, None, None), dtype=float).ravel()[0]) > 0 for P in at)
    ax.contourf(gx, gy, m, levels=[0.0, np.inf], colors=[GOAL], alpha=0.25, zorder=0.5)
    ax.contour(gx, gy, m, levels=[0.0], colors=[GOAL], linewidths=1.2, zorder=0.5)
    where = f", round the target of the cost {point_text(target)}" if holds else ""
    ax.plot([], [], "s", color=GOAL, alpha=0.45, ms=8, label=f"goal{where}")
    return holds


def cost_target(model: Model) -> np.ndarray | None:
    """The point of the plotted plane that the terminal cost aims at, or None.

    A terminal cost that grows with the distance to a point c, ``norm(x - c)`` or
    ``norm(x)`` (c = 0), scaled or raised to a positive power, of a vector state whose first
    two components are the plane's, is least at c: the picture marks c so that the reader
    sees how near the run ends to what it was after.  Other costs have no such point.
    """
    from ..model.ir import Apply, Const, StateRef

    def positive(node) -> bool:
        return isinstance(node, Const) and node.value.shape == () and float(node.value) > 0

    node = model.cost.terminal
    while isinstance(node, Apply):
        if node.op == "scale" and positive(node.args[0]):
            node = node.args[1]
        elif node.op == "scale" and positive(node.args[1]) or node.op == "pow" and positive(node.args[1]):
            node = node.args[0]
        elif node.op == "call" and node.data in ("norm", "sqrt") and len(node.args) == 1:
            node = node.args[0]
            break
        else:
            return None
    else:
        return None
    ref, c = node, None
    if isinstance(node, Apply) and node.op == "sub" and len(node.args) == 2:
        a, b = node.args
        ref, c = (a, b) if isinstance(a, StateRef) else (b, a)
        if not isinstance(c, Const):
            return None
    if not (isinstance(ref, StateRef) and ref.start == 0 and len(ref.type.shape) == 1 and ref.type.shape[0] >= 2):
        return None
    value = np.zeros(ref.type.shape) if c is None else np.broadcast_to(np.asarray(c.value, dtype=float),
                                                                         ref.type.shape)
    return np.array(value[:2], dtype=float)
