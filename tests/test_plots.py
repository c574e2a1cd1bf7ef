"""Pictures a user can read (issue 16, item 3), checked through the Figure objects the API
returns: what a test can see without eyes.

- mazes: S and G present and drawn above the path and its markers; the goal cell shaded;
  the legend off the map; no colour used twice; a marker per step;
- phase planes: each surface in its mode's colour; the cost's target marked; the start in
  the legend; equal aspect where both axes are one quantity, not elsewhere; switch labels
  that do not overlap;
- the robustness picture: a right panel scaled to its data, predictions and runs told
  apart, a title quoting the mean spread the text prints.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import same_color, to_rgba
from matplotlib.patches import Rectangle

import mdl
from mdl.base.numbers import short
from mdl.plot.sets import cost_target
from mdl.plot.style import PALETTE, distinct, place_labels

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
MAZE45_BEST = "(north, go[3]) (east, go[5]) (south, go[2]) (east, go[2]) (north, go[8]) (east, go[2])"
PLANAR_BEST = "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5])"


@pytest.fixture(scope="module")
def maze45():
    return mdl.load(PROGRAMS / "maze45.mdl")


def drawn(fig):
    """The figure laid out and drawn in memory; its renderer, for window extents."""
    FigureCanvasAgg(fig)
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def paths(ax):
    """The lines that draw the run (two points or more), not markers or legend proxies."""
    return [line for line in ax.get_lines() if line.get_linestyle() not in ("None", "none", "")
            and np.isfinite(np.asarray(line.get_xdata(), dtype=float)).sum() >= 2]


def labels_do_not_overlap(fig, ax):
    renderer = drawn(fig)
    boxes = [t.get_window_extent(renderer) for t in ax.texts if t.get_text()]
    return not any(overlap(a, b) for a, b in itertools.combinations(boxes, 2))


def legend_is_off_the_data(fig, ax) -> bool:
    renderer = drawn(fig)
    legend = ax.get_legend()
    return legend is not None and not overlap(legend.get_window_extent(renderer), ax.get_window_extent(renderer))


# ---- mazes ------------------------------------------------------------------------------------
def test_a_maze_has_s_and_g_above_the_path_the_goal_cell_shaded_and_its_legend_off_the_map(maze45):
    trace = maze45.run(MAZE45_BEST)
    fig = maze45.plot(trace)
    ax = fig.axes[0]
    letters = {t.get_gid(): t for t in ax.texts if t.get_gid()}
    assert letters["grid-S"].get_text() == "S" and letters["grid-G"].get_text() == "G"
    top = max(line.get_zorder() for line in ax.get_lines())
    assert min(t.get_zorder() for t in letters.values()) > top
    goal = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_label() == "goal"]
    assert len(goal) == 1 and goal[0].get_xy() == (8.5, 8.5)  # the cell (9, 9)
    assert legend_is_off_the_data(fig, ax)
    assert labels_do_not_overlap(fig, ax)


def test_a_maze_is_coloured_by_law_one_colour_each_with_a_marker_per_step(maze45):
    trace = maze45.run(MAZE45_BEST)
    ax = maze45.plot(trace).axes[0]
    lines = paths(ax)
    colours = [to_rgba(line.get_color()) for line in lines]
    assert len(set(colours)) == len(colours)  # no colour twice in one picture
    assert [line.get_label() for line in lines] == ["north: modes 1, 5", "east: modes 2, 4, 6", "south: mode 3"]
    steps = sum(int(seg.duration) for seg in trace.segments)
    points = sum(int(np.isfinite(np.asarray(line.get_xdata(), dtype=float)).sum()) for line in lines)
    assert all(line.get_marker() not in (None, "None", "") for line in lines)
    assert points == steps + len(trace.segments)  # each mode: its steps + its first state


def test_a_long_run_of_one_step_modes_keeps_a_short_legend():
    maze = mdl.load(PROGRAMS / "maze.mdl")
    trace = maze.run("N E E E S E E N E E N N N N N N N N E E")
    ax = maze.plot(trace).axes[0]
    rows = [t.get_text() for t in ax.get_legend().get_texts()]
    assert rows[:3] == ["north: modes 1, 8, 11\u201318", "east: modes 2\u20134, 6, 7, 9, 10, 19, 20", "south: mode 5"]
    assert len(rows) == 5  # + goal, start
    line = paths(ax)[0]
    assert len(line.get_xdata()) >= 2 and line.get_marker() == "o"


# ---- phase planes -----------------------------------------------------------------------------
def test_a_phase_plane_has_surfaces_in_their_modes_colours_the_target_and_the_start(planar):
    trace = planar.run(PLANAR_BEST)
    fig = planar.plot(trace)
    ax = fig.axes[0]
    modes = {line.get_label(): line.get_color() for line in paths(ax)}
    surfaces = {line.get_label()[len("surface of "):]: line.get_color() for line in ax.get_lines()
                if line.get_label().startswith("surface of ")}
    assert len(surfaces) == 5
    for i, seg in enumerate(trace.segments, start=1):
        key = trace.modes[i - 1].interrupt.key
        assert same_color(surfaces[key], modes[f"{i}: {seg.mode}"])
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "start (1, 1)" in legend and "target of the cost (0, 0)" in legend
    target = next(line for line in ax.get_lines() if line.get_label().startswith("target"))
    assert list(target.get_xdata()) == [0.0] and list(target.get_ydata()) == [0.0]
    assert ax.get_aspect() == 1.0  # x[1] and x[2]: one quantity
    assert legend_is_off_the_data(fig, ax)
    assert labels_do_not_overlap(fig, ax)


def test_a_run_that_does_nothing_is_drawn_at_the_scale_of_its_start_and_target():
    problem = mdl.load(PROGRAMS / "planar_travel.mdl")
    ax = problem.plot(problem.run("")).axes[0]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x0 < 0 and x1 > 1 and y0 < 0 and y1 > 1 and x1 - x0 < 3  # the start (1, 1), the target (0, 0)


@pytest.mark.parametrize("name, target", [("unicycle", (4, 3)), ("continuous_maze", (9.5, 9.5))])
def test_a_run_that_stays_at_its_start_shows_the_goal_it_should_have_reached(name, target):
    problem = mdl.load(PROGRAMS / f"{name}.mdl")
    ax = problem.plot(problem.run("")).axes[0]
    rows = [t.get_text() for t in ax.get_legend().get_texts()]
    assert f"goal, round the target of the cost ({target[0]:g}, {target[1]:g})" in rows
    assert not any("outside the picture" in row for row in rows)
    assert ax.get_xlim()[1] > target[0] and ax.get_ylim()[1] > target[1]


def test_the_failed_mode_and_its_surface_are_red(planar):
    from mdl.sim.run_program import simulate

    trace = simulate(planar.model, planar.program("(k2, xi2[3]) (k1, xi2[5])"))  # xi2[5] never fires
    assert trace.segments[-1].cause not in ("interrupt", "noop")
    ax = planar.plot(trace).axes[0]
    failed = [line for line in ax.get_lines() if "chi-infinity" in line.get_label()]
    assert len(failed) == 1 and same_color(failed[0].get_color(), "tab:red")
    surface = [line for line in ax.get_lines() if line.get_label() == "surface of xi2[5]"]
    assert same_color(surface[0].get_color(), "tab:red")


def test_a_goal_disc_is_a_disc_and_close_switches_share_a_label():
    unicycle = mdl.load(PROGRAMS / "unicycle.mdl")
    trace = unicycle.run("(go, ran[1]) (left, aimed) (go, ran[1]) (go, ran[3])")
    fig = unicycle.plot(trace)
    ax = fig.axes[0]
    assert ax.get_aspect() == 1.0  # p[1], p[2] of the vector p
    assert "1, 2" in [t.get_text() for t in ax.texts]  # 1 and 2 are 0.06 apart
    assert labels_do_not_overlap(fig, ax)


ONE_STATE = """problem one
system continuous {
  state x = 1
  input u
  flow x' = u
}
law go: u = -x
interrupt late: t >= 1
modes (go, late)
cost { terminal: x^2 }
"""

TWO_QUANTITIES = """problem cart
system continuous {
  state pos = 0
  state vel = 1
  input a
  flow pos' = vel
  flow vel' = a
}
law brake: a = -vel
interrupt late: t >= 1
modes (brake, late)
cost { terminal: pos^2 + vel^2 }
"""


@pytest.mark.parametrize("text, program, axes", [(TWO_QUANTITIES, "(brake, late)", ("pos", "vel")),
                                                  (ONE_STATE, "(go, late)", ("t", "x"))],
                         ids=["position-velocity", "time-state"])
def test_axes_of_two_quantities_are_not_at_equal_aspect(text, program, axes):
    problem = mdl.load(text)
    ax = problem.plot(problem.run(program)).axes[0]
    assert ax.get_aspect() == "auto"
    assert (ax.get_xlabel(), ax.get_ylabel()) == axes


COUNTER = """problem counter
system discrete {
  state k = [0, 0]
  input u[2]
  next k = k + u
}
law up: u = [0, 1]
law right: u = [1, 0]
interrupt go[m in 1..4]: steps >= m
modes {up, right} * {go[1..4]}
cost { terminal: norm(k - [3, 3]) }
"""


def test_a_discrete_run_off_a_grid_has_a_marker_per_step():
    problem = mdl.load(COUNTER)
    trace = problem.run("(up, go[3]) (right, go[2]) (up, go[1])")
    ax = problem.plot(trace).axes[0]
    lines = paths(ax)
    assert [len(line.get_xdata()) for line in lines] == [int(seg.duration) + 1 for seg in trace.segments]
    assert all(line.get_marker() == "o" for line in lines)
    assert ax.get_aspect() == 1.0  # k[1], k[2] of one vector


# ---- the robustness picture -------------------------------------------------------------------
@pytest.fixture(scope="module")
def robust(planar):
    # The learned program: its last mode stops on x[1]^2 = delta^5, so the final states
    # spread along x[2] alone.
    report = planar.analyse(PLANAR_BEST, radius=1e-3, samples=60)
    from mdl.plot import plot_robust

    return report, plot_robust(planar.model, report)


def test_the_robust_title_quotes_the_mean_spread_of_the_text(robust):
    from mdl.ui.report import robust_text

    report, fig = robust
    quoted = f"spread mean {short(report.monte_carlo.spread_mean)}"
    assert quoted in robust_text(report)
    assert quoted in fig.axes[1].get_title()


def test_the_robust_right_panel_is_scaled_to_the_final_states(robust):
    report, fig = robust
    az = fig.axes[1]
    mc = report.monte_carlo
    ok = np.all(np.isfinite(mc.final_states), axis=1)
    y = mc.final_states[ok, 1]
    lo, hi = az.get_ylim()
    assert lo <= y.min() and y.max() <= hi
    assert hi - lo <= 10 * np.ptp(y)
    x = mc.final_states[ok, 0]
    lo, hi = az.get_xlim()
    assert lo <= x.min() and x.max() <= hi and hi - lo <= 10 * np.ptp(y)  # a line: the x window as wide


def test_a_cloud_along_x1_is_framed_along_x1(planar):
    # This program's last mode stops on x[2]^2 = delta^3: the final states differ in x[1].
    from mdl.plot import plot_robust

    report = planar.analyse("(k2, xi2[3]) (k1, xi1[3])", radius=1e-2, samples=30)
    az = plot_robust(planar.model, report).axes[1]
    mc = report.monte_carlo
    for values, (lo, hi) in zip(mc.final_states.T, (az.get_xlim(), az.get_ylim())):
        assert lo <= values.min() and values.max() <= hi
    ok = np.all(np.isfinite(mc.final_states), axis=1)
    assert az.get_xlim()[1] - az.get_xlim()[0] <= 10 * np.ptp(mc.final_states[ok, 0])


def test_the_robust_predictions_and_runs_are_told_apart(robust):
    _, fig = robust
    az = fig.axes[1]
    by = {line.get_label().split(" ")[0]: line for line in az.get_lines()}
    pred, runs = by["linear"], by["perturbed"]
    assert pred.get_marker() != runs.get_marker()
    assert not same_color(pred.get_color(), runs.get_markeredgecolor())
    assert legend_is_off_the_data(fig, az) and legend_is_off_the_data(fig, fig.axes[0])


# ---- the parts --------------------------------------------------------------------------------
def test_distinct_colours_never_repeat():
    for k in (1, len(PALETTE), len(PALETTE) + 1, 14, 15, 40):
        colours = [to_rgba(c) for c in distinct(k)]
        assert len(colours) == k and len(set(colours)) == k
    assert not any(same_color(c, "tab:red") or same_color(c, "tab:green") for c in distinct(14))


def test_labels_of_crowded_points_do_not_overlap():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 4))
    ax = fig.add_subplot()
    pts = np.array([[0, 0], [0.08, 0], [0.16, 0.02], [0.5, 0.5], [0.52, 0.53], [1, 1]])
    ax.plot(pts[:, 0], pts[:, 1], "s")
    ax.set_xlim(-0.2, 1.2)
    ax.set_ylim(-0.2, 1.2)
    place_labels(ax, pts, [str(i) for i in range(1, 7)])
    assert labels_do_not_overlap(fig, ax)
    texts = [t.get_text() for t in ax.texts]
    assert "4, 5" in texts  # points on top of each other share a label


@pytest.mark.parametrize("name, target", [("planar", (0, 0)), ("unicycle", (4, 3)), ("continuous_maze", (9.5, 9.5)),
                                          ("maze", None)])
def test_the_target_of_a_terminal_cost(name, target):
    model = mdl.load(PROGRAMS / f"{name}.mdl").model
    found = cost_target(model)
    assert (found is None) if target is None else np.allclose(found, target)


def test_a_flat_cloud_that_is_not_a_line_gets_its_axes_scaled_apart():
    from matplotlib.figure import Figure

    from mdl.plot.robust import frame_points

    az = Figure().add_subplot()
    pts = np.column_stack([np.linspace(0, 1, 20), 0.01 * np.sin(np.arange(20))])
    frame_points(az, pts)
    for values, (lo, hi) in zip(pts.T, (az.get_xlim(), az.get_ylim())):
        assert lo <= values.min() and values.max() <= hi and hi - lo <= 2 * np.ptp(values)
    assert any("scaled apart" in t.get_text() for t in az.texts)


def test_a_discrete_stock_and_day_is_drawn_against_time():
    """(stock, day) are two quantities: the stock over the steps says more than its plane."""
    problem = mdl.load("""
system discrete {
  state stock = 20
  state day = 0
  input order
  next stock = max(stock + order - 4, 0)
  next day = day + 1
}
law none: order = 0
law buy: order = 8
interrupt week: steps >= 7
modes (none, week), (buy, week)
cost { terminal: stock }
""")
    trace = problem.run("(buy, week) (none, week)")
    ax = problem.plot(trace).axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("steps", "stock")
    xs = np.concatenate([line.get_xdata() for line in ax.get_lines() if len(line.get_xdata()) > 2])
    assert xs.min() == 0 and xs.max() == 14  # two weeks of steps along the axis
