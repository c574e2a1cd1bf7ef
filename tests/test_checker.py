"""Tests of mdl/model/checker.py: the model built from MDL text (names, shapes, families, modes,
programs, includes, settings, constant folding), and that an MDL file is only ever data."""

from __future__ import annotations

import builtins
import dataclasses
import io
import shutil
from pathlib import Path

import numpy as np
import pytest
from numpy.random import default_rng  # imported here: a lazy import inside the trap would exec

import mdl
from mdl.model.ir import Const, LearnSettings, RepeatModel, SimSettings
from mdl.sim.compile.closures import compile_expr, compile_margin, jvp

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
PLANAR_MODES = [f"(k1, xi1[{j}])" for j in range(1, 6)] + [f"(k2, xi2[{j}])" for j in range(1, 6)]

SYSTEM = """
system continuous {
  state x = [1, 2]
  input u[2]
  flow x' = u
}
"""


def check(text: str):
    return mdl.check(text, file="t.mdl")


def program(name: str):
    return mdl.check(path=PROGRAMS / name)


def rows(*r) -> np.ndarray:
    return np.array(r, dtype=float)


def close(got, want, tol: float = 1e-12) -> None:
    np.testing.assert_allclose(np.asarray(got, dtype=float), np.asarray(want, dtype=float), rtol=tol, atol=tol)


def keys(modes) -> list[str]:
    return [m.key for m in modes]


# ---- the example programs ------------------------------------------------------------------------
def test_planar():
    m = program("planar.mdl")
    assert m.name == "planar"
    assert m.system.kind == "continuous" and m.system.n == 2 and m.system.m == 2
    assert [v.name for v in m.system.states] == ["x"] and [v.name for v in m.system.inputs] == ["u"]
    close(m.system.x0, [1, 1])
    assert [c.name for c in m.system.clocks] == ["t", "dist"]
    assert float(m.consts["M"]) == 1 and float(m.consts["delta"]) == 0.75
    assert keys(m.modes) == PLANAR_MODES
    assert [repr(mode) for mode in m.modes] == PLANAR_MODES
    assert m.named_modes == {} and m.programs == {}
    assert list(m.laws) == ["k1", "k2"]
    assert list(m.interrupts) == [f"xi1[{j}]" for j in range(1, 6)] + [f"xi2[{j}]" for j in range(1, 6)]
    X = rows([2, 3])
    close(compile_expr(m.laws["k1"].assigns[0])(X), [[2.3, -3]])  # [[1, 0.1], [0, -1]] @ [2, 3]
    close(compile_expr(m.laws["k2"].assigns[0])(X), [[-2, 5.6]])  # [[-1, 0], [-0.2, 2]] @ [2, 3]
    close(compile_expr(m.system.flow[0])(X, rows([5, 6])), [[5, 6]])  # x' = u
    # xi1[3]: x2^2 < 1 * 0.75^3 = 0.421875; xi2[3] looks at x1
    xi13, xi23 = (compile_expr(m.interrupts[k].cond) for k in ("xi1[3]", "xi2[3]"))
    X = rows([0, 0.6], [0, 0.7], [0.6, 5])  # x2^2 = 0.36, 0.49, 25; x1^2 = 0, 0, 0.36
    np.testing.assert_array_equal(xi13(X), [True, False, False])
    np.testing.assert_array_equal(xi23(X), [True, True, True])
    assert m.modes[2].interrupt is m.interrupts["xi1[3]"] and m.modes[7].law is m.laws["k2"]
    close(compile_expr(m.cost.terminal)(rows([3, 4], [1, 1])), [5, 2**0.5])
    assert m.cost.running is None and m.cost.per_mode is None and m.cost.goal is None
    assert m.cost.discount == 1.0 and m.cost.discount_by == "mode"
    assert m.learn == LearnSettings(horizon=5)
    assert m.simulate == SimSettings()


def test_planar_travel_running_cost_reads_the_input():
    m = program("planar_travel.mdl")
    assert keys(m.modes) == PLANAR_MODES
    close(compile_expr(m.cost.running)(rows([0, 0]), rows([3, 4])), [5])  # norm(u)


def test_maze():
    m = program("maze.mdl")
    grid = m.grids["maze"]
    assert grid.start == (0, 0) and grid.goal == (9, 9)  # 'S' bottom left, 'G' top right
    assert grid.cells.shape == (10, 10)
    assert grid.cells[6, 9] and grid.cells[2, 0] and grid.cells[1, 8]  # '#' cells
    assert not grid.cells[0, 0] and not grid.cells[9, 9] and not grid.cells[7, 9]
    assert int(grid.cells.sum()) == sum(r.count("#") for r in m.module.items[1].rows)
    assert m.system.kind == "discrete"
    close(m.system.x0, [0, 0])  # state p = maze.start
    assert [c.name for c in m.system.clocks] == ["steps", "dist"]
    assert list(m.named_modes) == ["N", "S", "E", "W", "stay"]
    assert [repr(x) for x in m.modes] == ["N", "S", "E", "W", "stay"]
    assert keys(m.modes) == ["(north, step)", "(south, step)", "(east, step)", "(west, step)", "(still, step)"]
    assert m.modes[0] is m.named_modes["N"] and m.mode_name(m.modes[4]) == "stay"
    assert m.learn.horizon == 40
    assert m.simulate.time_limit == 10_000  # the discrete default
    # next p = clamp(p + u, 0, 9): the boundary cannot be crossed
    X, U = rows([9, 9], [0, 0], [3, 4]), rows([1, 0], [-1, 0], [0, 1])
    close(compile_expr(m.system.flow[0])(X, U), [[9, 9], [0, 0], [3, 5]])
    P = rows([9, 9], [2, 0], [1, 0])  # the goal, a wall, a free cell
    close(compile_expr(m.cost.running)(P, U), [0, 100, 1])
    np.testing.assert_array_equal(compile_expr(m.cost.goal)(P), [True, False, False])
    close(compile_expr(m.cost.terminal)(P), [0, 1000, 1000])
    step = compile_expr(m.interrupts["step"].cond)
    np.testing.assert_array_equal(step(P, None, rows([0, 0], [1, 0], [2, 0])), [False, True, True])


def test_maze45():
    m = program("maze45.mdl")
    assert len(m.modes) == 45 and m.named_modes == {}
    laws = ["north", "south", "east", "west", "still"]
    assert keys(m.modes) == [f"({k}, go[{j}])" for k in laws for j in range(1, 10)]
    assert m.learn.horizon == 12
    assert isinstance(m.cost.per_mode, Const)
    close(compile_expr(m.cost.per_mode)(np.zeros((3, 2))), [1, 1, 1])
    close(compile_expr(m.cost.running)(rows([2, 0], [1, 0]), np.zeros((2, 2))), [100, 0])
    go4 = compile_expr(m.interrupts["go[4]"].cond)  # steps >= 4
    np.testing.assert_array_equal(go4(np.zeros((2, 2)), None, rows([3, 0], [4, 0])), [False, True])


def test_continuous_maze():
    m = program("continuous_maze.mdl")
    walls = m.obstacles["walls"]
    assert len(walls.polygons) == 4 + 22  # the frame around the box, then the maze's walls
    close(walls.polygons[4], [[2, 0], [3, 0], [3, 1], [2, 1]])  # rect([2, 0], [3, 1])
    laws = ["north", "south", "east", "west"]
    assert keys(m.modes) == [f"({k}, go[{j}])" for k in laws for j in range(1, 10)] + ["(still, wait)"]
    close(m.consts["goal"], [9.5, 9.5])
    P = rows([0.5, 0.5], [2.5, 0.5], [9.5, 9.4], [9.5, 6.5])
    close(compile_expr(m.cost.running)(P, np.zeros((4, 2))), [1, 100, 1, 1])
    np.testing.assert_array_equal(compile_expr(m.cost.goal)(P), [False, False, True, False])
    close(compile_expr(m.cost.terminal)(P)[2:], [10 * 0.1, 10 * 3])
    go2 = compile_expr(m.interrupts["go[2]"].cond)  # dist >= 2
    np.testing.assert_array_equal(go2(P, None, rows([5, 1.9], [0, 2], [0, 0], [0, 3])), [False, True, False, True])


# ---- systems and declarations -----------------------------------------------------------------
def test_states_of_several_shapes():
    m = check("""
system continuous {
  state p[3] = 0
  state v = 2
  state w = [4, 5]
  input a
  input b[2]
  flow p' = [v, v, a]
  flow v' = -v
  flow w' = b
}
law k: a = 1, b = w
""")
    assert [(v.name, v.start, v.size, v.shape) for v in m.system.states] == [
        ("p", 0, 3, (3,)), ("v", 3, 1, ()), ("w", 4, 2, (2,))]
    assert [(v.name, v.start, v.shape) for v in m.system.inputs] == [("a", 0, ()), ("b", 1, (2,))]
    close(m.system.x0, [0, 0, 0, 2, 4, 5])
    X, U = rows([1, 1, 1, 3, 4, 5]), rows([7, 8, 9])
    f = [compile_expr(e)(X, U) for e in m.system.flow]
    close(f[0], [[3, 3, 7]])
    close(f[1], [-3])
    close(f[2], [[8, 9]])
    a, b = (compile_expr(e)(X) for e in m.laws["k"].assigns)
    close(a, [1])
    close(b, [[4, 5]])


def test_a_scalar_law_for_a_vector_input_has_the_input_shape():
    m = check(SYSTEM + "law zero: u = 0\nlaw same: u = x[1]\n")
    zero, same = m.laws["zero"].assigns[0], m.laws["same"].assigns[0]
    assert zero.type.shape == (2,) and same.type.shape == (2,)
    close(compile_expr(zero)(np.ones((3, 2))), np.zeros((3, 2)))
    close(compile_expr(same)(rows([2, 3])), [[2, 2]])
    flow = check(SYSTEM.replace("flow x' = u", "flow x' = 0") + "law k: u = x\n").system.flow[0]
    assert flow.type.shape == (2,)
    assert compile_expr(flow)(np.ones((4, 2))).shape == (4, 2)


def test_edge_interrupts_and_discount():
    m = check(SYSTEM + "law k: u = x\ninterrupt e edge: x[1] > 0\ninterrupt l: x[1] > 0\n"
              "cost { terminal: norm(x)\n discount: 0.9 per time }\n")
    assert m.interrupts["e"].edge and not m.interrupts["l"].edge
    assert m.cost.discount == 0.9 and m.cost.discount_by == "time"
    assert check(SYSTEM + "law k: u = x\ncost { discount: 0.5 }\n").cost.discount_by == "mode"


# ---- constant folding ------------------------------------------------------------------------------
def test_constant_folding():
    m = check("""
const a = 2^10
const b = a / 4 + 1
const v = [1, 2] * 3
const w = [[1, 2], [3, 4]] * [1, 1]
const c = max(a, 3) - min(1, 2)
const n = norm([3, 4])
const s = sin(0) + cos(0)
const neg = -2^2
const tower = 2^3^2
const flag = 1 < 2 and not false
""" + SYSTEM + "law k: u = a * x\ninterrupt i: flag and x[1] > 0\n")
    want = {"a": 1024, "b": 1024 / 4 + 1, "c": 1024 - 1, "n": 5, "s": 1, "neg": -4, "tower": 512}
    for name, value in want.items():
        assert float(m.consts[name]) == value, name
    close(m.consts["v"], [3, 6])
    close(m.consts["w"], [1 + 2, 3 + 4])
    assert m.consts["flag"].dtype == bool and bool(m.consts["flag"])
    scale = m.laws["k"].assigns[0]
    assert isinstance(scale.args[0], Const) and float(scale.args[0].value) == 1024
    close(compile_expr(scale)(rows([1, 2])), [[1024, 2048]])
    # a boolean constant is a condition, usable in an interrupt
    np.testing.assert_array_equal(compile_expr(m.interrupts["i"].cond)(rows([1, 0], [-1, 0])), [True, False])


def test_constants_may_use_grid_fields():
    # the first row is the top of the map: S is cell (0, 1), G is cell (1, 0)
    m = check('grid g = ["S.", ".G"]\nconst s = g.start\nconst d = g.goal - g.start\n'
              + SYSTEM.replace("[1, 2]", "s") + "law k: u = d\n")
    close(m.consts["s"], [0, 1])
    close(m.consts["d"], [1 - 0, 0 - 1])
    close(m.system.x0, [0, 1])
    close(compile_expr(m.laws["k"].assigns[0])(np.zeros((2, 2))), [[1, -1], [1, -1]])


def test_constant_errors():
    with pytest.raises(mdl.CheckError, match="no finite value"):
        check("const z = 1 / 0\n" + SYSTEM)
    with pytest.raises(mdl.CheckError, match="used before it is defined"):
        check("const a = b\nconst b = 1\n" + SYSTEM)


# ---- clocks ----------------------------------------------------------------------------------------------
def test_clock_names_do_not_shadow():
    clock = SYSTEM.replace("flow", "clock odo = distance(x)\n  flow")
    m = check(clock + "law k: u = x\ninterrupt i: odo > 2\n")
    assert m.system.clocks[2].name == "odo"
    with pytest.raises(mdl.CheckError, match="already defined"):
        check("const odo = 1\n" + clock + "law k: u = x\n")
    with pytest.raises(mdl.CheckError, match="built-in name"):
        check(SYSTEM.replace("flow", "clock t = distance(x)\n  flow") + "law k: u = x\n")
    with pytest.raises(mdl.CheckError, match="already defined"):
        check(SYSTEM.replace("flow", "clock a = distance(x)\n  clock a = distance(x[1])\n  flow") + "law k: u = x\n")


def test_clocks_belong_in_interrupts():
    with pytest.raises(mdl.CheckError, match="clock 'steps' does not exist in a continuous system"):
        check(SYSTEM + "law k: u = x\ninterrupt i: steps > 1\n")
    with pytest.raises(mdl.CheckError, match="'t' is a clock and cannot be used in a law"):
        check(SYSTEM + "law k: u = x * t\n")


# ---- modes, families, named modes -------------------------------------------------------------------
FAMILIES = SYSTEM + """
law k[i in 1..2]: u = i * x
law stop: u = [0, 0]
interrupt xi[j in 1..3]: x[1] > j
interrupt wait: t >= 1
"""


def test_products_and_families_in_modes():
    m = check(FAMILIES + "modes {k[1..2], stop} * {xi[2..3], wait}, (stop, xi[1])\n")
    assert keys(m.modes) == [
        "(k[1], xi[2])", "(k[1], xi[3])", "(k[1], wait)",
        "(k[2], xi[2])", "(k[2], xi[3])", "(k[2], wait)",
        "(stop, xi[2])", "(stop, xi[3])", "(stop, wait)",
        "(stop, xi[1])",
    ]
    m = check(FAMILIES + "modes {k} * {xi}\n")  # a whole family
    assert keys(m.modes) == [f"(k[{i}], xi[{j}])" for i in (1, 2) for j in (1, 2, 3)]
    m = check(FAMILIES + "modes (k[1], xi[2]), {k[1]} * {xi[2..3]}, (k[1..2], wait)\n")  # repeats merge
    assert keys(m.modes) == ["(k[1], xi[2])", "(k[1], xi[3])", "(k[1], wait)", "(k[2], wait)"]
    close(compile_expr(m.modes[3].law.assigns[0])(rows([1, 2])), [[2, 4]])  # k[2]: u = 2 x


def test_named_modes():
    m = check(FAMILIES + "modes {k[1..2]} * {xi[1]}\nmode A = (k[1], xi[2])\nmode B = (stop, wait)\n"
              "mode C = (k[2], xi[1])\n")
    assert list(m.named_modes) == ["A", "B", "C"]
    a = m.named_modes["A"]
    assert a.name == "A" and repr(a) == "A" and a.key == "(k[1], xi[2])"
    assert a.law is m.laws["k[1]"] and a.interrupt is m.interrupts["xi[2]"]
    # C repeats a mode of the product: listed once, where it first appears
    assert keys(m.modes) == ["(k[1], xi[1])", "(k[2], xi[1])", "(k[1], xi[2])", "(stop, wait)"]


# ---- programs ----------------------------------------------------------------------------------------------
def test_programs_with_repeat():
    m = check(FAMILIES + """
modes {k[1..2], stop} * {xi[1..3], wait}
mode A = (k[1], xi[2])
mode B = (stop, wait)
program p = A repeat 2 { (k[2], xi[3]) B } (stop, xi[1])
program nested = repeat 2 { A repeat 3 { B } }
program skip = repeat 0 { A } B
program huge = repeat 1000000 { A B }
""")
    p = m.programs["p"]
    assert isinstance(p.items[1], RepeatModel) and p.items[1].count == 2
    flat = p.flat()
    assert [m.mode_name(x) for x in flat] == ["A", "(k[2], xi[3])", "B", "(k[2], xi[3])", "B", "(stop, xi[1])"]
    by_key = {x.key: x for x in m.modes}
    assert flat[1] is by_key["(k[2], xi[3])"] and flat[2] is m.named_modes["B"]
    assert [repr(x) for x in p.flat(limit=3)] == ["A", "(k[2], xi[3])", "B"]
    assert [repr(x) for x in m.programs["nested"].flat()] == ["A", "B", "B", "B"] * 2
    assert [repr(x) for x in m.programs["skip"].flat()] == ["B"]
    assert [repr(x) for x in m.programs["huge"].flat(limit=5)] == ["A", "B", "A", "B", "A"]


def test_program_with_an_ad_hoc_pair():
    m = check(FAMILIES + "modes (k[1], xi[1])\nprogram p = (k[2], wait) (k[1], xi[1])\n")
    first, second = m.programs["p"].flat()
    assert first.key == "(k[2], wait)" and first not in m.modes  # not a declared mode, still a mode
    assert second is m.modes[0]


# ---- includes ----------------------------------------------------------------------------------------------
@pytest.fixture
def planar_dir(tmp_path):
    shutil.copy(PROGRAMS / "planar.mdl", tmp_path / "planar.mdl")
    return tmp_path


def test_program_file_including_planar(planar_dir):
    best = planar_dir / "best.mdl"
    best.write_text('include "planar.mdl"\n\nprogram best = (k2, xi2[3]) (k1, xi1[3])\n')
    m = mdl.check(path=best)
    assert m.name == "planar" and m.includes == ("planar.mdl",)
    assert keys(m.modes) == PLANAR_MODES
    flat = m.programs["best"].flat()
    assert keys(flat) == ["(k2, xi2[3])", "(k1, xi1[3])"]
    assert flat[0] is m.modes[7] and flat[1] is m.modes[2]
    assert set(m.sources) == {str(best), str((planar_dir / "planar.mdl").resolve())}
    assert m.learn.horizon == 5


def test_include_merges_definitions_and_later_settings_win(tmp_path):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "base.mdl").write_text(
        'problem base\ninclude "consts.mdl"\nlearn { horizon: 5\n seed: 7 }\n' + SYSTEM + "law k1: u = A * x\n")
    (tmp_path / "lib" / "consts.mdl").write_text("const A = [[1, 0.1], [0, -1]]\nconst delta = 0.75\n")
    main = tmp_path / "main.mdl"
    main.write_text('include "lib/base.mdl"\nproblem mine\ninterrupt xi[j in 1..2]: x[2]^2 < delta^j\n'
                    "modes (k1, xi[1..2])\ncost { terminal: norm(x) }\nlearn { horizon: 3 }\n")
    m = mdl.check(path=main)
    assert m.name == "mine"  # the main file's problem, not the included one that comes first
    assert keys(m.modes) == ["(k1, xi[1])", "(k1, xi[2])"]
    close(compile_expr(m.laws["k1"].assigns[0])(rows([2, 3])), [[2.3, -3]])
    assert m.learn.horizon == 3 and m.learn.seed == 7
    assert m.includes == ("lib/base.mdl",)
    assert len(m.sources) == 3


def test_included_settings_are_kept_unless_overridden(planar_dir):
    main = planar_dir / "more.mdl"
    main.write_text('include "planar.mdl"\nlearn { method: dp }\nsimulate { time_limit: 20 }\n')
    m = mdl.check(path=main)
    assert m.learn.horizon == 5 and m.learn.method == "dp" and m.simulate.time_limit == 20


def test_include_from_text_resolves_against_the_working_directory(planar_dir, monkeypatch):
    monkeypatch.chdir(planar_dir)
    m = mdl.check('include "planar.mdl"\nprogram p = (k1, xi1[1])\n', file="typed.mdl")
    assert keys(m.programs["p"].flat()) == ["(k1, xi1[1])"]


def test_include_errors(planar_dir):
    clash = planar_dir / "clash.mdl"
    clash.write_text('include "planar.mdl"\nconst M = 2\n')
    with pytest.raises(mdl.CheckError, match="'M' is already defined"):
        mdl.check(path=clash)
    (planar_dir / "a.mdl").write_text('include "b.mdl"\n')
    (planar_dir / "b.mdl").write_text('include "a.mdl"\n')
    with pytest.raises(mdl.CheckError, match="include cycle: a.mdl -> b.mdl -> a.mdl"):
        mdl.check(path=planar_dir / "a.mdl")
    (planar_dir / "c.mdl").write_text('include "nowhere.mdl"\n')
    with pytest.raises(mdl.CheckError, match="not found"):
        mdl.check(path=planar_dir / "c.mdl")


# ---- settings ----------------------------------------------------------------------------------------------
def test_learn_and_simulate_settings():
    m = check("""
learn {
  horizon: 7
  exactly: true
  method: dp
  alpha: "1/k"
  init: 0
  interval: 100
  epsilon: 1e-6
  updates: 2 * 2500
  exploration: biased
  confidence: 0.9
  prune: bound
  merge_tol: 1e-8
  max_states: 1000
  seed: 42
}
simulate {
  time_limit: 20
  divergence: 1e30
  max_switches: 50
  max_zero_length: 5
  rtol: 1e-8
  atol: 1e-10
  event_tol: 1e-9
  graze_tol: 1e-4
  semantics: edge
}
""" + SYSTEM + "law k: u = x\n")
    assert m.learn == LearnSettings(
        horizon=7, exactly=True, method="dp", alpha="1/k", init="0.0", interval=100, epsilon=1e-6,
        updates=5000, exploration="biased", confidence=0.9, prune="bound", merge_tol=1e-8,
        max_states=1000, seed=42)
    assert isinstance(m.learn.horizon, int) and isinstance(m.learn.seed, int)
    assert m.simulate == SimSettings(
        time_limit=20, divergence=1e30, max_switches=50, max_zero_length=5, rtol=1e-8, atol=1e-10,
        event_tol=1e-9, graze_tol=1e-4, semantics="edge")


def test_setting_spellings():
    m = check('learn { alpha: 0.5\n init: optimistic\n method: "q" }\n' + SYSTEM + "law k: u = x\n")
    assert m.learn.alpha == "0.5" and m.learn.init == "optimistic" and m.learn.method == "q"
    with pytest.raises(mdl.MdlError, match="a second 'learn' block in this file"):  # one block per file
        check("learn { horizon: 3 }\nlearn { horizon: 4 }\n" + SYSTEM + "law k: u = x\n")
    defaults = check(SYSTEM + "law k: u = x\n")
    assert defaults.learn == LearnSettings() and defaults.simulate == SimSettings()
    discrete = check(SYSTEM.replace("continuous", "discrete").replace("flow x' = u", "next x = x + u")
                     + "law k: u = x\n")
    assert discrete.simulate == dataclasses.replace(SimSettings(), time_limit=10_000.0)


@pytest.mark.parametrize("block,message", [
    ("learn { horizn: 3 }", "unknown learn setting 'horizn'; did you mean 'horizon'?"),
    ("learn { rtol: 1e-3 }", "'rtol' belongs in the 'simulate' block"),
    ("learn { confidence: 1 }", r"'confidence' must be in \[0, 1\)"),
    ("learn { horizon: 2.5 }", "'horizon' takes a whole number"),
    ("learn { horizon: 3\n horizon: 4 }", "a second 'horizon' in this block"),
    ("learn { method: sarsa }", "'method' is one of q, dp"),
    ('learn { alpha: "1/n" }', "'alpha' is a number in"),
    ("simulate { semantics: late }", "'semantics' is one of level, edge"),
])
def test_setting_errors(block, message):
    with pytest.raises(mdl.CheckError, match=message):
        check(block + "\n" + SYSTEM + "law k: u = x\n")


@pytest.mark.parametrize("kind", ["learn { horizon: 3 }", "simulate { rtol: 1e-3 }"])
def test_settings_block_after_an_expression(kind):
    # planar.mdl without its cost block: the learn block follows an interrupt's expression
    check(SYSTEM + "law k: u = x\ninterrupt i: x[1] > 0\n" + kind + "\n")


# ---- an MDL file is data ----------------------------------------------------------------------------------
def _evaluate_everything(m) -> None:
    """Compile and evaluate every expression of a model, with margins and derivatives."""
    B, n, mm, k = 5, m.system.n, m.system.m, len(m.system.clocks)
    rng = default_rng(0)
    X, U, C = rng.uniform(0, 9, (B, n)), rng.uniform(-1, 1, (B, mm)), rng.uniform(0, 3, (B, k))
    exprs = list(m.system.flow) + [a for law in m.laws.values() for a in law.assigns]
    exprs += [e for e in (m.cost.running, m.cost.per_mode, m.cost.terminal, m.cost.goal) if e is not None]
    for e in exprs:
        out = compile_expr(e)(X, U, C)
        assert out.shape[0] == B
        if e.type.kind == "num":
            assert jvp(compile_expr(e), X, np.ones_like(X), U, np.ones_like(U), C, np.ones_like(C)).shape == out.shape
    for xi in m.interrupts.values():
        assert compile_expr(xi.cond)(X, U, C).shape == (B,)
        assert compile_margin(xi.cond)(X, U, C).shape == (B,)


def test_mdl_files_are_data(monkeypatch, tmp_path):
    best = tmp_path / "best.mdl"
    shutil.copy(PROGRAMS / "planar.mdl", tmp_path / "planar.mdl")
    best.write_text('include "planar.mdl"\nprogram best = (k2, xi2[3]) repeat 2 { (k1, xi1[3]) }\n')
    files = sorted(PROGRAMS.glob("*.mdl")) + [best]
    assert len(files) >= 6
    allowed = {f.resolve() for f in files} | {(tmp_path / "planar.mdl").resolve()}
    mdl.parse("problem warm")  # build the cached parser (it reads the grammar) before the trap
    calls: list[str] = []
    opened: set[Path] = set()

    def trap(name):
        def refuse(*args, **kwargs):
            calls.append(name)
            raise AssertionError(f"{name}() was called")
        return refuse

    real_open = io.open

    def guarded_open(file, *args, **kwargs):
        if isinstance(file, int) or Path(file).resolve() not in allowed:
            calls.append(f"open({file!r})")
            raise AssertionError(f"open({file!r}) was called")
        opened.add(Path(file).resolve())
        return real_open(file, *args, **kwargs)

    # The traps are lifted when the block exits, before pytest formats any failure.
    with monkeypatch.context() as mp:
        for name in ("eval", "exec", "compile"):
            mp.setattr(builtins, name, trap(name))
        mp.setattr(builtins, "open", guarded_open)
        mp.setattr(io, "open", guarded_open)  # pathlib opens through io.open
        for f in files:
            m = mdl.check(path=f)
            _evaluate_everything(m)
            for p in m.programs.values():
                assert len(p.flat()) == 3
        # Python-looking text is only ever a name the checker does not know.
        for text, message in [
            ("const a = __import__\n", "undefined name '__import__'"),
            ("const a = eval(1)\n", "unknown function 'eval'"),
            ("const a = open(0)\n", "unknown function 'open'"),
            ("const a = x.__class__\n", "only grids have fields"),
        ]:
            with pytest.raises(mdl.CheckError, match=message):
                mdl.check(text + SYSTEM, file="t.mdl")
        for text in ('include "x.mdl"; import os\n', 'const a = open("/etc/passwd")\n'):
            with pytest.raises(mdl.MdlSyntaxError):  # a string is not an expression
                mdl.check(text, file="t.mdl")
    assert calls == []
    assert opened == allowed  # every file was read, through the guard
