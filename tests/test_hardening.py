"""Hostile and mistaken input, second round: each class of break gets a case.

Every case must end in mdl's contract: a positioned diagnostic (exit 1) or a usage error
(exit 2) or a runtime failure with its reason (exit 3), never a traceback, a hang,
unbounded memory, a file read or written that should not be, or a wrong answer given
silently.  (The cases of the attack itself are kept apart; these are this project's own.)
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

import mdl
from mdl.learn.learner import learn
from mdl.ui.cli import main

ROOT = Path(__file__).resolve().parent.parent
SYSTEM = "system continuous {\n  state x = [1, 1]\n  input u[2]\n  flow x' = u\n}\n"
MODES = "law k: u = [-1, 0]\ninterrupt i: x[1] < 0\nmodes (k, i)\n"


# ---- includes --------------------------------------------------------------------------------
@pytest.mark.slow
def test_an_include_graph_that_grows_exponentially_is_refused_at_once(tmp_path):
    # f0 includes f1 eight times, f1 includes f2 eight times, ...: 8^12 statements.
    for i in range(12):
        body = "\n".join(f'include "f{i + 1}.mdl"' for _ in range(8)) if i < 11 else "const a = 1"
        (tmp_path / f"f{i}.mdl").write_text(body + "\n")
    (tmp_path / "f11.mdl").write_text("const a = 1\n")
    t0 = time.perf_counter()
    with pytest.raises(mdl.MdlError, match="statements once every include is expanded; .*MDL_MAX_STATEMENTS"):
        mdl.check(path=tmp_path / "f0.mdl")
    assert time.perf_counter() - t0 < 10


def test_a_fifo_is_not_read(cli, tmp_path, capsys):
    fifo = tmp_path / "pipe.mdl"
    os.mkfifo(fifo)
    code, _, err = cli("check", str(fifo))
    assert code == 1 and "not a regular file" in err
    (tmp_path / "main.mdl").write_text('include "pipe.mdl"\n' + SYSTEM + MODES)
    code, _, err = cli("check", str(tmp_path / "main.mdl"))
    assert code == 1 and "not a regular file" in err and "main.mdl:1:1" in err


def test_an_include_through_a_link_is_judged_by_its_target(cli, tmp_path, capsys):
    secret = tmp_path / "secret.txt"
    secret.write_text("password = hunter2\n")
    (tmp_path / "x.mdl").symlink_to(secret)
    (tmp_path / "main.mdl").write_text('include "x.mdl"\n' + SYSTEM + MODES)
    code, _, err = cli("check", str(tmp_path / "main.mdl"))
    assert code == 1 and "is a link to 'secret.txt'" in err
    assert "hunter2" not in err


def test_a_symlink_loop_is_a_diagnostic(cli, tmp_path, capsys):
    (tmp_path / "a.mdl").symlink_to(tmp_path / "b.mdl")
    (tmp_path / "b.mdl").symlink_to(tmp_path / "a.mdl")
    (tmp_path / "main.mdl").write_text('include "a.mdl"\n' + SYSTEM + MODES)
    code, _, err = cli("check", str(tmp_path / "main.mdl"))
    assert code == 1 and "main.mdl:1:1: error: cannot include 'a.mdl'" in err
    code, _, err = cli("check", str(tmp_path / "a.mdl"))
    assert code == 1 and "cannot read" in err


# ---- sizes -----------------------------------------------------------------------------------
def test_a_huge_state_is_refused_before_any_matrix_is_built():
    text = "system continuous {\n  state x[1500] = 0\n  state y[1500] = 0\n  input u\n  flow x' = u\n  flow y' = u\n}\n"
    with pytest.raises(mdl.MdlError, match="more than 2000 components.*MDL_MAX_STATE_SIZE") as err:
        mdl.check(text, file="big.mdl")
    assert str(err.value.span).startswith("big.mdl:3:")  # where the state passes the limit


@pytest.mark.slow
def test_ten_thousand_modes_are_refused_before_their_tables_are_allocated(monkeypatch):
    monkeypatch.setenv("MDL_MAX_TABLE_BYTES", str(64 << 20))  # 64 MB
    text = SYSTEM + "law k: u = [-1, 0]\ninterrupt i[j in 1..10000]: x[1] < 1 - j / 20000\nmodes (k, i[1..10000])\n"
    with pytest.raises(mdl.MdlRuntimeError, match=r"transition table would take 11\d.\d MiB, more than the limit of "
                                                  r"64.0 MiB \(set MDL_MAX_TABLE_BYTES"):
        learn(mdl.check(text, file="many.mdl"), horizon=3, method="dp")


@pytest.mark.slow  # 2000 modes to depth 1: 8-19 s here
def test_a_table_that_would_outgrow_the_limit_stops_with_the_best_so_far(monkeypatch):
    # 2000 modes from x0 reach 2000 states at depth 1: the table for them passes 80 MB,
    # so exploration stops there, keeping the best program over what was explored.
    monkeypatch.setenv("MDL_MAX_TABLE_BYTES", str(80 << 20))
    text = SYSTEM + "law k: u = [-1, 0]\ninterrupt i[j in 1..2000]: x[1] < 1 - j / 4000\nmodes (k, i[1..2000])\n"
    result = learn(mdl.check(text, file="many.mdl"), horizon=3, method="dp")
    assert result.stopped == "memory_limit" and result.status == "incomplete"
    assert "MDL_MAX_TABLE_BYTES" in result.message and result.distinct > 1000


def test_a_long_horizon_over_few_states_is_bounded_by_nodes():
    # The maze has 100 cells; at N = 10^5 the (state, depth) nodes, not the states, grow.
    model = mdl.check(path=ROOT / "programs" / "maze.mdl")
    t0 = time.perf_counter()
    result = learn(model, horizon=100_000, method="dp", max_states=500)
    assert result.stopped == "state_limit" and "(state, depth) nodes" in result.message
    assert time.perf_counter() - t0 < 30


# ---- numbers ---------------------------------------------------------------------------------
def test_a_merge_tolerance_finer_than_its_cells_can_hold_is_refused():
    with pytest.raises(mdl.MdlError, match="'merge_tol' must be at least 1e-15") as err:
        mdl.check(SYSTEM + MODES + "learn { merge_tol: 1e-20 }\n", file="tol.mdl")
    assert str(err.value.span).startswith("tol.mdl:9:")


def test_bound_pruning_of_costs_that_may_be_negative_is_found_by_check(cli, tmp_path, capsys):
    f = tmp_path / "neg.mdl"
    f.write_text(SYSTEM + MODES + "cost { terminal: x[1] }\nlearn { prune: bound }\n")
    code, _, err = cli("check", str(f))
    assert code == 1 and f"{f}:10:9: error: prune: bound needs costs that are provably non-negative" in err


def test_norm_of_huge_and_tiny_states_does_not_overflow():
    text = ("system continuous {\n  state x = [1e200, 1e200]\n  input u[2]\n  flow x' = u\n}\n"
            "law k: u = [0, 0]\ninterrupt i: norm(x) > 1e250 or norm(x) < 1e300\nmodes (k, i)\n"
            "program p = (k, i)\ncost { terminal: norm(x) }\nsimulate { divergence: 1e300 }\n")
    trace = mdl.load(text, file="n.mdl").run()
    assert math.isclose(trace.cost, math.sqrt(2) * 1e200, rel_tol=1e-15)
    tiny = mdl.load(text.replace("1e200, 1e200", "3e-200, 4e-200"), file="n.mdl").run()
    assert math.isclose(tiny.cost, 5e-200, rel_tol=1e-15)


# ---- states beyond the bound at entry (issue 30, item 1) ------------------------------------
BIG = """system continuous {
  state x = [1e200, -1e200]
  input u[2]
  flow x' = u
}
law k2: u = -x
interrupt lo: norm(x) < 1
modes (k2, lo)
program p = (k2, lo) (k2, lo)
cost { terminal: norm(x) }
"""


@pytest.mark.parametrize("start", ["1e200, -1e200", "1e300, -1e300", "1e100, -1e100"])
def test_a_start_beyond_the_divergence_bound_ends_in_chi_infinity_at_once(start):
    # At 1e200 both modes were no-ops (status ok): the entry rule's surface test was
    # decided by |x|^2 = inf.  Beyond simulate.divergence (1e40) the run ends in chi-infinity
    # before any entry rule, where it stands.
    trace = mdl.load(BIG.replace("1e200, -1e200", start), file="big.mdl").run()
    assert trace.status == "incomplete" and trace.cause == "diverged"
    assert [s.cause for s in trace.segments] == ["diverged"] and trace.segments[0].duration == 0
    assert trace.final_state == tuple(float(v) for v in start.split(","))


def test_a_start_beyond_the_bound_is_refused_with_a_picture_and_exit_3(cli, tmp_path):
    f = tmp_path / "big.mdl"
    f.write_text(BIG)
    code, out, err = cli("run", str(f), "--plot", str(tmp_path / "big.png"), "-q")
    assert code == 3 and "status: incomplete" in out and "divergence bound" in err


@pytest.mark.parametrize("text", [
    # |x|^2 overflows: the state is within the bound (1e300) but the surface test's norm was inf.
    BIG.replace("cost {", "simulate { divergence: 1e300 }\ncost {"),
    # The gradient's squares overflow (7e234^2): x^7 < 1 at x = 1e39 was on "the surface".
    "system continuous {\n  state x = 1e39\n  input u\n  flow x' = u\n}\nlaw k2: u = -x\n"
    "interrupt lo: x^7 < 1\nmodes (k2, lo)\nprogram p = (k2, lo)\n",
])
def test_no_entry_rule_is_decided_by_an_overflowed_level(text):
    trace = mdl.load(text, file="big.mdl").run()
    assert trace.segments[0].cause != "noop"  # the interrupt does not hold: the mode runs
    assert trace.segments[0].duration > 0


def test_a_discrete_state_beyond_the_bound_ends_in_chi_infinity_at_entry():
    # p doubles; "p[1] > 6e39" first holds at 2^133 = 1.09e40, past the bound of 1e40: the
    # first mode ends by its interrupt there, and the second, whose interrupt holds at entry,
    # was a no-op (status ok).  So was a start at 1e200.
    text = ("system discrete {\n  state p = [1, 0]\n  input u[2]\n  next p = 2 * p + u\n}\n"
            "law double: u = [0, 0]\ninterrupt big: p[1] > 6e39\nmodes (double, big)\n"
            "program twice = (double, big) (double, big)\n")
    trace = mdl.load(text, file="d.mdl").run()
    assert [s.cause for s in trace.segments] == ["interrupt", "diverged"]
    assert trace.segments[0].state[0] == 2.0**133 and trace.segments[1].duration == 0
    start = mdl.load(text.replace("[1, 0]", "[1e200, 0]"), file="d.mdl").run()
    assert [s.cause for s in start.segments] == ["diverged"] and start.final_state == (1e200, 0.0)


# ---- discrete modes that never end ----------------------------------------------------------
DISCRETE = """system discrete {
  state p = [0, 0]
  input d[2]
  next p = p + d
}
law stay: d = [0, 0]
interrupt never: p[1] > 5
modes (stay, never)
program run = (stay, never)
"""


def test_a_discrete_mode_that_never_fires_ends_at_the_step_cap(monkeypatch):
    from mdl.sim import run_mode as simulator

    monkeypatch.setattr(simulator, "MAX_STEPS", 3000)  # 200000 in use: the same rule, sooner
    trace = mdl.load(DISCRETE + "simulate { time_limit: 1e12 }\n", file="d.mdl").run()
    assert trace.cause == "step_limit" and trace.segments[0].duration == 3000


@pytest.mark.slow
def test_a_discrete_mode_obeys_the_time_limit_of_the_command(cli, capsys, tmp_path):
    f = tmp_path / "d.mdl"
    # A state of 2000 components makes each step slow enough to watch the clock.
    f.write_text(DISCRETE.replace("[0, 0]", "[" + ", ".join(["0"] * 1000) + "]").replace("d[2]", "d[1000]")
                 .replace("d = [0, 0]", "d = 0 * p") + "simulate { time_limit: 1e12 }\n")
    t0 = time.perf_counter()
    code, out, err = cli("run", str(f), "--time-limit", "1", "-q")
    assert code == 3 and "deadline" in err or "stopped" in err
    assert time.perf_counter() - t0 < 20


def test_learning_with_a_discrete_mode_that_never_fires_ends(monkeypatch):
    from mdl.sim import run_mode as simulator

    monkeypatch.setattr(simulator, "MAX_STEPS", 3000)
    model = mdl.check(DISCRETE + "simulate { time_limit: 1e12 }\n", file="d.mdl")
    result = learn(model, horizon=1, method="dp")
    assert result.stats.chi == 1 and result.stats.chi_causes == {"step_limit": 1}
    assert np.isfinite(result.cost)


# A frontier of 20 states whose 20 waiting modes never fire (at x0 they are no-ops): 400
# runs to the limit of 2e5 steps, half a minute of the core in one chunk of exploration (a
# state of 202 components makes each step slow), which ended only after the chunk.
WAITING = """system discrete {
  state p = [0, 0]
  state q = [%s]
  input d[2]
  next p = p + d
  next q = q + d[2]
}
law walk[k in 1..20]: d = [k, sqrt(k)]
law wait[k in 1..20]: d = [0, 0.001 * k]
interrupt once: steps >= 1
interrupt never: p[1] < 0.5
modes (walk[1..20], once), (wait[1..20], never)
cost { terminal: norm(p - [30, 9]) }
learn { horizon: 3 method: dp%s }
simulate { time_limit: 1e300 }
""" % (", ".join(["0"] * 200), "%s")


@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_learning_discrete_modes_that_never_fire_holds_the_time_limit(cli, tmp_path, monkeypatch, workers):
    # Issue 30, item 2: the budget is watched inside the modes, in this process and in the
    # worker processes, not only between chunks.
    from mdl.learn import explorer

    monkeypatch.setattr(explorer, "PARALLEL_MIN", 100)  # the workers take the frontier of depth 1
    f = tmp_path / "wait.mdl"
    f.write_text(WAITING % f" workers: {workers}")
    t0 = time.perf_counter()
    code, out, err = cli("learn", str(f), "--time-limit", "3", "-q")
    assert code == 3 and "the time limit of 3 s ran out" in err
    assert "program best = (walk[20], once)" in out  # the best of depth 1, from the part explored
    assert time.perf_counter() - t0 < 12


# ---- command-line values -------------------------------------------------------------------
PLANAR = str(ROOT / "programs" / "planar.mdl")
ONE = ["--modes", "(k2, xi2[3])"]


@pytest.mark.parametrize("args", [
    ["learn", PLANAR, "--time-limit", "nan"], ["learn", PLANAR, "--time-limit", "inf"],
    ["learn", PLANAR, "--time-limit", "-1"], ["learn", PLANAR, "--seed", "-1"],
    ["run", PLANAR, *ONE, "--time-limit", "nan"], ["run", PLANAR, *ONE, "--x0", "nan,1"],
    ["run", PLANAR, *ONE, "--x0", "1e400,1"], ["robust", PLANAR, *ONE, "--seed", "-5"],
    ["robust", PLANAR, *ONE, "--radius", "nan"], ["robust", PLANAR, *ONE, "--radius", "-1"],
    ["robust", PLANAR, *ONE, "--horizon", "0"], ["robust", PLANAR, *ONE, "--samples", "-2"],
    ["robust", PLANAR, *ONE, "--samples", "100000000000"], ["graph", PLANAR, "--seed", "-1"],
])
def test_a_value_out_of_range_is_a_usage_error_before_any_work(cli, capsys, args):
    code, out, err = cli(*args)
    assert code == 2 and out == ""
    assert "Invalid value" in err or "must be at most" in err


def test_the_api_says_the_same_of_the_same_values():
    problem = mdl.load(PLANAR)
    for kwargs in ({"time_limit": math.nan}, {"seed": -1}):
        with pytest.raises(mdl.UsageError):
            problem.learn(**kwargs)
    with pytest.raises(mdl.UsageError, match="finite"):
        problem.analyse(problem.program("(k2, xi2[3])"), x0=[math.inf, 1.0])


# ---- stdout that cannot be written ---------------------------------------------------------
def _mdl(*args, **kwargs):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "mdl", *args], capture_output=False, text=True, **kwargs)


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_stdout_on_a_full_disk_is_a_one_line_runtime_error(tmp_path):
    import subprocess

    with open("/dev/full", "w") as full:
        done = _mdl("check", PLANAR, stdout=full, stderr=subprocess.PIPE)
    assert done.returncode == 3
    assert done.stderr.strip().splitlines() == ["stdout: error: cannot write: No space left on device"]


@pytest.mark.slow
def test_a_reader_that_stops_early_ends_the_command_quietly():
    import subprocess
    import sys

    # GraphML of the planar machine at N = 4 is megabytes: the pipe fills and the reader goes.
    p = subprocess.Popen([sys.executable, "-m", "mdl", "graph", PLANAR, "-N", "4", "--format", "graphml", "-q"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout.read(100).startswith(b"<?xml")
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=300) == 0, err
    assert err == ""


def test_an_end_of_input_is_not_reported_as_an_interruption(cli, capsys, monkeypatch):
    import mdl.ui.cli as cli_module

    def eof(*args, **kwargs):
        raise EOFError

    monkeypatch.setattr(cli_module, "load", eof)
    code, out, err = cli("learn", PLANAR)
    assert code == 3 and "unexpected end of input" in err and "interrupted" not in err


# ---- pictures of runs that fail ------------------------------------------------------------
FAULTS = ROOT / "tests" / "cases" / "faults"


@pytest.mark.parametrize("case", ["explosive_linear", "finite_time_blowup", "never_fires", "division_by_zero_at_entry"])
def test_a_run_ending_in_chi_infinity_is_drawn_up_to_its_fault_at_a_readable_scale(case):
    problem = mdl.load(FAULTS / f"{case}.mdl")
    trace = problem.run()
    assert trace.status == "incomplete"
    ax = problem.plot(trace).axes[0]
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert all(math.isfinite(v) for v in (x0, x1, y0, y1)) and max(abs(x1), abs(y1)) < 1e6
    labels = ax.get_legend_handles_labels()[1]
    assert any("chi-infinity" in label for label in labels) or trace.segments[0].duration == 0
    if problem.model.system.n == 1:
        assert ax.get_xlabel() == "t"


def test_the_failed_mode_of_a_planar_run_is_drawn_dashed_after_the_good_ones():
    problem = mdl.load(ROOT / "programs" / "planar.mdl")
    trace = problem.run("(k2, xi2[3]) (k1, xi2[5])")  # the second never meets its surface
    assert [s.cause for s in trace.segments] == ["interrupt", "diverged"]
    ax = problem.plot(trace).axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert lines["1: (k2, xi2[3])"].get_linestyle() == "-"
    assert lines["2: (k1, xi2[5]), chi-infinity (diverged)"].get_linestyle() == "--"
    assert ax.get_xlim()[1] < 1e3


# ---- file names that are not UTF-8 ---------------------------------------------------------
@pytest.mark.skipif(os.name != "posix", reason="POSIX file names are bytes")
def test_a_file_name_that_is_not_utf8_is_checked_and_run_but_not_included(tmp_path, capsysbinary):
    name = tmp_path / os.fsdecode(b"\xff.mdl")
    try:
        name.write_text((ROOT / "programs" / "planar.mdl").read_text())
    except (OSError, UnicodeEncodeError):
        pytest.skip("this file system does not take the name")

    def run(*args):
        code = main(list(args))
        out, err = capsysbinary.readouterr()
        return code, out, err.decode("utf-8", "surrogateescape")

    code, out, err = run("check", str(name))
    assert code == 0 and out.endswith(b"\xff.mdl: ok: continuous system, 2 states, 10 modes, 0 programs\n")
    code, out, err = run("learn", str(name), "-N", "2", "-q", "-o", str(tmp_path / "best.mdl"))
    assert code == 2 and "not UTF-8" in err and not (tmp_path / "best.mdl").exists()
    code, out, err = run("learn", str(name), "-N", "2", "-q", "--json")
    assert code == 0 and b'"status": "ok"' in out and "Traceback" not in err


@pytest.mark.parametrize("x0", [[1e300, 1e300], [-1e308, 1e308], [1e150, -1e150], [1e-300, 0.0]])
def test_a_run_from_a_huge_or_tiny_start_is_drawn_without_warnings(x0, tmp_path):
    import warnings

    problem = mdl.load(ROOT / "programs" / "planar.mdl")
    trace = problem.run("(k2, xi2[3]) (k1, xi1[3])", x0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's and numpy's warnings must not reach a user
        problem.plot(trace, tmp_path / "run.png")
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"
