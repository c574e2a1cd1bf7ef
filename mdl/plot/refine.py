"""The picture of ``mdl refine``: the refined run drawn as ``mdl run`` draws it, the run
before refining over it in grey, dashed, with its switch points hollow."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model.ir import Model
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_program import Trace
from .style import MARK, legend_outside, point_text
from .trace import PLOT_RANGE, against_time, finish, plot_trace, trace_paths, trace_samples

ZOOM_BELOW = 0.05  # ends closer than this share of the picture get an inset


def plot_refine(model: Model, before: Trace, refined_model: Model, after: Trace, path: str | Path | None = None, *,
                ax=None, system: CompiledSystem | None = None):
    """Old and new trajectories in one picture; returns the Figure (saved when ``path``).

    ``model``/``before`` are the program as given, ``refined_model``/``after`` the refined
    text checked and run anew (so the legend names the new interrupts).
    """
    system = CompiledSystem.of(model, system)
    title = (f"{model.name or 'program'}: cost {before.cost:.6g} before (grey), {after.cost:.6g} refined")
    refined_system = CompiledSystem(refined_model)  # (milliseconds: the core is shared)
    fig = plot_trace(refined_model, after, None, title=title, ax=ax, system=refined_system)
    ax = fig.axes[0] if ax is None else ax
    paths = _plane(model, before, system)
    for i, q in enumerate(paths):
        ax.plot(q[:, 0], q[:, 1], "--", color="0.45", lw=1.2, zorder=4, label="before refining" if i == 0 else None)
        ax.plot([q[-1, 0]], [q[-1, 1]], "s", mfc="none", mec="0.3", ms=6, zorder=5)
    if paths and not model.grids:
        # The old run may leave the box drawn for the new one: widen it to both.
        pts = np.clip(np.vstack(paths), -PLOT_RANGE, PLOT_RANGE)
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.05 * np.maximum(hi - lo, 1e-9)
        ax.set_xlim(min(x0, lo[0] - pad[0]), max(x1, hi[0] + pad[0]))
        ax.set_ylim(min(y0, lo[1] - pad[1]), max(y1, hi[1] + pad[1]))
    after_paths = _plane(refined_model, after, refined_system) if paths else []
    if paths and after_paths:
        _ends(ax, paths[-1][-1], after_paths[-1][-1], before.cost, after.cost)
        _zoom(ax, paths, after_paths)
    legend_outside(ax)  # beside the axes: the runs fill them
    return finish(fig, path)


def _plane(model: Model, trace: Trace, system) -> list[np.ndarray]:
    """A run's completed modes in the picture's plane, as plot_trace draws them: (t, x)
    when the run is drawn against time, else its first two components."""
    if against_time(model):
        return [p[:, :2] for p in trace_samples(model, trace, system, failed=False) if len(p)]
    return [q[:, :2] for q in trace_paths(model, trace, system) if len(q)]


def _ends(ax, before, after, cost_before: float, cost_after: float) -> None:
    """Where each run ends, in the legend with its cost: refining moves the end, often by
    less than the picture shows."""
    ax.plot([before[0]], [before[1]], "D", mfc="none", mec="0.3", ms=7, zorder=6,
            label=f"end before {point_text(before)}, cost {cost_before:.6g}")
    ax.plot([after[0]], [after[1]], "D", color=MARK, ms=5, zorder=7,
            label=f"end refined {point_text(after)}, cost {cost_after:.6g}")


def _zoom(ax, before: list[np.ndarray], after: list[np.ndarray]) -> None:
    """An inset round the two ends when they lie closer than a twentieth of the picture:
    there the runs differ, and at the picture's scale they would look alike."""
    b, a = before[-1][-1], after[-1][-1]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    size = max(x1 - x0, y1 - y0)
    d = float(np.hypot(*(a - b)))
    if not (np.isfinite(d) and 0 < d < ZOOM_BELOW * size):
        return
    mid, half = (a + b) / 2, max(2.5 * d, 1e-12 * size)
    # The corner of the axes away from the ends, so the inset does not cover them.
    right = mid[0] < (x0 + x1) / 2
    top = mid[1] < (y0 + y1) / 2
    inset = ax.inset_axes([0.56 if right else 0.04, 0.56 if top else 0.04, 0.4, 0.4])
    for runs, style in ((before, dict(ls="--", color="0.45", lw=1.2)), (after, dict(ls="-", color=MARK, lw=1.0))):
        for q in runs:
            inset.plot(q[:, 0], q[:, 1], **style)
    inset.plot([b[0]], [b[1]], "D", mfc="none", mec="0.3", ms=7)
    inset.plot([a[0]], [a[1]], "D", color=MARK, ms=5)
    inset.set_xlim(mid[0] - half, mid[0] + half)
    inset.set_ylim(mid[1] - half, mid[1] + half)
    inset.text(0.5, 0.95, f"the ends, {d:.3g} apart", transform=inset.transAxes, ha="center", va="top", fontsize=7)
    inset.tick_params(labelsize=6)
    ax.indicate_inset_zoom(inset, edgecolor="0.5")


__all__ = ["plot_refine"]
