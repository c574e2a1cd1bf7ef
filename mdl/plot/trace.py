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


PLOT_RANGE = 1e150  # states beyond it are drawn at it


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
    """The sampled states of every segment that ended by its interrupt, (K_i, n) each."""
    return [p[:, 1:] for p in trace_samples(model, trace, system, failed=False)]


def trace_samples(model: Model, trace: Trace, system: CompiledSystem, failed: bool = True) -> list[np.ndarray]:
    """(K_i, 1 + n) per segment: the time since the run began, then the state; with
    ``failed``, the mode that ended in chi-infinity too, up to its last finite state."""
    out = []
    for mode, seg in zip(trace.modes, trace.segments):
        done = seg.cause in ("interrupt", "noop")
        if not done and not failed:
            break
        p = sample_segment(system.mode(mode), np.array(seg.start_state), seg.duration, model.simulate, times=True)
        p[:, 0] += seg.start_time
        out.append(p[np.all(np.isfinite(p), axis=1)])
        if not done:
            break
    return out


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


def _component_names(model: Model) -> list[str]:
    """The state's components as MDL names them: x[1], x[2] for a vector, the name alone
    for a scalar state."""
    names = []
    for v in model.system.states:
        size = int(np.prod(v.shape)) if v.shape else 1
        names += [f"{v.name}[{k}]" for k in range(1, size + 1)] if v.shape else [v.name]
    return names


def plot_trace(model: Model, trace: Trace, path: str | Path | None = None, *, title: str | None = None, ax=None,
               system: CompiledSystem | None = None):
    """Draw one run into ``ax`` (or a new figure), and to PNG or SVG when ``path`` is given.

    Returns the matplotlib Figure.  ``system`` reuses the model compiled by the caller.
    """
    system = system if system is not None else CompiledSystem(model)
    samples = trace_samples(model, trace, system)
    ended = [seg.cause in ("interrupt", "noop") for seg in trace.segments[:len(samples)]]
    # The plane of the picture: the first two state components, or (t, x) for one state.
    one = model.system.n == 1
    # Clipped where matplotlib's transforms and tick arithmetic still hold (a start at 1e308
    # has an extent that overflows): the picture of such a run is its shape, not its digits.
    plane = [np.clip(p[:, :2] if one else p[:, 1:3], -PLOT_RANGE, PLOT_RANGE) for p in samples]
    fig, ax = new_axes(ax)
    grid = next(iter(model.grids.values()), None)
    if grid is not None and model.system.n == 2:
        _grid_axes(ax, grid)
    if model.obstacles:
        _obstacle_axes(ax, model)
    start = np.clip(np.array([0.0, trace.x0[0]]) if one else np.asarray(trace.x0[:2], dtype=float),
                    -PLOT_RANGE, PLOT_RANGE)
    shown = [q for q, ok in zip(plane, ended) if ok] + [start[None, :]]
    finite = np.vstack(shown)
    if plane and not ended[-1] and len(plane[-1]):
        # The mode that failed is drawn as far as it stays near the rest of the run: a
        # divergence to 1e40 must not shrink the whole picture to a point.
        lo, hi = finite.min(axis=0), finite.max(axis=0)
        reach = 10 * np.maximum(hi - lo, np.maximum(1.0, np.abs(np.concatenate([lo, hi])).max()))
        near = np.all(np.abs(plane[-1] - (lo + hi) / 2) <= reach, axis=1)
        finite = np.vstack([finite, plane[-1][near]])
    if model.obstacles and model.system.n >= 2:
        # Show the world, not just the path: the walls' extent joins the box.
        verts = np.vstack([poly for ob in model.obstacles.values() for poly in ob.polygons])
        finite = np.vstack([finite, verts])
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    scale = np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))  # the pad of a point is relative to where it is
    pad = 0.08 * np.maximum(hi - lo, 1e-9 * scale) + 1e-9 * scale
    box = ((lo[0] - pad[0], hi[0] + pad[0]), (lo[1] - pad[1], hi[1] + pad[1]))
    if grid is None and not one:
        _goal(ax, model, system, box)
        if not model.obstacles:
            _surfaces(ax, model, trace, system, box)
    palette = colours()
    for i, (seg, q, ok) in enumerate(zip(trace.segments, plane, ended)):
        if ok:
            ax.plot(q[:, 0], q[:, 1], "-", color=palette[i % len(palette)], lw=2, label=f"{i + 1}: {seg.mode}")
            continue
        ax.plot(q[:, 0], q[:, 1], "--", color="tab:red", lw=1.5, label=f"{i + 1}: {seg.mode}, chi-infinity ({seg.cause})")
        if len(q):
            ax.plot([q[-1, 0]], [q[-1, 1]], "x", color="tab:red", ms=9, mew=2, zorder=6)
    ax.plot([start[0]], [start[1]], "o", color="k", ms=6, zorder=5)
    for i, (seg, q, ok) in enumerate(zip(trace.segments, plane, ended), start=1):
        if ok and len(q):
            sx, sy = q[-1]
            ax.plot([sx], [sy], "s", color="k", ms=5, zorder=5)
            ax.annotate(str(i), (sx, sy), textcoords="offset points", xytext=(5, 5), fontsize=9)
    if grid is None:
        ax.set_xlim(*box[0])
        ax.set_ylim(*box[1])
    if model.obstacles:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.85)
    names = _component_names(model)
    ax.set_xlabel("t" if one else names[0])
    ax.set_ylabel(names[0] if one else names[1])
    cost = "inf" if not np.isfinite(trace.cost) else f"{trace.cost:.6g}"
    ax.set_title(title or f"{model.name}: {len(trace.segments)} modes, cost {cost} ({trace.status})")
    if not model.obstacles and ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=7, framealpha=0.85)
    ax.set_aspect("equal" if grid is not None or model.obstacles else "auto")
    return finish(fig, path)
