"""A program's runs from every start of a start set, drawn under the run from x0.

Each start's run is a thin line, coloured per mode as the nominal run is (mode i has
the same colour from every start), its start a small hollow dot; the run from x0 is drawn
on top by ``plot_trace``. A set of more than ``MAX_RUNS`` starts is drawn by an evenly
spaced ``MAX_RUNS`` of them (the picture says so).
"""

from __future__ import annotations

import numpy as np

from ..learn.starts import OverStarts
from ..model.ir import Model
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.run_program import Trace, simulate
from .style import MARK

MAX_RUNS = 200


def start_planes(model: Model, trace: Trace, over: OverStarts, system: CompiledSystem, samples, plane_of):
    """(the starts drawn, their planes, per start the planes of its segments and whether
    each ended): ``samples(trace)`` samples a run, ``plane_of`` maps samples to the plane."""
    pick = np.unique(np.linspace(0, over.size - 1, min(over.size, MAX_RUNS)).round().astype(int))
    runs = []
    for i in pick:
        run = simulate(model, trace.modes, over.starts[i], system=system)
        planes = [plane_of(p) for p in samples(run)]
        runs.append((planes, [s.cause in ("interrupt", "noop") for s in run.segments[:len(planes)]]))
    return pick, runs


def draw_start_runs(ax, runs, starts_plane: np.ndarray, colours: list[str], shown: int, total: int) -> None:
    """Thin lines per start and mode (a failed mode dashed), and the starts as dots."""
    for planes, ended in runs:
        for i, (q, ok) in enumerate(zip(planes, ended)):
            if len(q):
                ax.plot(q[:, 0], q[:, 1], "-" if ok else "--", color=colours[i] if i < len(colours) else "grey",
                        lw=0.6, alpha=0.45, zorder=2)
    what = f"{total} starts" if shown == total else f"{shown} of {total} starts"
    ax.plot(starts_plane[:, 0], starts_plane[:, 1], "o", color=MARK, mfc="none", ms=3, mew=0.6, alpha=0.7, zorder=4,
            ls="none", label=f"runs from {what}")


def planes_points(runs) -> list[np.ndarray]:
    """Every point of the runs that ended (for the picture's frame)."""
    return [q for planes, ended in runs for q, ok in zip(planes, ended) if ok and len(q)]


__all__ = ["MAX_RUNS", "draw_start_runs", "planes_points", "start_planes"]
