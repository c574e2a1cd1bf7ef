"""Tests of the compiled simulation core (mdl/sim/core/integrator.py, native.py, tape.py) as a whole.

The event semantics live in one place, the driver, compiled once per installation; a
model's expressions reach it as machine code compiled from tapes whose numbers are data.
These tests show what that design promises: one compiled driver for every model; a model
whose numbers change keeps its machine code; rows give the same bits whatever batch they
run in (which makes exploration reproducible); the generated tableau is what its
generator writes; a first compile is announced.  The semantic corner cases and the
accuracy against independent truth (closed forms, solve_ivp) are in
tests/test_simulator.py; the agreement of each operation with the numpy closures in
tests/test_tape.py.
"""

from __future__ import annotations

import dataclasses
import gc
import logging
import math
from pathlib import Path

import numba
import numpy as np
import pytest
import scipy.integrate

import mdl
from mdl.sim.compile import native
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.core import arguments, batches, dop853_writer, integrator, objects, within_step
from mdl.sim.run_mode import CAUSES, run_mode

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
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


def alone_and_together(model, X0):
    """Every mode of ``model`` from X0 as one batch, and row by row: [(key, batch, rows)]."""
    system = CompiledSystem(model)
    out = []
    for cm in system.modes:
        batch = run_mode(cm, X0, model.simulate)
        rows = [run_mode(cm, X0[i:i + 1], model.simulate) for i in range(X0.shape[0])]
        out.append((cm.mode.key, batch, rows))
    return out


def assert_same_bits(key, batch, rows):
    for name in ("x", "tau", "cost", "cause", "rate"):
        got = np.concatenate([getattr(r, name) for r in rows])
        np.testing.assert_array_equal(getattr(batch, name), got, err_msg=f"{key}: {name}")


def test_rows_give_the_same_bits_alone_and_in_a_batch():
    model = mdl.check(CORNERS, file="corners.mdl")
    rng = np.random.default_rng(2)
    X0 = np.vstack([CORNER_ROWS, rng.uniform(-3, 3, size=(100 - len(CORNER_ROWS), 2))])
    seen = set()
    for key, batch, rows in alone_and_together(model, X0):
        assert_same_bits(key, batch, rows)
        seen |= {CAUSES[c] for c in batch.cause}
    assert {"interrupt", "noop", "time_limit", "diverged", "nan"} <= seen


@pytest.mark.parametrize("name", ["planar", "unicycle"])
def test_shipped_modes_give_the_same_bits_alone_and_in_a_batch(name):
    model = mdl.check(path=PROGRAMS / f"{name}.mdl")
    model = dataclasses.replace(model, simulate=dataclasses.replace(model.simulate, time_limit=20.0))
    rng = np.random.default_rng(1)
    X0 = model.system.x0 + rng.uniform(-1.5, 1.5, size=(40, model.system.n))
    for key, batch, rows in alone_and_together(model, X0):
        assert_same_bits(key, batch, rows)


def test_one_compiled_driver_serves_every_model(monkeypatch):
    model = mdl.check(CORNERS, file="m.mdl")
    for text in (CORNERS, PENDULUM, (PROGRAMS / "maze.mdl").read_text()):  # affine, nonlinear, discrete
        model = mdl.check(text, file="m.mdl")
        run_mode(CompiledSystem(model).modes[0], model.system.x0[None, :], model.simulate)
    before = {name: batches.entry(name) for name in batches.loaded()}

    def no_compile(name, group):
        raise AssertionError(f"{name} compiled again")

    monkeypatch.setattr(objects, "compile_entry", no_compile)
    for text in (CORNERS, PENDULUM):
        model = mdl.check(text, file="m.mdl")
        system = CompiledSystem(model)
        for cm in system.modes:
            run_mode(cm, np.zeros((3, model.system.n)), model.simulate)
    for name in ("planar", "unicycle", "continuous_maze", "maze45"):
        model = mdl.check(path=PROGRAMS / f"{name}.mdl")
        run_mode(CompiledSystem(model).modes[0], model.system.x0[None, :], model.simulate)
    assert {name: batches.entry(name) for name in batches.loaded()} == before  # no model needed its own


def _planar(M: str) -> str:
    return (PROGRAMS / "planar.mdl").read_text().replace("const M = 1\n", f"const M = {M}\n")


def test_a_model_whose_numbers_change_keeps_its_machine_code():
    # Editing a constant changes the data of the compiled functions, never their code:
    # no new LLVM module, the same function addresses, and the new number takes effect.
    base = CompiledSystem(mdl.check(_planar("1"), file="planar.mdl"))
    base.compile_native()
    gc.collect()  # engines of earlier tests that are garbage must not leave the count in between
    engines = len(native._ENGINES)
    edited = CompiledSystem(mdl.check(_planar("1.01"), file="planar.mdl"))
    edited.compile_native()
    gc.collect()
    assert len(native._ENGINES) == engines
    for a, b in zip(base.modes, edited.modes):
        assert [c.tape for c in a.codes()] == [c.tape for c in b.codes()]
        assert a.native[:4] == b.native[:4]  # the same function addresses
    # (k1, xi1[3]) from [1, 1]: x2 = e^{-t} reaches x2^2 < M 0.75^3 at t = -ln(M 0.75^3) / 2.
    for system, M in ((base, 1.0), (edited, 1.01)):
        cm = next(cm for cm in system.modes if cm.mode.key == "(k1, xi1[3])")
        out = run_mode(cm, np.array([[1.0, 1.0]]), system.model.simulate)
        assert abs(out.tau[0] + 0.5 * math.log(M * 0.75**3)) < 1e-10
    # Numbers are data: both laws of planar are a constant matrix times x, so they share
    # one field; each family shares one level function (x[2]^2 < c and x[1]^2 < c).
    tapes = {c.tape for cm in base.modes for c in cm.codes()}
    assert len(tapes) == 6  # 1 field, 2 levels, 1 breaks, 2 field-and-level


def test_a_new_structure_compiles_only_its_own_functions():
    text = _planar("1").replace("law k2:", "law k3: u = [[0, 1], [-1, 0]] * x\nlaw k2:")
    text = text.replace("modes (k1, xi1[1..5]), (k2, xi2[1..5])",
                        "modes (k1, xi1[1..5]), (k2, xi2[1..5]), (k3, xi1[1])")
    system = CompiledSystem(mdl.check(text, file="planar.mdl"))
    system.compile_native()
    cm = system.modes[-1]
    out = run_mode(cm, np.array([[1.0, 1.0]]), system.model.simulate)
    # A rotation x' = [x2, -x1] from [1, 1]: x2 = sqrt(2) cos(t + pi/4) first reaches
    # x2^2 < 0.75 at t with cos(t + pi / 4) = sqrt(0.375).
    assert CAUSES[out.cause[0]] == "interrupt"
    assert abs(out.tau[0] - (math.acos(math.sqrt(0.375)) - math.pi / 4)) < 1e-10


def test_no_function_of_the_core_takes_more_than_12_parameters():
    # Runs of arguments travel as tuples (the mode, the step, the Runge-Kutta stages, a
    # probe): a call with 25 positional arrays was unreadable and no faster.
    import ast

    long = []
    for path in sorted((Path(integrator.__file__).parent).glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef) and node.decorator_list and len(node.args.args) > 12:
                long.append(f"{path.name}:{node.lineno} {node.name} ({len(node.args.args)})")
    assert not long, long


def test_the_tableau_module_is_what_its_generator_writes():
    assert dop853_writer.PATH.read_text(encoding="utf-8") == dop853_writer.source(), (
        "run: python -m mdl.sim.core.dop853_writer")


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


def test_dense_output_events_match_solve_ivp():
    # Crossings inside integrator steps, located on DOP853's dense output and polished by
    # fresh steps: within 1e-9 of solve_ivp (DOP853, rtol 1e-13).
    model = mdl.check(PENDULUM, file="pendulum.mdl")
    system = CompiledSystem(model)
    X0 = np.column_stack([np.linspace(1.3, 3.0, 20), np.zeros(20)])
    for cm, level in zip(system.modes, (1.0, -0.3, -1.2)):
        b = run_mode(cm, X0, model.simulate)

        def down(t, y, level=level):
            return y[0] - level

        down.terminal, down.direction = True, -1
        for row, x0 in enumerate(X0):
            ref = scipy.integrate.solve_ivp(lambda t, y: [y[1], -math.sin(y[0])], (0, 50), x0, method="DOP853",
                                            rtol=1e-13, atol=1e-15, events=down)
            assert CAUSES[b.cause[row]] == "interrupt"
            assert abs(b.tau[row] - ref.t_events[0][0]) <= 1e-9 * ref.t_events[0][0]
            assert np.max(np.abs(b.x[row] - ref.y_events[0][0])) <= 1e-9 * np.max(np.abs(ref.y_events[0][0]))


def test_continuous_maze_costs_across_walls_are_exact():
    # Obstacles compile to the driver's signed-distance helpers, and the running cost that
    # jumps at every wall is integrated with locked branches: a start on the cell lattice
    # moving one way crosses walls at known times, so costs are checked exactly.  (run_mode
    # takes these modes in closed form, mdl/sim/run_straight.py; here the core runs them.)
    from mdl.sim.run_mode import _run_core

    model = mdl.check(path=PROGRAMS / "continuous_maze.mdl")
    system = CompiledSystem(model)
    rng = np.random.default_rng(3)
    X0 = rng.integers(0, 10, size=(40, 2)) + 0.5
    for a_mode in (0, 13, 22):  # (north, go[1]), (south, go[5]), (east, go[5])
        with np.errstate(all="ignore"):
            b = _run_core(system.modes[a_mode], X0, model.simulate)
        assert (b["cause"] == 0).all()
        # cost = time + 99 x time inside walls, an integer plus a multiple of 49.5 here
        whole = (b["cost"] - b["tau"]) / 49.5
        np.testing.assert_allclose(whole, np.round(whole), atol=1e-6)
        fast = run_mode(system.modes[a_mode], X0, model.simulate)
        np.testing.assert_allclose(fast.cost, b["cost"], atol=1e-6)


def test_a_first_compile_of_the_core_is_announced_once(monkeypatch, caplog):
    compiled = []
    monkeypatch.setattr(batches, "entry", dataclasses.replace(batches.CORE, _loaded={}).entry)
    monkeypatch.setattr(objects, "load", lambda name, group: None)  # nothing kept
    monkeypatch.setattr(objects, "compile_entry", lambda name, group: compiled.append(name) or object())
    with caplog.at_level(logging.WARNING, logger="mdl"):
        for _ in range(2):
            batches.entry("run_affine")
    messages = [r.getMessage() for r in caplog.records]
    assert compiled == ["run_affine"] and len(messages) == 2
    assert messages[0].startswith("compiling mdl's simulation core for affine modes (once per installation")
    assert messages[1].startswith("compiled the simulation core for affine modes in ")


def test_a_cached_core_is_not_announced(monkeypatch, caplog):
    batches.entry("run_affine")  # compiled and kept, if it was not
    monkeypatch.setattr(batches, "entry", dataclasses.replace(batches.CORE, _loaded={}).entry)
    monkeypatch.setattr(objects, "compile_entry", lambda name, group: pytest.fail("compiled"))
    with caplog.at_level(logging.WARNING, logger="mdl"):
        batches.entry("run_affine")
    assert not caplog.records


def test_a_state_sliding_along_the_edge_of_a_wall_is_not_cut_to_the_step_limit():
    # Found by the fuzz job: on the edge x = 1 of a wall the distance to it is 0 or 1e-16
    # from one point to the next, so inside() chatters; each change was cut, with no
    # progress, to the step limit (5 s a mode).  After a few cuts in a row that make no
    # progress the step is kept whole: the run reaches its time limit.
    text = """system continuous {
  state p = [1, 1.25]
  input u[2]
  flow p' = u
}
obstacle wall = rect([1, -1], [7, 5])
law north: u = [0, 1]
interrupt never: p[2] > 100
modes (north, never)
cost {
  running: if inside(p, wall) then 100 else 1
}
simulate { time_limit: 0.5 }
"""
    model = mdl.check(text, file="slide.mdl")
    out = run_mode(CompiledSystem(model).modes[0], model.system.x0[None, :], model.simulate)
    assert CAUSES[int(out.cause[0])] == "time_limit"
    assert out.tau[0] == pytest.approx(0.5)
    path = mdl.load(text).run("(north, never)").segments[0]
    assert path.cause == "time_limit"


@numba.njit
def _eigen_both(Y, S, lam, VT, VinvT, P, fast, slow):
    # The real path of the affine flow and the complex one, at every (row of Y, s).
    n = lam.size
    for r in range(Y.shape[0]):
        within_step.eigen_advance_real(Y[r], S[r], lam, VT, VinvT, P, n, fast[r])
        within_step.eigen_advance(Y[r], S[r], lam, VT, VinvT, P[:, 0], n, slow[r])


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_the_real_path_of_the_affine_flow_gives_the_bits_of_the_complex_one(n):
    # The real arithmetic of a real decomposition must give the complex arithmetic's bits
    # (results, and so every merge of states, depend on them): on many random flows and
    # states, of every magnitude, with zeros of both signs, and states so large that the
    # real path overflows and hands over to the complex one.
    rng = np.random.default_rng(n)
    rows = 200_000
    for trial in range(5):
        lam = rng.normal(size=n) * 10.0 ** rng.integers(-3, 2)
        V = rng.normal(size=(n, n))
        xstar = np.where(rng.random(n) < 0.3, 0.0, rng.normal(size=n))
        lam_c, VT, VinvT = (np.ascontiguousarray(a, dtype=complex) for a in (lam, V.T, np.linalg.inv(V).T))
        P = arguments.eigen_pack(lam_c, VT, VinvT, xstar)
        assert P.shape == (n, 2 + 2 * n)
        Y = rng.normal(size=(rows, n + 1)) * 10.0 ** rng.integers(-320, 300, size=(rows, n + 1))
        Y[rng.random(Y.shape) < 0.1] = -0.0
        Y[rng.random(Y.shape) < 0.1] = 0.0
        Y[rng.random(Y.shape) < 0.01] = np.inf
        Y[:100, :n] = xstar  # exactly at the equilibrium
        S = rng.uniform(0, 1, size=rows) * 10.0 ** rng.integers(-5, 1, size=rows)
        S[rng.random(rows) < 0.01] = 800.0 / max(abs(lam).max(), 1e-300)  # e^{lam s} overflows
        fast, slow = np.empty((rows, n + 1)), np.empty((rows, n + 1))
        _eigen_both(Y, S, lam_c, VT, VinvT, P, fast, slow)
        assert np.array_equal(fast.view(np.int64), slow.view(np.int64)), trial
    rot = np.array([1.0 + 1.0j, 1.0 - 1.0j])  # a complex decomposition has no real path
    assert arguments.eigen_pack(rot, np.eye(2, dtype=complex), np.eye(2, dtype=complex), np.zeros(2)).shape == (2, 1)


def test_a_linked_function_has_machine_code_only_in_its_callers(monkeypatch):
    # The core's internal functions (model_calls.jit, inline) are compiled only to be
    # linked: no whole-module optimization and no machine code of their own (numba would
    # do both once per function along the way, two thirds of the core's LLVM time); their
    # caller gets the same numbers.  Where numba's internals differ, they compile as usual.
    import numba

    from mdl.base import compiled

    def twice(x):
        return 2.0 * x + 1.0

    linked = compiled.njit(linked=True, no_cpython_wrapper=True)(twice)
    caller = numba.njit(lambda x: linked(x) - 1.0)
    assert caller(20.5) == 41.0
    (cres,) = linked.overloads.values()
    engine = cres.library._codegen._engine
    assert type(cres.library).__name__ == "LinkedLibrary"
    assert not engine.is_symbol_defined(cres.fndesc.llvm_func_name)  # no machine code of its own

    monkeypatch.setattr(compiled, "_LINKED", None)
    plain = compiled.njit(linked=True, no_cpython_wrapper=True)(twice)
    assert numba.njit(lambda x: plain(x) - 1.0)(20.5) == 41.0
    (cres,) = plain.overloads.values()
    assert type(cres.library).__name__ == "JITCodeLibrary"
    assert engine.is_symbol_defined(cres.fndesc.llvm_func_name)
