"""The picture of ``mdl refine``: the refined run drawn as ``mdl run`` draws it, the run
before refining over it in grey, dashed, with its switch points hollow."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model.ir import Model
from ..sim.run_program import Trace
from ..sim.compile.compiled_system import CompiledSystem
from .trace import PLOT_RANGE, finish, plot_trace, trace_paths


def plot_refine(model: Model, before: Trace, refined_model: Model, after: Trace, path: str | Path | None = None, *,
                ax=None, system: CompiledSystem | None = None):
    """Old and new trajectories in one picture; returns the Figure (saved when ``path``).

    ``model``/``before`` are the program as given, ``refined_model``/``after`` the refined
    text checked and run anew (so the legend names the new interrupts).
    """
    system = system if system is not None else CompiledSystem(model)
    title = (f"{model.name or 'program'}: cost {before.cost:.6g} before (grey), {after.cost:.6g} refined")
    fig = plot_trace(refined_model, after, None, title=title, ax=ax)
    ax = fig.axes[0] if ax is None else ax
    if model.system.n == 1:
        return finish(fig, path)  # a one-state run is drawn against t: one run per picture
    paths = [q[:, :2] for q in trace_paths(model, before, system) if len(q)]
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
    if model.obstacles:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.85)
    else:
        ax.legend(loc="best", fontsize=7, framealpha=0.85)
    return finish(fig, path)


__all__ = ["plot_refine"]
