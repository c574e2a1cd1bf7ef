"""Pictures of runs: the phase plane with switch points and interrupt surfaces, grid mazes
(as the paper's Fig. 2) and continuous worlds with walls (as Fig. 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base.files import write_atomic
from ..sim.compiler import compile_margin
from ..sim.interpreter import Trace
from ..model.ir import ClockRef, Model
from ..sim.simulator import sample_segment
from ..sim.system import CompiledSystem
from ..model.typecheck import uses


def new_axes(ax=None, figsize=(7, 6.2)):
    """(figure, axes): ``ax`` and its figure, or a new figure made without pyplot (no global
    state, no backend switched: it saves to a file, and a notebook shows it inline)."""
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.add_subplot()


def colours() -> list[str]:
    import matplotlib

    return matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]


def finish(fig, path: str | Path | None):
    """Save to PNG or SVG by the file's suffix (when a path is given); the figure.

    The picture is drawn in memory and then written atomically: a failed drawing leaves
    no file, and an old picture of the same name stays until the new one is complete."""
    if path is not None:
        fig.tight_layout()
        fmt = Path(path).suffix[1:].lower() or "png"
        write_atomic(path, lambda fh: fig.savefig(fh, format=fmt))
    return fig


def trace_paths(model: Model, trace: Trace, system: CompiledSystem) -> list[np.ndarray]:
    """The sampled states of every segment, (K_i, n) each."""
    paths = []
    for mode, seg in zip(trace.modes, trace.segments):
        if seg.cause not in ("interrupt", "noop"):
            break
        paths.append(sample_segment(system.mode(mode), np.array(seg.start_state), seg.duration, model.simulate))
    return paths


def _grid_axes(ax, grid):
    cells = grid.cells
    w, h = cells.shape
    ax.imshow(cells.T, origin="lower", cmap="Greys", vmin=0, vmax=1.4, extent=(-0.5, w - 0.5, -0.5, h - 0.5))
    ax.set_xticks(range(w))
    ax.set_yticks(range(h))
    ax.set_xticks(np.arange(-0.5, w, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, h, 1), minor=True)
    ax.grid(which="minor", color="0.8", lw=0.5)
    ax.tick_params(which="minor", length=0)
    for cell, label, colour in ((grid.start, "S", "tab:blue"), (grid.goal, "G", "tab:green")):
        if cell is not None:
            ax.text(cell[0], cell[1], label, ha="center", va="center", fontsize=12, weight="bold", color=colour)


def _obstacle_axes(ax, model: Model):
    from matplotlib.patches import Polygon

    for ob in model.obstacles.values():
        for poly in ob.polygons:
            ax.add_patch(Polygon(poly, closed=True, facecolor="0.35", edgecolor="0.2", alpha=0.9))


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


def _surfaces(ax, model: Model, trace: Trace, system: CompiledSystem, box):
    """Zero contours of the margins of the interrupts used, where they are sets in the plane
    of the first two state coordinates (no clocks, no other state)."""
    if model.system.n < 2:
        return
    gx, gy, planes = _plane(model, box)
    seen = set()
    surface_colours = ["tab:orange", "tab:purple", "tab:cyan", "tab:olive", "tab:pink", "tab:brown"]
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
            c = surface_colours[len(seen) % len(surface_colours)]
            ax.contour(gx, gy, m, levels=[0.0], colors=[c], linewidths=0.8, linestyles="--")
            ax.plot([], [], "--", color=c, lw=0.8, label=f"surface of {key}")


def _goal(ax, model: Model, system: CompiledSystem, box):
    """The goal set (cost.goal), shaded, where it is a set in the plotted plane."""
    if model.system.n < 2 or system.goal is None:
        return
    gx, gy, planes = _plane(model, box)
    margin = compile_margin(model.cost.goal)  # smooth where the condition is, unlike its truth
    with np.errstate(all="ignore"):
        m = _on_plane([np.asarray(margin(P, None, None), dtype=float).reshape(P.shape[0]) for P in planes],
                      gx.shape)
    if m is not None and np.nanmax(m) > 0:
        ax.contourf(gx, gy, m, levels=[0.0, np.inf], colors=["tab:green"], alpha=0.18)
        ax.contour(gx, gy, m, levels=[0.0], colors=["tab:green"], linewidths=0.8)
        ax.plot([], [], "s", color="tab:green", alpha=0.35, ms=8, label="goal")


def plot_trace(model: Model, trace: Trace, path: str | Path | None = None, *, title: str | None = None, ax=None,
               system: CompiledSystem | None = None):
    """Draw one run into ``ax`` (or a new figure), and to PNG or SVG when ``path`` is given.

    Returns the matplotlib Figure.  ``system`` reuses the model compiled by the caller.
    """
    system = system if system is not None else CompiledSystem(model)
    paths = trace_paths(model, trace, system)
    fig, ax = new_axes(ax)
    grid = next(iter(model.grids.values()), None)
    if grid is not None and model.system.n == 2:
        _grid_axes(ax, grid)
    if model.obstacles:
        _obstacle_axes(ax, model)
    pts = np.vstack(paths) if paths else np.array([trace.x0])
    xy = pts[:, :2] if pts.shape[1] >= 2 else np.column_stack([np.arange(len(pts)), pts[:, 0]])
    finite = xy[np.all(np.isfinite(xy), axis=1)]
    if model.obstacles and model.system.n >= 2:
        # Show the world, not just the path: the walls' extent joins the box.
        verts = np.vstack([poly for ob in model.obstacles.values() for poly in ob.polygons])
        finite = np.vstack([finite, verts])
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    pad = 0.08 * np.maximum(hi - lo, 1e-9) + 1e-9
    box = ((lo[0] - pad[0], hi[0] + pad[0]), (lo[1] - pad[1], hi[1] + pad[1]))
    if grid is None:
        _goal(ax, model, system, box)
        if not model.obstacles:
            _surfaces(ax, model, trace, system, box)
    palette = colours()
    for i, (seg, p) in enumerate(zip(trace.segments, paths)):
        q = p[:, :2] if p.shape[1] >= 2 else np.column_stack([np.arange(len(p)), p[:, 0]])
        ax.plot(q[:, 0], q[:, 1], "-", color=palette[i % len(palette)], lw=2, label=f"{i + 1}: {seg.mode}")
    ax.plot([trace.x0[0]], [trace.x0[1] if len(trace.x0) > 1 else 0], "o", color="k", ms=6, zorder=5)
    for i, seg in enumerate(trace.segments, start=1):
        if seg.cause not in ("interrupt", "noop"):
            continue
        sx, sy = seg.state[0], seg.state[1] if len(seg.state) > 1 else 0.0
        ax.plot([sx], [sy], "s", color="k", ms=5, zorder=5)
        ax.annotate(str(i), (sx, sy), textcoords="offset points", xytext=(5, 5), fontsize=9)
    if grid is None:
        ax.set_xlim(*box[0])
        ax.set_ylim(*box[1])
    if model.obstacles:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.85)
    labels = [v.name for v in model.system.states]
    ax.set_xlabel(f"{labels[0]}[1]" if model.system.states[0].shape else labels[0])
    ax.set_ylabel(f"{labels[0]}[2]" if model.system.states[0].shape else (labels[1] if len(labels) > 1 else ""))
    cost = "inf" if not np.isfinite(trace.cost) else f"{trace.cost:.6g}"
    ax.set_title(title or f"{model.name}: {len(trace.segments)} modes, cost {cost} ({trace.status})")
    if not model.obstacles:
        ax.legend(loc="best", fontsize=7, framealpha=0.85)
    ax.set_aspect("equal" if grid is not None or model.obstacles else "auto")
    return finish(fig, path)
