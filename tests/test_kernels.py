"""Tests of mdl/kernels.py and mdl/_driver.py: the compiled backend against numpy.

The numba driver mirrors mdl/simulator.py row by row, so both backends must agree on every
mode of every continuous problem shipped in programs/: the same causes, and states, mode
durations, costs and switch rates to 1e-9 relative, from a batch of perturbed starts.  One
small inline model adds the semantic corner cases (no-ops, the surface rule, crossings
inside a step, edge, chi-infinity) to the comparison, and a pendulum the crossings located
on DOP853's dense output against solve_ivp.

The first compile of a model takes tens of seconds; numba caches the machine code under
~/.cache/mdl (or $MDL_CACHE_DIR), so the number of distinct models here is kept to five.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate

import mdl
from mdl.sim.simulator import CAUSES, TIME_LIMIT, run_mode
from mdl.sim.system import CompiledSystem

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
REL = 1e-9
BATCH = 300

# A model for the corner cases of design §3, with starts that hit each of them.
CORNERS = """
system continuous {
  state x = [0, 0]
  input u[2]
  flow x' = u
}
law fast: u = [100, 0]
law across: u = [1, 100]
law grow: u = x
law dom: u = [-1, sqrt(x[1])]
law left: u = [-1, 0]
law right: u = [1, 0]
law turn: u = [[0, -1], [1, 0]] * x
interrupt band: x[1] > 0.999 and x[1] < 1.001
interrupt thin: x[2]^2 < 1e-6
interrupt low: x[1] < -1
interrupt high: x[2] > 100
interrupt out: x[1] < 0 or x[1] > 2
interrupt back edge: x[1] < 1 or x[1] > 3
interrupt far: dist >= 3
modes (fast, band), (across, thin), (grow, low), (dom, high), (left, out), (right, out), (right, back),
  (right, low), (turn, far)
simulate { divergence: 50 time_limit: 4 }
"""
CORNER_ROWS = [[0.2, 0], [0, -1.2345], [1, 1], [1, 0], [0, 0], [2, 0], [0.5, 0.5], [-3, 2], [2.5, -0.25]]


def both(model, X0):
    """Every mode of ``model`` run from X0 on numpy and on numba: [(key, numpy, numba)]."""
    system = CompiledSystem(model)
    assert system.kernels is not None
    sim_np = dataclasses.replace(model.simulate, backend="numpy")
    sim_nb = dataclasses.replace(model.simulate, backend="numba")
    return [(cm.mode.key, run_mode(cm, X0, sim_np), run_mode(cm, X0, sim_nb)) for cm in system.modes]


def assert_agree(key, a, b):
    assert np.array_equal(a.cause, b.cause), (
        f"{key}: causes differ in {np.sum(a.cause != b.cause)} rows, e.g. "
        f"{[(CAUSES[i], CAUSES[j]) for i, j in zip(a.cause, b.cause) if i != j][:3]}")
    fin = a.finite
    for name in ("x", "tau", "cost"):
        got, want = getattr(b, name)[fin], getattr(a, name)[fin]
        np.testing.assert_allclose(got, want, rtol=REL, atol=REL, err_msg=f"{key}: {name}")
    rated = fin & np.isfinite(a.rate)
    np.testing.assert_array_equal(np.isfinite(b.rate[fin]), np.isfinite(a.rate[fin]), err_msg=f"{key}: rate")
    np.testing.assert_allclose(b.rate[rated], a.rate[rated], rtol=REL, atol=REL, err_msg=f"{key}: rate")
    limit = a.cause == TIME_LIMIT
    np.testing.assert_allclose(b.tau[limit], a.tau[limit], rtol=REL, err_msg=f"{key}: tau at the time limit")


def perturbed(model, rng, scale):
    return model.system.x0 + rng.uniform(-scale, scale, size=(BATCH, model.system.n))


@pytest.mark.parametrize("name", ["planar", "planar_travel"])
def test_planar_problems_agree_on_every_mode(name):
    model = mdl.check(path=PROGRAMS / f"{name}.mdl")
    X0 = perturbed(model, np.random.default_rng(0), 1.5)
    results = both(model, X0)
    assert len(results) == 10
    for key, a, b in results:
        assert a.finite.all()  # every planar mode fires: k1 shrinks x2, k2 shrinks x1
        assert_agree(key, a, b)


def test_unicycle_agrees_on_every_mode():
    model = mdl.check(path=PROGRAMS / "unicycle.mdl")
    # A few starts orbit the goal or circle it for good (time_limit): 20 instead of 100
    # model seconds keeps them in the comparison at a fifth of the cost.
    model = dataclasses.replace(model, simulate=dataclasses.replace(model.simulate, time_limit=20.0))
    rng = np.random.default_rng(1)
    X0 = np.column_stack([rng.uniform(-1, 5, BATCH), rng.uniform(-1, 4, BATCH), rng.uniform(-np.pi, np.pi, BATCH)])
    results = both(model, X0)
    assert len(results) == len(model.modes)
    for key, a, b in results:
        assert_agree(key, a, b)
    # The batch exercises no-ops (aimed or near at entry) and time limits, not only switches.
    causes = {CAUSES[c] for _, a, _ in results for c in a.cause}
    assert {"interrupt", "noop", "time_limit"} <= causes


def test_rows_still_running_after_the_handoff_step_finish_on_the_kernels(monkeypatch):
    # A small batch starts on numpy ("auto"); the rows still running after HANDOFF_STEPS
    # steps start again on the compiled kernels.  Moved to step 2 here, so that most rows of
    # every corner mode are handed over: the merged result must be the numpy one.
    import mdl.sim.kernels
    import mdl.sim.simulator

    monkeypatch.setattr(mdl.sim.simulator, "HANDOFF_STEPS", 2)
    calls = []
    real = mdl.sim.kernels.run_compiled

    def counting(module, cm, k, X0, sim):
        calls.append(X0.shape[0])
        return real(module, cm, k, X0, sim)

    monkeypatch.setattr(mdl.sim.kernels, "run_compiled", counting)
    model = mdl.check(CORNERS, file="corners.mdl")
    system = CompiledSystem(model)
    rng = np.random.default_rng(3)
    X0 = np.vstack([CORNER_ROWS, rng.uniform(-3, 3, size=(40 - len(CORNER_ROWS), 2))])  # below both batch floors
    sim_auto = dataclasses.replace(model.simulate, backend="auto")
    sim_np = dataclasses.replace(model.simulate, backend="numpy")
    for cm in system.modes:
        before = len(calls)
        auto = run_mode(cm, X0, sim_auto)
        handed = len(calls) > before
        assert_agree(cm.mode.key, run_mode(cm, X0, sim_np), auto)
        assert len(calls) == before + handed  # numpy never hands over
    assert len(calls) >= 6 and min(calls) < 40  # handed over, in some modes after other rows ended


def test_semantic_corner_cases_agree():
    model = mdl.check(CORNERS, file="corners.mdl")
    rng = np.random.default_rng(2)
    X0 = np.vstack([CORNER_ROWS, rng.uniform(-3, 3, size=(BATCH - len(CORNER_ROWS), 2))])
    results = both(model, X0)
    seen = set()
    for key, a, b in results:
        assert_agree(key, a, b)
        seen |= {CAUSES[c] for c in a.cause}
    assert {"interrupt", "noop", "time_limit", "diverged", "nan"} <= seen
    by_key = {key: a for key, a, _ in results}
    # The crossings inside one step (tests/test_simulator.py) on the compiled path too.
    assert CAUSES[by_key["(fast, band)"].cause[0]] == "interrupt"
    assert CAUSES[by_key["(across, thin)"].cause[1]] == "interrupt"


PENDULUM = """
system continuous {
  state x = [0, 0]
  input u
  flow x' = [x[2], u]
}
law swing: u = -sin(x[1])
interrupt high: x[1] < 1
interrupt mid: x[1] < -0.3
interrupt low: x[1] < -1.2
modes (swing, high), (swing, mid), (swing, low)
"""


def test_dense_output_events_agree_and_match_solve_ivp():
    # Crossings inside integrator steps, located on DOP853's dense output and polished by
    # fresh steps, on both backends: the same to 1e-9 and within 1e-9 of solve_ivp
    # (DOP853, rtol 1e-13).
    model = mdl.check(PENDULUM, file="pendulum.mdl")
    X0 = np.column_stack([np.linspace(1.3, 3.0, 20), np.zeros(20)])
    for (key, a, b), level in zip(both(model, X0), (1.0, -0.3, -1.2)):
        assert_agree(key, a, b)

        def down(t, y, level=level):
            return y[0] - level

        down.terminal, down.direction = True, -1
        for row, x0 in enumerate(X0):
            ref = scipy.integrate.solve_ivp(lambda t, y: [y[1], -math.sin(y[0])], (0, 50), x0, method="DOP853",
                                            rtol=1e-13, atol=1e-15, events=down)
            assert CAUSES[b.cause[row]] == "interrupt"
            assert abs(b.tau[row] - ref.t_events[0][0]) <= 1e-9 * ref.t_events[0][0]
            assert np.max(np.abs(b.x[row] - ref.y_events[0][0])) <= 1e-9 * np.max(np.abs(ref.y_events[0][0]))


def test_continuous_maze_kernels_agree_with_numpy_across_walls():
    # Obstacles compile to the _sdist helpers, and the running cost that jumps at every
    # wall is integrated with locked branches on both backends: a start on the cell
    # lattice moving one way crosses walls at known times, so costs are checked exactly.
    model = mdl.check(path=PROGRAMS / "continuous_maze.mdl")
    system = CompiledSystem(model)
    assert system.kernels is not None
    rng = np.random.default_rng(3)
    X0 = rng.integers(0, 10, size=(40, 2)) + 0.5
    for a_mode in (0, 9, 14):  # (north, go[1]), (south, go[5]), (east, go[5])
        cm = system.modes[a_mode]
        a = run_mode(cm, X0, dataclasses.replace(model.simulate, backend="numpy"))
        b = run_mode(cm, X0, dataclasses.replace(model.simulate, backend="numba"))
        np.testing.assert_array_equal(a.cause, b.cause)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(a.cost, b.cost, rtol=1e-7, atol=1e-6)
        # cost = time + 99 x time inside walls, an integer plus a multiple of 49.5 here
        whole = (b.cost - b.tau) / 49.5
        np.testing.assert_allclose(whole, np.round(whole), atol=1e-6)


def test_discrete_problems_run_on_numpy_whatever_the_backend():
    model = mdl.check(path=PROGRAMS / "maze45.mdl")
    system = CompiledSystem(model)
    cm = system.modes[0]
    X0 = np.array([[0.0, 0.0], [3.0, 4.0]])
    a = run_mode(cm, X0, dataclasses.replace(model.simulate, backend="numpy"))
    b = run_mode(cm, X0, dataclasses.replace(model.simulate, backend="numba"))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.cost, b.cost)


def test_a_compile_is_announced_once_and_only_when_numba_has_no_cache(tmp_path, monkeypatch):
    import types

    import mdl.sim.kernels
    import mdl.sim.system

    heard = []
    monkeypatch.setattr(mdl.sim.system, "compile_notice", heard.append)
    monkeypatch.setattr(mdl.sim.kernels, "_NOTICED", set())
    cold = types.SimpleNamespace(__name__="mdl_kernel_cold", __file__=str(tmp_path / "mdl_kernel_cold.py"))
    warm = types.SimpleNamespace(__name__="mdl_kernel_warm", __file__=str(tmp_path / "mdl_kernel_warm.py"))
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "mdl_kernel_warm.run_batch-1873.py311.nbi").write_bytes(b"")
    for module in (cold, warm, cold):
        mdl.sim.kernels._notice_compile(module)
    assert heard == [f"compiling the kernels of this model (once, 15-35 s; cached in {tmp_path})"]
