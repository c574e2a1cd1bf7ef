"""Pictures of runs: the phase plane with switch points and interrupt surfaces, grid mazes
(as the paper's Fig. 2) and continuous worlds with walls (as Fig. 5).

What a reader needs to find is marked in every picture: the start (in the legend), the
target of the cost (the goal set shaded, the point a terminal cost norm(x - c) aims at),
the order of the modes (numbered switch points, labels that do not cover each other) and
which colour is which mode (a legend outside the data; a maze colours by law, since a run
of forty one-step modes needs a key of four directions, not forty colours).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base.files import write_atomic
from ..model.ir import Model
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_mode import sample_segment
from ..sim.run_program import Trace
from .sets import cost_target, goal_patch, surface_colours, surfaces
from .starts import draw_start_runs, planes_points, start_planes
from .style import (
    FAILED,
    GOAL,
    MARK,
    distinct,
    equal_box,
    legend_outside,
    place_labels,
    point_text,
    set_title,
)

PLOT_RANGE = 1e150  # states beyond it are drawn at it


def new_axes(ax=None, figsize=(7, 6.2)):
    """(figure, axes): ``ax`` and its figure, or a new figure made without pyplot (no global
    state, no backend switched: it saves to a file, and a notebook shows it inline)."""
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.add_subplot()


def finish(fig, path: str | Path | None):
    """Save to PNG or SVG by the file's suffix (when a path is given); the figure.

    The picture is drawn in memory and then written atomically: a failed drawing leaves
    no file, and an old picture of the same name stays until the new one is complete."""
    if path is not None:
        fmt = Path(path).suffix[1:].lower() or "png"
        write_atomic(path, lambda fh: render(fig, fh, fmt))
    return fig


def render(fig, fh, fmt: str = "png") -> None:
    """Draw ``fig`` into the open binary file ``fh`` as ``fmt``: the ``--plot`` file's
    layout (a notebook's picture is the same)."""
    fig.tight_layout()
    fig.savefig(fh, format=fmt, bbox_inches="tight", pad_inches=0.15)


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


def _outlined(colour: str = "white", width: float = 3.0):
    """A halo round text, so that a letter reads on a wall, a path or a marker alike."""
    from matplotlib import patheffects

    return [patheffects.withStroke(linewidth=width, foreground=colour)]


def _grid_axes(ax, grid):
    """The cells (walls dark), the goal cell shaded, and S and G in the upper left corner
    of their cells, where the path (drawn through cell centres) and its markers are not."""
    from matplotlib.patches import Rectangle

    cells = grid.cells
    w, h = cells.shape
    ax.imshow(cells.T, origin="lower", cmap="Greys", vmin=0, vmax=1.4, extent=(-0.5, w - 0.5, -0.5, h - 0.5))
    ax.set_xticks(range(w))
    ax.set_yticks(range(h))
    ax.set_xticks(np.arange(-0.5, w, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, h, 1), minor=True)
    ax.grid(which="minor", color="0.8", lw=0.5)
    ax.tick_params(which="minor", length=0)
    if grid.goal is not None:
        ax.add_patch(Rectangle((grid.goal[0] - 0.5, grid.goal[1] - 0.5), 1, 1, facecolor=GOAL, alpha=0.35,
                               edgecolor=GOAL, lw=1.2, zorder=1, label="goal"))
    for cell, letter in ((grid.start, "S"), (grid.goal, "G")):
        if cell is not None:
            ax.text(cell[0] - 0.42, cell[1] + 0.42, letter, ha="left", va="top", fontsize=11, weight="bold",
                    color=MARK, zorder=8, path_effects=_outlined(), gid=f"grid-{letter}")


def _obstacle_axes(ax, model: Model):
    from matplotlib.patches import Polygon

    for ob in model.obstacles.values():
        for poly in ob.polygons:
            ax.add_patch(Polygon(poly, closed=True, facecolor="0.35", edgecolor="0.2", alpha=0.9))


def same_quantity(model: Model) -> bool:
    """Whether the picture's two axes measure one quantity (the first two components of
    one vector state, a grid cell, a position among walls): then one unit is one length on
    both, and a disc is drawn as a disc."""
    if model.grids or model.obstacles:
        return model.system.n >= 2
    first = model.system.states[0] if model.system.states else None
    return first is not None and len(first.shape) == 1 and first.size >= 2


def against_time(model: Model) -> bool:
    """Whether a run is drawn against time (steps) rather than in the plane of its first
    two components: a one-state system, and a discrete one whose first two components are
    not one quantity (a stock and a day: its plane says less than the stock over time)."""
    n = model.system.n
    return n == 1 or (not model.system.continuous and not same_quantity(model))


def component_names(model: Model) -> list[str]:
    """The state's components as MDL names them: x[1], x[2] for a vector, the name alone
    for a scalar state."""
    names = []
    for v in model.system.states:
        size = int(np.prod(v.shape)) if v.shape else 1
        names += [f"{v.name}[{k}]" for k in range(1, size + 1)] if v.shape else [v.name]
    return names


def _ranges(numbers: list[int]) -> str:
    """1, 8, 11-18: the mode numbers of a family, runs of three or more as a range."""
    out, i = [], 0
    while i < len(numbers):
        j = i
        while j + 1 < len(numbers) and numbers[j + 1] == numbers[j] + 1:
            j += 1
        out += [f"{numbers[i]}\u2013{numbers[j]}"] if j - i >= 2 else [str(k) for k in numbers[i:j + 1]]
        i = j + 1
    return ", ".join(out)


def _box(plane, ended, start, extra: list[np.ndarray]):
    """The plotted box ((x0, x1), (y0, y1)): the completed modes, the start, ``extra``
    points (walls, the target), and the failed mode as far as it stays near the rest."""
    finite = np.vstack([q for q, ok in zip(plane, ended) if ok] + [start[None, :]])
    if plane and not ended[-1] and len(plane[-1]):
        # The mode that failed is drawn as far as it stays near the rest of the run: a
        # divergence to 1e40 must not shrink the whole picture to a point.
        lo, hi = finite.min(axis=0), finite.max(axis=0)
        reach = 10 * np.maximum(hi - lo, np.maximum(1.0, np.abs(np.concatenate([lo, hi])).max()))
        near = np.all(np.abs(plane[-1] - (lo + hi) / 2) <= reach, axis=1)
        finite = np.vstack([finite, plane[-1][near]])
    finite = np.vstack([finite] + [e.reshape(-1, 2) for e in extra])
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    scale = np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))  # the pad of a point is relative to where it is
    # A run that does not move along an axis (no mode, or a mode along the other axis)
    # gets a unit window there; any extent at all is drawn as the shape it has.
    flat = hi - lo <= 1e-12 * scale
    pad = np.where(flat, 0.5 * scale, 0.08 * np.maximum(hi - lo, 1e-9 * scale) + 1e-9 * scale)
    return (lo[0] - pad[0], hi[0] + pad[0]), (lo[1] - pad[1], hi[1] + pad[1])


def _within(point, box) -> bool:
    return all(lo <= v <= hi for v, (lo, hi) in zip(point, box))


def _near_target(target, plane, ended, start) -> bool:
    """Whether the target lies near enough to the run to join its box (within three times
    the run's own extent, at least 1): a far target is named in the legend, not drawn.  A
    run that stays at its start (no mode, or modes that end at once) has no extent to
    lose, and shows where it should have gone."""
    pts = np.vstack([q for q, ok in zip(plane, ended) if ok and len(q)] + [start[None, :]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    if np.all(hi == lo):
        return True
    size = max(float(np.max(hi - lo)), 1.0)
    return bool(np.all(target >= lo - 3 * size) and np.all(target <= hi + 3 * size))


def _figsize(box, equal: bool, rows: int):
    """Inches for a new figure: room for the legend on the right, and at equal aspect the
    data area shaped as the box (no wide empty margins round a flat picture)."""
    (x0, x1), (y0, y1) = box
    w, h = 6.0, 5.2
    if equal:
        ratio = (y1 - y0) / (x1 - x0)
        w, h = (6.0, 6.0 * ratio) if ratio <= 1 else (6.0 / ratio, 6.0)
    h = max(h, 0.19 * rows + 0.4, 2.4)  # the legend's rows fit beside the axes
    return w + 2.8, h + 1.1


def _segment_colours(trace: Trace, ended, grid) -> tuple[list[str], dict[str, list[int]]]:
    """A colour per segment, and the families (law to segment numbers) when coloured by law.

    In a maze the modes are coloured by their law (the direction), one colour a law;
    elsewhere one colour a mode.  A failed mode is red in both."""
    k = len(trace.segments)
    if grid is None:
        return [c if i >= len(ended) or ended[i] else FAILED for i, c in enumerate(distinct(k))], {}
    families: dict[str, list[int]] = {}
    for i, mode in enumerate(trace.modes[:k]):
        if i < len(ended) and ended[i]:
            families.setdefault(mode.law.key, []).append(i)
    by_law = dict(zip(families, distinct(len(families))))
    return [by_law.get(mode.law.key, FAILED) for mode in trace.modes[:k]], families


def _draw_families(ax, plane, families, colours, marker):
    """One line a law through all its modes (broken between them), labelled with the mode
    numbers: a legend row a direction, however long the run."""
    for law, members in families.items():
        parts = []
        for i in members:
            parts += [plane[i], np.full((1, 2), np.nan)]
        q = np.vstack(parts[:-1])
        ax.plot(q[:, 0], q[:, 1], "-", color=colours[members[0]], lw=2, marker=marker, ms=3.5, zorder=3,
                label=f"{law}: mode{'s' * (len(members) > 1)} {_ranges([i + 1 for i in members])}")


def _draw_segments(ax, trace, plane, ended, colours, marker, families):
    """The completed modes (unless drawn by family), then the failed one dashed red to its
    last finite state, marked x."""
    for i, (seg, q, ok) in enumerate(zip(trace.segments, plane, ended)):
        if ok and not families:
            ax.plot(q[:, 0], q[:, 1], "-", color=colours[i], lw=2, marker=marker, ms=3.5, zorder=3,
                    label=f"{i + 1}: {seg.mode}")
        elif not ok:
            ax.plot(q[:, 0], q[:, 1], "--", color=FAILED, lw=1.5, marker=marker, ms=3, zorder=3,
                    label=f"{i + 1}: {seg.mode}, chi-infinity ({seg.cause})")
            if len(q):
                ax.plot([q[-1, 0]], [q[-1, 1]], "x", color=FAILED, ms=9, mew=2, zorder=6)


def _frame(model: Model, plane, ended, start, grid, extra=()):
    """(box, target, near, equal): the plotted box, the cost's target (or None) and
    whether it is near enough to be drawn, and whether both axes share one scale;
    ``extra`` points join the box (the runs from a start set)."""
    one = against_time(model)
    target = None if grid is not None or one else cost_target(model)
    walls = list(extra)
    if model.obstacles and model.system.n >= 2:
        # Show the world, not just the path: the walls' extent joins the box.
        walls += [poly for ob in model.obstacles.values() for poly in ob.polygons]
    box = _box(plane, ended, start, walls)
    near = target is not None and (_within(target, box) or _near_target(target, plane, ended, start))
    if near:
        box = _box(plane, ended, start, walls + [target])
    equal = same_quantity(model)
    if equal and grid is None:
        box = equal_box(box)
    elif grid is not None:  # the whole map, and the run where it leaves the map
        w, h = grid.cells.shape
        pts = np.vstack([q for q in plane if len(q)] + [start[None, :]])
        inside = np.all((pts >= -0.5) & (pts <= np.array([w, h]) - 0.5))
        box = ((-0.5, w - 0.5), (-0.5, h - 0.5)) if inside else (
            (min(-0.5, box[0][0]), max(w - 0.5, box[0][1])), (min(-0.5, box[1][0]), max(h - 0.5, box[1][1])))
    return box, target, near, equal


def _marks(ax, trace: Trace, plane, ended, start, target, near: bool) -> list:
    """The start and the target of the cost (both in the legend) and the switch points;
    returns the switch points, (mode number, state) each."""
    ax.plot([start[0]], [start[1]], "o", color=MARK, ms=7, zorder=6, label=f"start {point_text(trace.x0[:2])}")
    if target is not None:
        shown = "" if near else ", outside the picture"
        ax.plot([target[0]] if near else [], [target[1]] if near else [], "P", color=MARK, mfc="none", ms=10,
                mew=1.2, zorder=6, label=f"target of the cost {point_text(target)}{shown}")
    switches = [(i, q[-1]) for i, (q, ok) in enumerate(zip(plane, ended), start=1) if ok and len(q)]
    if switches:
        pts = np.array([q for _, q in switches])
        ax.plot(pts[:, 0], pts[:, 1], "s", color=MARK, ms=5, zorder=5, ls="none")
    return switches


def _axes_text(ax, model: Model, trace: Trace, title: str | None, over=None) -> None:
    names = component_names(model)
    one = against_time(model)
    ax.set_xlabel(("t" if model.system.continuous else "steps") if one else names[0])
    ax.set_ylabel(names[0] if one else names[1])
    cost = "inf" if not np.isfinite(trace.cost) else f"{trace.cost:.6g}"
    if over is not None:
        cost += f" from x0; {over.objective} {over.value:.6g} over {over.size} starts"
    set_title(ax, title or f"{model.name}: {len(trace.segments)} modes, cost {cost} ({trace.status})")


# One function: the picture's layers in the order they stack, each a call of its own.
def plot_trace(model: Model, trace: Trace, path: str | Path | None = None, *, title: str | None = None, ax=None,
               system: CompiledSystem | None = None, over=None):
    """Draw one run into ``ax`` (or a new figure), and to PNG or SVG when ``path`` is given.

    Returns the matplotlib Figure.  ``system`` reuses the model compiled by the caller.
    A discrete run has a marker at every step; switch points are black squares numbered
    by the mode that ends there.  ``over`` (a ``learn.starts.OverStarts``) draws the same
    program's runs from every start of the set under the run from x0 (plot/starts.py).
    """
    system = CompiledSystem.of(model, system)
    samples = trace_samples(model, trace, system)
    ended = [seg.cause in ("interrupt", "noop") for seg in trace.segments[:len(samples)]]
    # The plane of the picture: the first two state components, or (t, x) for one state.
    one = against_time(model)
    # Clipped where matplotlib's transforms and tick arithmetic still hold (a start at 1e308
    # has an extent that overflows): the picture of such a run is its shape, not its digits.
    plane = [np.clip(p[:, :2] if one else p[:, 1:3], -PLOT_RANGE, PLOT_RANGE) for p in samples]
    grid = next(iter(model.grids.values()), None) if model.system.n == 2 else None
    start = np.clip(np.array([0.0, trace.x0[0]]) if one else np.asarray(trace.x0[:2], dtype=float),
                    -PLOT_RANGE, PLOT_RANGE)

    def plane_of(p):
        return np.clip(p[:, :2] if one else p[:, 1:3], -PLOT_RANGE, PLOT_RANGE)

    runs, shown = [], None
    if over is not None:
        shown, runs = start_planes(model, trace, over, system, lambda run: trace_samples(model, run, system),
                                   plane_of)
    box, target, near, equal = _frame(model, plane, ended, start, grid, planes_points(runs))
    colours, families = _segment_colours(trace, ended, grid)
    rows = (len(families) if grid is not None else 2 * len(trace.segments)) + 4
    own = ax is None
    fig, ax = new_axes(ax, figsize=_figsize(box, equal, rows))
    if grid is not None:
        _grid_axes(ax, grid)
    if model.obstacles:
        _obstacle_axes(ax, model)
    marker = "o" if not model.system.continuous else None
    if over is not None:
        starts = over.starts[shown]
        starts_plane = np.column_stack([np.zeros(len(starts)), starts[:, 0]]) if one else starts[:, :2]
        draw_start_runs(ax, runs, np.clip(starts_plane, -PLOT_RANGE, PLOT_RANGE), colours, len(shown), over.size)
    _draw_families(ax, plane, families, colours, marker)
    _draw_segments(ax, trace, plane, ended, colours, marker, families)
    held = False  # whether the goal holds the target, and so marks it
    if grid is None and not one:
        if not model.obstacles:
            surfaces(ax, model, trace, system, box, surface_colours(trace, colours))
        held = goal_patch(ax, model, system, box, target if near else None)
    switches = _marks(ax, trace, plane, ended, start, None if held else target, near)
    ax.set_xlim(*box[0])
    ax.set_ylim(*box[1])
    ax.set_aspect("equal" if equal else "auto", adjustable="box")
    _axes_text(ax, model, trace, title, over)
    legend_outside(ax)
    if own:
        fig.tight_layout()  # the labels are placed on the final layout
    if switches:
        steps = np.vstack([q for q, ok in zip(plane, ended) if ok] + [start[None, :]])
        place_labels(ax, np.array([q for _, q in switches]), [str(i) for i, _ in switches],
                     avoid=np.vstack([steps] + ([target[None, :]] if near else [])))
    return finish(fig, path)
