"""``mdl refine`` (mdl/analysis/refine.py, gradient.py, thresholds.py, refine_text.py and the
command): the exact gradient against central differences, the optimum against a
derivative-free optimiser on the same objective, the structure boundaries, the text that
runs to the reported cost, the JSON record, exit codes and the integer search."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize

import mdl
from mdl.analysis.gradient import Objective
from mdl.analysis.structure import Search, difference
from mdl.analysis.thresholds import find
from mdl.ui.cli import main

ROOT = Path(__file__).resolve().parent.parent
PLANAR = str(ROOT / "programs" / "planar.mdl")
MAZE45 = str(ROOT / "programs" / "maze45.mdl")
LEARNED = "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5])"  # planar's optimum, N = 5
LEARNED_COST = 0.49498959636580664
MAZE45_BEST = "(north, go[3]) (east, go[5]) (south, go[2]) (east, go[2]) (north, go[8]) (east, go[2])"

LINE = """problem line
system continuous {
  state x = 0
  input u
  flow x' = u
}
law go: u = 1
interrupt after[j in 1..5]: t >= j
interrupt past[j in 1..5]: x > j
modes (go, after[1..5]), (go, past[1..5])
cost {
  mode: -x
  terminal: (x - 3.5)^2
}
program best = (go, after[1]) (go, past[4])
"""

# A 2-D integrator that crosses a disc where the running cost jumps from 1 to 10: the
# chord, and so the cost, depends on the height the first mode stops at.
BLOB = """problem blob
system continuous {
  state p = [0, 0]
  input u[2]
  flow p' = u
}
obstacle blob = circle([2, 0], 1)
law north: u = [0, 1]
law east: u = [1, 0]
interrupt up[j in 1..4]: p[2] > 0.1 * j
interrupt ran[j in 1..5]: dist >= j
modes (north, up[1..4]), (east, ran[1..5])
cost {
  running: if inside(p, blob) then 10 else 1
  terminal: norm(p - [4, 0.5])
}
program best = (north, up[2]) (east, ran[4])
"""

# sin(3x) + 0.1x has a hump near x = 0.52 (height 1.0524) and a higher one near 2.6: the
# threshold 1.1 fires on the second, anything below 1.0524 on the first.
HUMP = """problem hump
system continuous {
  state x = 0
  input u
  flow x' = u
}
law go: u = 1
interrupt hit[j in 1..3]: sin(3 * x) + 0.1 * x > 1 + 0.05 * j
modes (go, hit[1..3])
cost {
  terminal: x^2
}
program best = (go, hit[2])
"""

WALK = """problem walk
system discrete {
  state p = 0
  input u
  next p = p + u
}
law right: u = 1
interrupt go[m in 1..9]: steps >= m
modes (right, go[1..9])
cost {
  terminal: abs(p - 5)
}
program best = (right, go[1]) (right, go[1])
"""

# Out at speed 1 for a1, back at speed 1/2 for a2: a running cost 0.2 x^2, a terminal cost.
TWO = """problem two
system continuous {
  state x = 0
  input u
  flow x' = u
}
law go: u = 1
law back: u = -0.5
interrupt dur[j in 1..4]: t >= j
modes {go, back} * {dur[1..4]}
cost {
  running: 0.2 * x^2
  terminal: (x - 1)^2
}
program best = (go, dur[2]) (back, dur[1])
"""

SINGLE = """problem single
system continuous {
  state x = 0
  input u
  flow x' = u
}
law go: u = 1
interrupt stop: x > 2
modes (go, stop)
cost {
  terminal: (x - 3)^2
}
program best = (go, stop)
"""


def objective(problem: mdl.Problem, program=None, free=False):
    """J(a) of a problem's program, and the program's own thresholds."""
    modes = tuple(problem.program(program).flat())
    found = find(problem.model, modes, free)
    return Objective(problem.model, modes, found, problem.system), np.array([t.value for t in found])


def central(obj, a, h):
    out = []
    for j in range(a.size):
        e = np.zeros(a.size)
        e[j] = h * max(1.0, abs(a[j]))
        out.append((obj(a + e).cost - obj(a - e).cost) / (2 * e[j]))
    return np.array(out)


# ---- the gradient -------------------------------------------------------------------------------
@pytest.mark.parametrize("source, program, h, rtol", [
    (PLANAR, LEARNED, 1e-6, 1e-5),  # affine modes: e^{A tau}, five switches
    (LINE, None, 1e-6, 1e-6),  # a clock threshold and a per-mode cost
    (BLOB, None, 1e-4, 1e-5),  # a running cost that jumps, crossed twice
    # a running cost over time, discounted per time (the weight gamma^t moves with tau)
    (TWO.replace("  terminal: (x - 1)^2\n", "  terminal: (x - 1)^2\n  discount: 0.9 per time\n"), None, 1e-6, 1e-6),
    # per time, a per-mode cost paid at its mode's end (gamma^tau c moves with tau), and a
    # jump crossed inside a straight mode (closed form), paid at gamma^(its time)
    (LINE.replace("  terminal: (x - 3.5)^2\n", "  terminal: (x - 3.5)^2\n  discount: 0.8 per time\n"), None,
     1e-6, 1e-6),
    (BLOB.replace("  terminal: norm(p - [4, 0.5])\n", "  terminal: norm(p - [4, 0.5])\n  discount: 0.9 per time\n"),
     None, 1e-4, 1e-5),
    (str(ROOT / "programs" / "planar_travel.mdl"), "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1])", 1e-6, 1e-6),
])
def test_gradient_matches_central_differences(source, program, h, rtol):
    obj, a = objective(mdl.load(source, file="<toy>"), program)
    e = obj(a)
    assert all(c == "interrupt" for c in e.signature[2])
    fd = central(obj, a, h)
    assert np.allclose(e.gradient, fd, rtol=rtol, atol=rtol * np.abs(fd).max()), (e.gradient, fd)


def test_the_jump_term_is_what_makes_the_disc_gradient_right():
    obj, a = objective(mdl.load(BLOB, file="<toy>"))
    e = obj(a)
    assert e.signature[4] == (0, 2)  # the second mode enters and leaves the disc
    # Without the jump term the height would only move the terminal cost (slope -1 here).
    assert e.gradient[0] < -4


@pytest.mark.slow
def test_gradient_of_a_nonlinear_mode_with_a_distance_clock():
    problem = mdl.load(str(ROOT / "programs" / "unicycle.mdl"))
    obj, a = objective(problem, "(go, ran[1]) (left, aimed) (go, ran[1]) (go, ran[3])")
    assert np.allclose(obj(a).gradient, central(obj, a, 1e-6), rtol=1e-6)


# ---- the optimum ---------------------------------------------------------------------------------
def test_planar_refined_below_the_learned_optimum():
    r = mdl.load(PLANAR).refine(LEARNED)
    assert r.status == "ok" and r.boundary is None
    assert r.cost_before == pytest.approx(LEARNED_COST, abs=1e-12)
    assert r.cost < 0.4872 < LEARNED_COST
    assert r.gradient_norm < 1e-4
    lo, hi = 0.75 ** 5, 0.75
    assert all(lo <= v <= hi for v in r.values)


def nelder_mead(obj, a0, bounds, nominal, step):
    """A derivative-free minimum of the same objective: the cost of the same structure,
    infinite outside it, from a small first simplex (it stays in refine's basin)."""
    lo, hi = [b[0] for b in bounds], [b[1] for b in bounds]

    def cost(a):
        e = obj(np.clip(a, lo, hi))
        return e.cost if e.signature == nominal.signature else math.inf

    simplex = np.vstack([a0] + [np.clip(a0 - step * np.eye(a0.size)[j], lo, hi) for j in range(a0.size)])
    return scipy.optimize.minimize(cost, a0, method="Nelder-Mead", bounds=bounds,
                                   options={"initial_simplex": simplex, "xatol": 1e-9, "fatol": 1e-12,
                                            "maxfev": 2000})  # to 3e-15 of refine's cost on planar


@pytest.mark.slow
def test_refine_agrees_with_nelder_mead_on_a_running_cost():
    problem = mdl.load(TWO, file="<toy>")
    obj, a0 = objective(problem)
    bounds = [(1.0, 4.0)] * 2
    nm = nelder_mead(obj, a0, bounds, obj(a0), 0.1)
    r = problem.refine()
    assert r.status == "ok" and r.cost < r.cost_before
    assert r.cost <= nm.fun + 1e-9 and abs(r.cost - nm.fun) < 1e-7
    assert np.allclose(r.values, nm.x, atol=1e-4)


@pytest.mark.slow
def test_refine_agrees_with_a_derivative_free_optimiser_on_the_same_objective():
    problem = mdl.load(PLANAR)
    obj, a0 = objective(problem, LEARNED)
    nominal = obj(a0)
    bounds = [(t.lower, t.upper) for t in find(problem.model, tuple(problem.program(LEARNED).flat()))]
    # (the same structure has worse basins further out: 4.56 and more)
    nm = nelder_mead(obj, a0, bounds, nominal, 1e-3)
    r = problem.refine(LEARNED)
    assert nm.fun < LEARNED_COST - 0.007
    assert r.cost <= nm.fun + 1e-8
    assert abs(r.cost - nm.fun) < 1e-6


def test_a_threshold_outside_a_family_moves_only_when_free():
    problem = mdl.load(SINGLE, file="<toy>")
    fixed = problem.refine()
    assert fixed.status == "unchanged" and fixed.values[0] == 2 and fixed.thresholds[0].fixed
    free = problem.refine(free=True)
    assert free.status == "ok" and free.values[0] == pytest.approx(3, abs=1e-6) and free.cost < 1e-10


# ---- the structure -------------------------------------------------------------------------------
def test_a_switch_that_would_vanish_stops_the_search_at_its_boundary():
    r = mdl.load(LINE, file="<toy>").refine()
    assert r.status == "boundary"
    assert "switch 2 ((go, past[4])) would vanish" in r.boundary
    # the first mode runs up to where the second starts on its surface; the second stays
    # at its own optimum x = 4
    assert r.values == pytest.approx([4, 4], abs=1e-6)
    assert r.trace.segments[1].cause == "interrupt"
    assert r.cost == pytest.approx(-7.75, abs=1e-6)


@pytest.mark.slow
def test_a_running_cost_jump_crossed_another_number_of_times_is_a_boundary():
    r = mdl.load(BLOB, file="<toy>").refine()
    assert r.status == "boundary" and "jump of the running cost 1 times, not 2" in r.boundary
    assert r.cost < r.cost_before


@pytest.mark.slow
def test_a_switch_at_another_crossing_is_a_boundary():
    problem = mdl.load(HUMP, file="<toy>")
    obj, a = objective(problem)
    names = [problem.model.mode_name(m) for m in problem.program().flat()]
    search = Search(problem.model, obj, obj(a), names)
    far = obj(np.array([1.0]))  # fires on the first hump: the same causes, another crossing
    assert difference(names, search.nominal, far) is None
    assert "different crossing" in search.reason(search.nominal, far)
    r = problem.refine()
    assert r.status == "boundary" and ("crossing" in r.boundary or "graze" in r.boundary)
    assert 1.0524 < r.values[0] < 1.1 and r.trace.segments[0].duration > 2


def test_a_program_that_does_not_complete_is_refused():
    with pytest.raises(mdl.MdlRuntimeError, match="does not complete"):
        mdl.load(PLANAR).refine("(k1, xi2[1])")


# ---- discrete: the integer search ------------------------------------------------------------------
def test_discrete_thresholds_over_steps_are_searched_over_integers():
    r = mdl.load(WALK, file="<toy>").refine()
    assert r.method == "integer" and r.status == "ok"
    assert r.cost_before == 3 and r.cost == 0
    assert all(float(v).is_integer() for v in r.values) and sum(r.values) == 5
    assert math.isnan(r.gradient_norm)


@pytest.mark.slow
def test_maze45_optimum_has_no_better_integer_neighbour():
    r = mdl.load(MAZE45).refine(MAZE45_BEST)
    assert r.status == "unchanged" and r.cost == r.cost_before == 6
    assert list(r.values) == [3, 5, 2, 2, 8, 2]
    assert r.evaluations == 3 ** 6  # the whole neighbourhood of +-1, and the program itself


# ---- starts ------------------------------------------------------------------------------------------
def test_starts_come_from_one_seeded_generator():
    problem = mdl.load(PLANAR)
    a = problem.refine(LEARNED, starts=2, seed=5, iterations=5)
    b = problem.refine(LEARNED, starts=2, seed=5, iterations=5)
    c = problem.refine(LEARNED, starts=2, seed=6, iterations=5)
    assert len(a.starts) == 2
    first = [list(s["parameters"]) for s in a.starts]
    assert first == [list(s["parameters"]) for s in b.starts]
    assert first[1:] != [list(s["parameters"]) for s in c.starts][1:]
    assert a.cost <= a.starts[0].get("cost", math.inf)


def test_usage_errors_of_the_api():
    with pytest.raises(mdl.UsageError):
        mdl.load(PLANAR).refine(LEARNED, starts=0)


# ---- the text -------------------------------------------------------------------------------------
def learned_file(tmp_path) -> Path:
    best = tmp_path / "best.mdl"
    best.write_text(f'// learned\ninclude "{PLANAR}"\n\nprogram best = {LEARNED}\n', encoding="utf-8")
    return best


def test_refined_text_runs_with_mdl_run_to_the_reported_cost(cli, capsys, tmp_path):
    best = learned_file(tmp_path)
    out = tmp_path / "sub" / "refined.mdl"
    out.parent.mkdir()
    code, stdout, err = cli("refine", str(best), "-o", str(out), "--json")
    assert code == 0 and "wrote" in err
    record = json.loads(stdout)
    text = out.read_text(encoding="utf-8")
    assert text.startswith("// refined by mdl from best.mdl")
    assert f"cost before {0.494989596366}" in text and "// learned" in text
    assert 'include "../' in text  # relative to where the text was written
    assert "interrupt xi2_1r: x[1]^2 < " in text
    assert "program best = (k2, xi2_1r)" in text
    # the exact float reads back
    value = float(text.split("interrupt xi2_1r: x[1]^2 < ")[1].split()[0])
    assert value == record["parameters"][0]
    code, stdout, _ = cli("run", str(out), "--json")
    assert code == 0
    assert json.loads(stdout)["cost"] == pytest.approx(record["cost"], rel=1e-9, abs=1e-12)


def test_text_on_stdout_includes_relative_to_the_working_directory(cli, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, stdout, _ = cli("refine", PLANAR, "--modes", LEARNED, "-q")
    assert code == 0
    assert "program refined = " in stdout and "include " in stdout
    model = mdl.load(stdout, file=str(tmp_path / "x.mdl"))
    assert model.run().cost < LEARNED_COST


def test_json_record_has_the_documented_keys(cli, capsys):
    code, stdout, _ = cli("refine", PLANAR, "--modes", LEARNED, "--json", "-q")
    assert code == 0
    r = json.loads(stdout)
    for key in ("cost", "cost_before", "parameters_before", "parameters", "gradient_norm", "iterations",
                "status", "message", "boundary", "thresholds", "starts", "evaluations", "program"):
        assert key in r
    assert len(r["parameters"]) == len(r["parameters_before"]) == len(r["thresholds"]) == 5
    assert isinstance(r["iterations"], int) and r["cost"] < r["cost_before"]
    assert r["thresholds"][0]["interrupt"] == "xi2[3]" and r["thresholds"][0]["lower"] == 0.75 ** 5


def test_plot_draws_both_runs(cli, capsys, tmp_path):
    png = tmp_path / "refine.png"
    code, _, err = cli("refine", PLANAR, "--modes", LEARNED, "-q", "--plot", str(png))
    assert code == 0 and png.stat().st_size > 1000 and f"wrote {png}" in err


@pytest.mark.parametrize("args, code", [
    (("--starts", "0"), 2),
    (("--program", "best"), 2),  # with --modes too
    (("--plot", "x.txt"), 2),
    (("--iterations", "-1"), 2),
])
def test_usage_errors_exit_2(cli, capsys, args, code):
    got, _, err = cli("refine", PLANAR, "--modes", LEARNED, *args)
    assert got == code and "Error" in err


def test_bad_input_exits_1_and_a_run_in_chi_infinity_exits_3(cli, capsys, tmp_path):
    bad = tmp_path / "bad.mdl"
    bad.write_text("law k1: u = \n", encoding="utf-8")
    code, _, err = cli("refine", str(bad))
    assert code == 1 and "bad.mdl:" in err
    code, _, err = cli("refine", PLANAR, "--modes", "(k1, xi2[1])")
    assert code == 3 and "does not complete" in err


def test_discrete_text_holds_whole_numbers(cli, capsys, tmp_path):
    walk = tmp_path / "walk.mdl"
    walk.write_text(WALK, encoding="utf-8")
    code, stdout, _ = cli("refine", str(walk), "-q")
    assert code == 0
    assert "interrupt go_1r: steps >= 2" in stdout and "interrupt go_2r: steps >= 3" in stdout
    assert "program best = (right, go_1r) (right, go_2r)" in stdout
    assert mdl.load(stdout, file=str(tmp_path / "out.mdl")).run().cost == 0


def test_new_names_do_not_clash_and_a_chosen_program_keeps_its_name(cli, capsys, tmp_path):
    text = (Path(PLANAR).read_text(encoding="utf-8") + "const xi2_1r = 2\n"
            + f"program first = {LEARNED}\nprogram second = (k2, xi2[3]) (k1, xi1[3])\n")
    source = tmp_path / "two.mdl"
    source.write_text(text, encoding="utf-8")
    code, stdout, _ = cli("refine", str(source), "--program", "first", "-q")
    assert code == 0
    assert "interrupt xi2_1r2: x[1]^2 < " in stdout and "const xi2_1r = 2" in stdout
    assert "program first = (k2, xi2_1r2)" in stdout and "program second" not in stdout
    refined = mdl.load(stdout, file=str(tmp_path / "out.mdl"))
    assert refined.run().cost < LEARNED_COST


def test_an_empty_program_has_nothing_to_tune_and_is_written_as_it_is(tmp_path, capsys):
    # planar_travel's optimum is the empty program: refining it is no error.
    learned = tmp_path / "best.mdl"
    learned.write_text(f'include "{ROOT.as_posix()}/programs/planar_travel.mdl"\nprogram best =\n')
    out = tmp_path / "refined.mdl"
    assert main(["refine", str(learned), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "nothing to tune: the program is empty; 0 iterations, 1 run)" in err
    assert main(["run", str(out), "-q"]) == 0 and "cost: 1.414213562" in capsys.readouterr().out


def test_a_problem_that_declares_a_program_of_its_own_refines(capsys, tmp_path, monkeypatch):
    """The language reference's own example declares a program: the learned file then
    includes a problem with a program, and the check run took that one (the first of the
    model) where `mdl run` runs the one the file declares itself."""
    monkeypatch.chdir(tmp_path)
    problem = tmp_path / "copy.mdl"
    problem.write_text((ROOT / "programs" / "planar.mdl").read_text()
                       + "program mine = (k2, xi2[3]) (k1, xi1[3])\n")
    assert main(["learn", str(problem), "-o", "best.mdl", "-q"]) == 0
    for extra in ([], ["--program", "best"]):
        assert main(["refine", "best.mdl", "-o", "refined.mdl", *extra]) == 0, capsys.readouterr().err
        capsys.readouterr()
        assert main(["run", "refined.mdl", "-q"]) == 0
        assert "cost: 0.4871392896" in capsys.readouterr().out
    # The included problem's own program, refined: a name of its own beside it.
    assert main(["refine", "best.mdl", "--program", "mine", "-o", "mine.mdl"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    assert "program mine_refined = " in (tmp_path / "mine.mdl").read_text()
    assert main(["run", "mine.mdl", "-q"]) == 0


def test_why_the_optimiser_stopped_is_said_in_words():
    """scipy 1.15+ says 'ABNORMAL: ' and nothing more for a failed line search: mdl says
    what it means, with scipy's words beside it; convergence says nothing."""
    from types import SimpleNamespace

    from mdl.analysis.optimiser import why_stopped

    assert why_stopped(SimpleNamespace(success=True, message="CONVERGENCE: ...")) is None
    for raw in ("ABNORMAL: ", "ABNORMAL_TERMINATION_IN_LNSRCH"):
        words = why_stopped(SimpleNamespace(success=False, message=raw))
        assert words.startswith("the line search found no lower point") and repr(raw.strip()) in words
    assert "iteration limit" in why_stopped(SimpleNamespace(success=False, message="STOP: TOTAL NO. OF ITERATIONS "
                                                                                   "REACHED LIMIT"))
    odd = why_stopped(SimpleNamespace(success=False, message="something new"))
    assert odd.startswith("L-BFGS-B stopped") and "'something new'" in odd


def test_the_picture_tells_before_from_after():
    """Refining planar moves the end by 0.088 in a picture 8 wide: an inset round the two
    ends shows it, the legend (beside the axes, off the data) gives both ends and costs."""
    from mdl.plot.refine import plot_refine

    problem = mdl.load(PLANAR)
    result = problem.refine(LEARNED)
    trace, checked = result.rerun(PLANAR)
    fig = plot_refine(problem.model, result.trace_before, checked, trace, system=problem.system)
    ax = fig.axes[0]
    insets = ax.child_axes
    assert len(insets) == 1
    (x0, x1), (y0, y1) = insets[0].get_xlim(), insets[0].get_ylim()
    end = trace.final_state
    assert x0 < end[0] < x1 and y0 < end[1] < y1 and x1 - x0 < 0.1 * (ax.get_xlim()[1] - ax.get_xlim()[0])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("end before (0.4871, -0.08781)") for t in labels)
    assert any(t.startswith("end refined") and "0.487139" in t for t in labels)
    assert ax.get_legend().get_bbox_to_anchor().x0 >= ax.get_window_extent().x1 - 1  # beside the axes


@pytest.mark.slow
def test_a_no_op_that_changes_nothing_is_left_out_of_the_refined_text(cli, capsys, tmp_path):
    """(k1, xi1[2]) after (k1, xi1[3]) is a no-op: the refined text leaves it out, and runs
    to the same cost; where a no-op pays a per-mode cost it stays."""
    with_noop = "(k2, xi2[3]) (k1, xi1[3]) (k1, xi1[2]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5])"
    out = tmp_path / "refined.mdl"
    code, _, err = cli("refine", PLANAR, "--modes", with_noop, "-o", str(out), "-q")
    assert code == 0, err
    text = out.read_text()
    assert "1 no-op mode left out" in text
    program = next(line for line in text.splitlines() if line.startswith("program "))
    assert program.count("(") == 5 and "(k1, xi1[2])" not in program
    # A refined interrupt is named by its mode's position in the refined string: the
    # fifth mode given is the fourth written.
    assert "(k1, xi1_4r)" in program and "_5r" not in program
    code, stdout, _ = cli("run", str(out), "--json")
    run = json.loads(stdout)
    assert code == 0 and not any(s["cause"] == "noop" for s in run["segments"])
    assert run["cost"] == pytest.approx(0.4871392896278393, rel=1e-9)
    paid = tmp_path / "paid.mdl"
    paid.write_text(Path(PLANAR).read_text().replace("cost {", "cost {\n  mode: 0.01", 1))
    code, stdout, _ = cli("refine", str(paid), "--modes", with_noop, "-q")
    assert code == 0 and "no-op mode left out" not in stdout and "(k1, xi1[2])" in stdout
