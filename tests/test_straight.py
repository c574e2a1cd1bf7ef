"""mdl/sim/run_straight.py (planned by mdl/sim/compile/straight_plan.py): modes at constant
velocity through walls, in closed form, against the compiled core (which cuts its steps
where the running cost jumps), and the continuous maze of the paper's Fig. 5 that they make
cheap to learn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mdl
from mdl.sim import run_mode, run_straight
from mdl.sim.core.constants import DIVERGED, INTERRUPT, TIME_LIMIT

ROOT = Path(__file__).resolve().parent.parent
MAZE = ROOT / "programs" / "continuous_maze.mdl"

# Boxes and a triangle (the edge-by-edge path), overlapping, a clock over two coordinates of
# three, a running cost with two tests and a branch that holds in both.
WORLD = """problem world
system continuous {
  state p = [0, 0]
  state h = 0
  input u[2]
  flow p' = u
  flow h' = 1
  clock odo = distance(p)
}
obstacle boxes = rect([1, -1], [2, 3]), rect([1.5, 0.5], [4, 1]), rect([-3, -3], [-2, 3])
obstacle tri = polygon([0, 2], [3, 5], [-2, 4])
law ne: u = [1, 0.6]
law w: u = [-2, 0]
law up: u = [0, 1.5]
interrupt ran[j in 1..4]: odo >= j
interrupt wait: t > 2.5
modes {ne, w, up} * {ran[1..4], wait}
cost {
  running: if inside(p, boxes) then (if inside(p, tri) then 7 else 20) else if inside(p, tri) then 3 else 1
}
simulate { max_step: 0.02 }
"""


def outcomes(problem, X):
    model = problem.model
    for cm in problem.system.modes:
        assert cm.straight is not None, cm.mode.key
        fast = run_straight.run(cm.straight, X, model.simulate.time_limit, model.simulate.divergence)
        with np.errstate(all="ignore"):
            core = run_mode._run_core(cm, X, model.simulate)
        yield cm, fast, core


@pytest.mark.parametrize("source, rows", [pytest.param(MAZE, 40, marks=pytest.mark.slow), (WORLD, 120)])
def test_closed_form_agrees_with_the_compiled_core(source, rows):
    problem = mdl.load(source) if isinstance(source, Path) else mdl.load(source, file="<world>")
    n = problem.model.system.n
    rng = np.random.default_rng(3)
    X = rng.uniform(-3, 11 if n == 2 else 5, size=(rows, n))
    for cm, fast, core in outcomes(problem, X):
        assert np.array_equal(fast["cause"], core["cause"]) and (fast["cause"] == INTERRUPT).all()
        assert np.allclose(fast["tau"], core["tau"], rtol=0, atol=1e-10)
        assert np.allclose(fast["x"], core["x"], rtol=0, atol=1e-10)
        assert np.allclose(fast["rate"], core["rate"], rtol=1e-12)
        # The core cuts its steps at a jump to 1e-9 and sees features down to 1/16 of a step
        # (WORLD's max_step is small for it: at 0.1 it misses a sliver of the triangle 0.006
        # thick that the closed form finds); the closed form is exact.
        assert np.allclose(fast["cost"], core["cost"], rtol=0, atol=1e-5), cm.mode.key


def test_costs_by_hand():
    problem = mdl.load(WORLD, file="<world>")
    cm = next(c for c in problem.system.modes if c.mode.key == "(w, wait)")
    out = run_straight.run(cm.straight, np.array([[0.0, 0.0, 0.0], [3.0, 0.75, 0.0]]), 100.0, 1e40)
    # From the origin west at speed 2 for 2.5: 5 units, 1 of them (x in [-3, -2]) in a box.
    assert out["cost"][0] == pytest.approx(2.5 + 19 * 0.5, abs=1e-12)
    # From (3, 0.75): inside the second box from x = 3 down to 1.5 (0.75 s), then the first
    # box until x = 1 (0.25 s), then free.
    assert out["cost"][1] == pytest.approx(2.5 + 19 * 1.0, abs=1e-12)
    assert out["x"][1] == pytest.approx([-2.0, 0.75, 2.5])


def test_a_mode_that_never_moves_ends_at_the_time_limit():
    text = MAZE.read_text(encoding="utf-8").replace("(still, wait)", "(still, go[1])")
    problem = mdl.load(text, file=str(MAZE))
    cm = next(c for c in problem.system.modes if c.mode.key == "(still, go[1])")
    out = run_straight.run(cm.straight, np.array([[0.5, 0.5]]), 100.0, 1e40)
    assert out["cause"][0] == TIME_LIMIT and out["tau"][0] == 100 and np.isinf(out["cost"][0])


@pytest.mark.parametrize("name", ["planar", "planar_travel", "unicycle"])
def test_only_modes_with_walls_take_the_closed_form(name):
    problem = mdl.load(ROOT / "programs" / f"{name}.mdl")
    assert all(cm.straight is None for cm in problem.system.modes)


def test_a_state_interrupt_or_a_moving_field_keeps_the_core():
    text = MAZE.read_text(encoding="utf-8")
    state_guard = mdl.load(text.replace("interrupt wait: t >= 1", "interrupt wait: p[1] > 3"), file=str(MAZE))
    assert next(c for c in state_guard.system.modes if c.mode.key == "(still, wait)").straight is None
    turning = mdl.load(text.replace("law still: u = [0, 0]", "law still: u = [0, 1] - p"), file=str(MAZE))
    assert next(c for c in turning.system.modes if c.mode.key == "(still, wait)").straight is None


@pytest.mark.slow
def test_the_continuous_maze_reaches_the_goal_without_touching_a_wall():
    problem = mdl.load(MAZE)
    r = problem.learn(method="dp")
    assert r.optimal and r.trace.status == "goal"
    assert r.cost == pytest.approx(22, abs=1e-9)  # 22 units at cost 1: no time in a wall
    assert [m.key for m in r.program] == ["(north, go[3])", "(east, go[5])", "(south, go[2])", "(east, go[2])",
                                          "(north, go[8])", "(east, go[2])"]
    assert np.allclose(r.trace.final_state, [9.5, 9.5], atol=1e-9)


@pytest.mark.parametrize("limits, cause", [("time_limit: 1.5", TIME_LIMIT), ("divergence: 3", DIVERGED)])
def test_a_row_that_ends_in_chi_infinity_ends_as_the_compiled_core_ends_it(limits, cause):
    # The walls' world with a short time limit (w at speed 2 reaches ran[3] exactly at the
    # limit: a tie) or a small divergence bound: the closed form ends the rows its
    # interrupt ends and leaves the others to the core's rules (when a run is seen to
    # diverge, who wins a tie), so a mode ends as the core would end it, row by row.
    text = WORLD.replace("simulate { max_step: 0.02 }", f"simulate {{ max_step: 0.02, {limits} }}")
    problem = mdl.load(text, file="<world>")
    sim = problem.model.simulate
    X = np.random.default_rng(5).uniform(-2.5, 2.5, size=(40, 3))
    ended = 0
    for cm in problem.system.modes:
        got = run_mode.run_mode(cm, X, sim)
        with np.errstate(all="ignore"):
            core = run_mode._run_core(cm, X, sim)
        assert np.array_equal(got.cause, core["cause"]), cm.mode.key
        gone = got.cause != INTERRUPT
        ended += int((got.cause == cause).sum())
        for key in ("x", "tau", "rate"):  # the core's own numbers where it decided
            assert np.array_equal(getattr(got, key)[gone], core[key][gone], equal_nan=True), (cm.mode.key, key)
        assert np.allclose(got.tau, core["tau"], rtol=0, atol=1e-9) and np.allclose(got.x, core["x"], atol=1e-9)
    assert ended > 0  # the case is exercised
