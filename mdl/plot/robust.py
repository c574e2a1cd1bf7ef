"""The picture of a robustness report: the nominal run, and perturbed final states
against the ellipse the linear model predicts (the image of the ball under S).

The right panel is scaled to the final states that happened, so that the cloud fills it;
the linear predictions are blue crosses, the runs hollow orange circles round them (a
good linear model puts a cross in every circle); its title quotes the spread as the text
report does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base.numbers import short
from ..model.ir import Model
from ..sim.compile.compiled_system import CompiledSystem
from .style import FAILED, MARK, PALETTE, distinct, equal_box, place_labels, set_title
from .trace import component_names, finish, same_quantity, trace_paths


def _plane(v: np.ndarray) -> np.ndarray:
    """The first two coordinates of (K, n) points; a 1-D state is drawn on a line."""
    return v[:, :2] if v.shape[1] >= 2 else np.column_stack([v[:, 0], np.zeros(len(v))])


def ellipse(S: np.ndarray, radius: float, centre: np.ndarray, points: int = 200) -> np.ndarray:
    """Boundary (points, 2) of P S B_radius + centre, P the projection on the first two
    coordinates: the ellipse whose shape matrix is radius^2 (P S)(P S)^T."""
    PS = _plane(S.T).T  # (2, n)
    w, V = np.linalg.eigh(PS @ PS.T)
    L = V * np.sqrt(np.maximum(w, 0.0))  # L L^T = (P S)(P S)^T
    th = np.linspace(0.0, 2.0 * np.pi, points)
    return _plane(centre[None, :])[0] + radius * (np.column_stack([np.cos(th), np.sin(th)]) @ L.T)


def plot_robust(model: Model, report, path: str | Path | None = None, *, axes=None,
                system: CompiledSystem | None = None):
    """Two panels: the nominal run with its switch points; the final states zoomed in.

    Draws into ``axes`` (two Axes) or a new figure, and to PNG or SVG when ``path`` is
    given (by its suffix); returns the Figure.  The right panel shows the perturbed final
    states (Monte Carlo), their linear predictions x_f0 + S dx0, and the predicted
    region: for a uniform ball the image of the ball under S, for normal perturbations
    the 1- and 3-sigma ellipses.  The legends sit below the panels, off the data.
    """
    system = CompiledSystem.of(model, system)
    own = axes is None
    if own:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(13, 6.4))
        ax, az = fig.subplots(1, 2)
    else:
        ax, az = axes
        fig = ax.figure
    drawn = _nominal(ax, model, report.sensitivity, system)
    _zoom(az, report.sensitivity, report)
    names = component_names(model)
    for a in (ax, az):
        a.set_xlabel(names[0])
        a.set_ylabel(names[1] if len(names) > 1 else "")
        _legend_below(a)
    if own:
        fig.tight_layout()  # the labels are placed on the final layout
    _switch_labels(ax, report.sensitivity, drawn)
    return finish(fig, path)


def _legend_below(ax) -> None:
    """The legend under the axes' labels: a fixed distance in points (``borderaxespad``, in
    font sizes), not a fraction of the axes, which a flat panel at equal aspect makes small."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), borderaxespad=4.6, ncol=2, fontsize=8,
                  framealpha=0.9)


def _grazes(sw, sens) -> bool:
    return sw.cause == "interrupt" and not sw.transversality >= sens.graze_tol


def _nominal(ax, model: Model, sens, system: CompiledSystem) -> np.ndarray:
    """The nominal run: a colour a mode, the start, the switch points (a grazing one as a
    red X) and the final state x_f; equal aspect where the axes are one quantity.
    Returns the points drawn, (K, 2), for the labels to keep clear of."""
    trace = sens.trace
    palette = distinct(len(trace.segments))
    drawn = [_plane(sens.x0[None, :]), _plane(sens.final_state[None, :])]
    for i, (seg, p) in enumerate(zip(trace.segments, trace_paths(model, trace, system))):
        q = _plane(p)
        drawn.append(q)
        ax.plot(q[:, 0], q[:, 1], "-", color=palette[i], lw=1.8, label=f"{i + 1}: {seg.mode}")
    x0 = _plane(sens.x0[None, :])[0]
    ax.plot(*x0, "o", color=MARK, ms=7, zorder=5, label=f"start x0 ({short(x0[0], 4)}, {short(x0[1], 4)})")
    for sw in sens.switches:
        q = _plane(sw.state[None, :])[0]
        graze = _grazes(sw, sens)
        ax.plot(*q, "X" if graze else "s", color=FAILED if graze else MARK, ms=9 if graze else 5, zorder=5,
                mec=MARK if graze else None)
    xf = _plane(sens.final_state[None, :])[0]
    ax.plot(*xf, "*", color=FAILED, ms=12, zorder=4, label="x_f")
    if any(_grazes(sw, sens) for sw in sens.switches):
        ax.plot([], [], "X", color=FAILED, ms=8, label="grazing switch")
    k = len(sens.switches)
    set_title(ax, f"{model.name}: nominal run ({k} mode{'s' * (k != 1)})")
    if same_quantity(model) and sens.matrix.shape[0] > 1:
        xs, ys = equal_box((ax.get_xlim(), ax.get_ylim()))
        ax.set_xlim(*xs)
        ax.set_ylim(*ys)
        ax.set_aspect("equal", adjustable="box")
    else:
        _pad(ax)
    return np.vstack(drawn)


def _switch_labels(ax, sens, drawn: np.ndarray) -> None:
    """Number the switch points (a no-op switches where the previous mode did: one label),
    on the final layout, clear of each other and of the markers."""
    if not sens.switches:
        return
    pts = _plane(np.array([sw.state for sw in sens.switches]))
    texts = [f"{sw.index}" + (" (no-op)" if sw.cause == "noop" else "") for sw in sens.switches]
    place_labels(ax, pts, texts, avoid=drawn)


def _zoom(az, sens, report) -> None:
    """Final states: the region and the points of the linear model, and the runs."""
    mc = report.monte_carlo
    S, r = sens.matrix, report.radius
    centre = mc.nominal if mc is not None else sens.final_state
    finite_S = bool(np.all(np.isfinite(S)))
    predicted, runs = PALETTE[0], PALETTE[1]  # the model's region and points in one colour, the runs in another
    if finite_S:
        # The region light and thin, so that the model's points (crosses, same hue) stand out on it.
        if mc is not None and mc.distribution == "normal":
            for k, style in ((1, "-"), (3, "--")):
                e = ellipse(S, k * r, centre)
                az.plot(e[:, 0], e[:, 1], style, color=predicted, lw=0.8, alpha=0.6, label=f"linear model, {k} sigma")
        else:
            e = ellipse(S, r, centre)
            az.fill(e[:, 0], e[:, 1], color=predicted, alpha=0.08, lw=0)
            az.plot(e[:, 0], e[:, 1], "-", color=predicted, lw=0.8, alpha=0.6,
                    label="S (ball of radius r): linear model")
    q = np.empty((0, 2))
    if mc is not None:
        ok = np.all(np.isfinite(mc.final_states), axis=1)
        if finite_S:
            pred = _plane(centre[None, :] + mc.deltas[ok] @ S.T)
            az.plot(pred[:, 0], pred[:, 1], "+", color=predicted, ms=6, mew=1.0, zorder=3, ls="none",
                    label="linear prediction x_f0 + S dx0")
        same = ok & ~mc.changed_runs
        p = _plane(mc.final_states[same])
        az.plot(p[:, 0], p[:, 1], "o", mfc="none", mec=runs, ms=6, mew=1.0, zorder=2, ls="none",
                label=f"perturbed runs ({same.sum()})")
        if mc.changed:
            p = _plane(mc.final_states[ok & mc.changed_runs])
            az.plot(p[:, 0], p[:, 1], "D", mfc="none", mec=PALETTE[2], ms=6, zorder=2, ls="none",
                    label=f"runs with another no-op pattern ({mc.changed})")
        q = _plane(mc.final_states[ok])
    c = _plane(centre[None, :])[0]
    az.plot(*c, "*", color=FAILED, ms=12, zorder=6, label="x_f (nominal)")
    if q.size:
        frame_points(az, np.vstack([q, c[None, :]]))
    title = f"final states, radius {short(r, 3)}"
    if mc is not None:
        title += (f": spread mean {short(mc.spread_mean)}, max {short(mc.spread_max)}; "
                  f"relative error {short(mc.relative_error, 3)}")
        if mc.chi:
            title += f", {mc.chi} chi-infinity"
    set_title(az, title, fontsize=10)
    az.ticklabel_format(useOffset=True, style="sci", scilimits=(-3, 3))


def frame_points(az, pts: np.ndarray) -> None:
    """Limits round the runs that happened (where the linear model is wrong, grazing, its
    ellipse runs off the frame rather than shrinking the cloud to a dot).

    Both axes share one scale while the cloud's extents are within 5 to 1, and where one
    extent is nothing beside the other (below 1e-6 of it: the final states lie on a
    surface, as where the last mode stops on x[1]^2 = c), since there is no extent to
    scale to.  A cloud flat but not degenerate gets each axis scaled to its own extent,
    said in the panel, since at one scale it would be drawn as a line.
    """
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid = 0.5 * (lo + hi)
    ext = np.maximum(hi - lo, 1e-12 * (1.0 + float(np.max(np.abs(mid)))))
    if ext.max() <= 5 * ext.min() or ext.min() < 1e-6 * ext.max():
        ext[:] = ext.max()
        az.set_aspect("equal", adjustable="box")
    else:
        az.text(0.01, 0.01, "axes scaled apart (the cloud is flat)", transform=az.transAxes, fontsize=7,
                color="0.35", ha="left", va="bottom")
    az.set_xlim(mid[0] - 0.6 * ext[0], mid[0] + 0.6 * ext[0])
    az.set_ylim(mid[1] - 0.6 * ext[1], mid[1] + 0.6 * ext[1])


def _pad(ax) -> None:
    """Keep a flat run (a straight line) from being stretched over a range of 1e-12."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    span = max(x1 - x0, y1 - y0)
    for (lo, hi), setter in (((x0, x1), ax.set_xlim), ((y0, y1), ax.set_ylim)):
        if hi - lo < 0.05 * span:
            mid = 0.5 * (lo + hi)
            setter(mid - 0.1 * span, mid + 0.1 * span)
