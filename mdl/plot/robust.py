"""The picture of a robustness report: the nominal run, and perturbed final states
against the ellipse the linear model predicts (the image of the ball under S)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model.ir import Model
from .trace import colours, finish, trace_paths
from ..sim.system import CompiledSystem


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
    the 1- and 3-sigma ellipses.
    """
    sens = report.sensitivity
    trace = sens.trace
    system = system if system is not None else CompiledSystem(model)
    if axes is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(12, 5.6))
        ax, az = fig.subplots(1, 2)
    else:
        ax, az = axes
        fig = ax.figure
    palette = colours()
    for i, (seg, p) in enumerate(zip(trace.segments, trace_paths(model, trace, system))):
        q = _plane(p)
        ax.plot(q[:, 0], q[:, 1], "-", color=palette[i % len(palette)], lw=1.8, label=f"{i + 1}: {seg.mode}")
    x0 = _plane(sens.x0[None, :])[0]
    ax.plot(*x0, "o", color="k", ms=6, zorder=5, label="x0")
    labels: dict[tuple[float, float], list[str]] = {}
    for sw in sens.switches:
        q = _plane(sw.state[None, :])[0]
        graze = sw.cause == "interrupt" and not sw.transversality >= sens.graze_tol
        ax.plot(*q, "X" if graze else "s", color="tab:red" if graze else "k", ms=9 if graze else 5, zorder=5,
                mec="k" if graze else None)
        labels.setdefault((float(q[0]), float(q[1])), []).append(
            f"{sw.index}" + (" (no-op)" if sw.cause == "noop" else ""))
    for q, text in labels.items():  # a no-op switches where the previous mode did: one label
        ax.annotate(", ".join(text), q, textcoords="offset points", xytext=(5, 5), fontsize=9)
    xf = _plane(sens.final_state[None, :])[0]
    ax.plot(*xf, "*", color="tab:red", ms=12, zorder=4, label="x_f")
    if any(sw.cause == "interrupt" and not sw.transversality >= sens.graze_tol for sw in sens.switches):
        ax.plot([], [], "X", color="tab:red", ms=8, label="grazing switch")
    k = len(sens.switches)
    ax.set_title(f"{model.name}: nominal run ({k} mode{'s' * (k != 1)})")
    _pad(ax)
    ax.legend(loc="best", fontsize=7, framealpha=0.85)
    _zoom(az, sens, report)
    for a in (ax, az):
        a.set_xlabel("x[1]")
        a.set_ylabel("x[2]" if sens.matrix.shape[0] > 1 else "")
    return finish(fig, path)


def _zoom(az, sens, report) -> None:
    mc = report.monte_carlo
    S, r = sens.matrix, report.radius
    centre = mc.nominal if mc is not None else sens.final_state
    finite_S = bool(np.all(np.isfinite(S)))
    if finite_S:
        if mc is not None and mc.distribution == "normal":
            for k, style in ((1, "-"), (3, "--")):
                e = ellipse(S, k * r, centre)
                az.plot(e[:, 0], e[:, 1], style, color="tab:blue", lw=1.5, label=f"linear model, {k} sigma")
        else:
            e = ellipse(S, r, centre)
            az.plot(e[:, 0], e[:, 1], "-", color="tab:blue", lw=1.5, label="S (ball of radius r): linear model")
    if mc is not None:
        ok = np.all(np.isfinite(mc.final_states), axis=1)
        if finite_S:
            pred = _plane(centre[None, :] + mc.deltas[ok] @ S.T)
            az.plot(pred[:, 0], pred[:, 1], "+", color="tab:blue", ms=5, alpha=0.4, zorder=2,
                    label="linear prediction x_f0 + S dx0")
        same = ok & ~mc.changed_runs
        q = _plane(mc.final_states[same])
        az.plot(q[:, 0], q[:, 1], ".", color="tab:orange", ms=4, zorder=3, label=f"perturbed runs ({same.sum()})")
        if mc.changed:
            p = _plane(mc.final_states[ok & mc.changed_runs])
            az.plot(p[:, 0], p[:, 1], ".", color="tab:purple", ms=4, zorder=3,
                    label=f"runs with another no-op pattern ({mc.changed})")
        q = _plane(mc.final_states[ok])
    c = _plane(centre[None, :])[0]
    az.plot(*c, "*", color="tab:red", ms=12, zorder=6, label="x_f (nominal)")
    if mc is not None and q.size:
        # Frame the runs that happened: where the linear model is wrong (grazing), its
        # ellipse runs off the frame rather than shrinking the cloud to a dot.
        pts = np.vstack([q, c[None, :]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        span = max(float(np.max(hi - lo)), 1e-12 * (1.0 + float(np.max(np.abs(c)))))
        mid = 0.5 * (lo + hi)
        az.set_xlim(mid[0] - 0.6 * span, mid[0] + 0.6 * span)
        az.set_ylim(mid[1] - 0.6 * span, mid[1] + 0.6 * span)
    title = f"final states, radius {r:.3g}"
    if mc is not None:
        title += f": spread/r {mc.spread_per_radius:.3g}, relative error {mc.relative_error:.2g}"
        if mc.chi:
            title += f", {mc.chi} chi-infinity"
    az.set_title(title, fontsize=10)
    az.legend(loc="best", fontsize=7, framealpha=0.85)
    az.set_aspect("equal", adjustable="box")
    az.ticklabel_format(useOffset=True, style="sci", scilimits=(-3, 3))


def _pad(ax) -> None:
    """Keep a flat run (a straight line) from being stretched over a range of 1e-12."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    span = max(x1 - x0, y1 - y0)
    for (lo, hi), setter in (((x0, x1), ax.set_xlim), ((y0, y1), ax.set_ylim)):
        if hi - lo < 0.05 * span:
            mid = 0.5 * (lo + hi)
            setter(mid - 0.1 * span, mid + 0.1 * span)
