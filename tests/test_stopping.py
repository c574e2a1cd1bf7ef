"""Stopping early (mdl/stopping.py, the learner, the CLI): --time-limit, --max-states, Ctrl-C.

A stopped ``learn`` keeps the best program found so far, marked incomplete: the exact
optimum over the part explored when exploration was cut short, the greedy program under
the Q values so far when learning was.  Ctrl-C is tested with a real SIGINT sent to this
process from inside the progress display, so the signal handler, the checks between
batches and the exit path are the ones a user meets; no test measures time (the latency
is measured by bench/bench_interrupt.py).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
from pathlib import Path

import pytest

import mdl
from mdl.base.stopping import Budget, Stopped, catch_sigint
from mdl.learn.dp import solve
from mdl.learn.explorer import Explorer, explore
from mdl.learn.learner import learn
from mdl.sim.run_program import simulate
from mdl.ui import report
from mdl.ui.cli import main

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
PLANAR = str(PROGRAMS / "planar.mdl")


def shipped(name: str):
    return mdl.check(path=str(PROGRAMS / f"{name}.mdl"))


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Traceback" not in out
    return code, out, err


# ---- the budget --------------------------------------------------------------------------------
def test_budget_reasons():
    b = Budget()
    assert b.reason() is None
    b.check()  # no limit: never stops
    b.interrupted = True
    with pytest.raises(Stopped) as err:
        b.check()
    assert err.value.reason == "interrupted"
    with pytest.raises(Stopped) as err:
        Budget(1e-9).check()
    assert err.value.reason == "time_limit" and err.value.message.endswith("ran out (time_limit)")  # the API's
    with pytest.raises(Stopped) as err:
        Budget(1e-9, label="--time-limit").check()
    assert err.value.message == "the time limit of 1e-09 s ran out (--time-limit)"  # what set it, said
    for bad in (0, -1, math.nan, math.inf):
        with pytest.raises(mdl.UsageError):
            Budget(bad)


def test_catch_sigint_sets_the_flag_then_a_second_raises():
    b = Budget()
    previous = signal.getsignal(signal.SIGINT)
    with catch_sigint(b):
        os.kill(os.getpid(), signal.SIGINT)
        assert b.interrupted
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is previous


# ---- learn() stopped ---------------------------------------------------------------------------
def test_time_limit_before_any_work_gives_the_empty_program():
    r = learn(shipped("planar"), 5, "dp", budget=Budget(1e-9))
    assert r.status == "incomplete" and r.stopped == "time_limit"
    assert r.program == () and r.states == 1
    assert math.isclose(r.cost, math.sqrt(2), rel_tol=1e-12)  # stopping at x0 = [1, 1]
    assert "exploration reached depth 0 of 5" in r.message


class StopAfter:
    """A progress callback that stops the learner at its n-th report of ``phase``."""

    def __init__(self, budget: Budget, phase: str, n: int = 1):
        self.budget, self.phase, self.n, self.seen = budget, phase, n, 0

    def __call__(self, phase, done, total):
        if phase == self.phase:
            self.seen += 1
            if self.seen >= self.n:
                self.budget.interrupted = True


def test_stopped_exploration_gives_the_optimum_over_the_part_explored():
    model = shipped("planar")
    b = Budget()
    r = learn(model, 7, "dp", progress=StopAfter(b, "explore", 2), budget=b)
    assert r.stopped == "interrupted" and r.status == "incomplete" and not r.optimal
    m = re.search(r"reached depth (\d) of 7", r.message)
    assert m and 1 <= int(m.group(1)) <= 7
    # Independent check: explore the same problem to the depth reached and solve it
    # exactly; the partial answer can be no better, and where the last layer was
    # finished it must be equal.
    depth = int(m.group(1))
    ex = Explorer(model)
    full = solve(ex, explore(ex, depth))
    assert full.value <= r.exact_cost + 1e-12
    assert math.isclose(r.learned_cost, r.exact_cost, rel_tol=1e-12)
    assert math.isclose(simulate(model, r.program).cost, r.cost, rel_tol=1e-12)
    assert len(r.program) <= depth


def test_stopped_q_learning_gives_the_greedy_program_unverified():
    b = Budget()
    r = learn(shipped("planar"), 5, "q", progress=StopAfter(b, "learn", 1), budget=b)
    assert r.stopped == "interrupted" and not r.converged and r.updates > 0
    assert math.isnan(r.exact_cost)  # no DP was run after the stop
    assert "greedy one under the Q values so far" in r.message
    assert len(r.program) <= 5 and math.isfinite(r.cost)


# ---- the command -------------------------------------------------------------------------------
def kill_on_update(monkeypatch, phase: str, times: int = 1):
    """Send SIGINT to this process from the progress display, ``times`` times at once."""
    original = report.Progress.update

    def update(self, ph, done, extra):
        original(self, ph, done, extra)
        if ph == phase and not getattr(self, "_killed", False):
            self._killed = True
            for _ in range(times):
                os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(report.Progress, "update", update)


@pytest.mark.parametrize("phase", ["explore", "learn"])
def test_ctrl_c_prints_the_best_program_writes_nothing_and_exits_130(capsys, monkeypatch, in_tmp, phase):
    kill_on_update(monkeypatch, phase)
    code, out, err = run_cli(capsys, "learn", PLANAR, "-N", "6", "-o", "best.mdl")
    assert code == 130
    assert "// INCOMPLETE: stopped: interrupted (Ctrl-C)" in out and "program best =" in out
    assert "interrupted: the program printed is the best found so far; best.mdl was not written" in err
    assert sorted(p.name for p in in_tmp.iterdir()) == []  # no output file, no temporary left
    # What was printed is a runnable program.
    (in_tmp / "printed.mdl").write_text(out.replace(f'include "{os.path.relpath(PLANAR)}"', f'include "{PLANAR}"'))
    code, _, _ = run_cli(capsys, "run", str(in_tmp / "printed.mdl"), "-q")
    assert code == 0


def test_a_second_ctrl_c_stops_at_once(capsys, monkeypatch):
    kill_on_update(monkeypatch, "explore", times=2)
    code, out, err = run_cli(capsys, "learn", PLANAR, "-N", "6")
    assert code == 130 and out == "" and "interrupted: no program was written" in err


def test_time_limit_on_the_command_line(capsys):
    code, out, _ = run_cli(capsys, "learn", PLANAR, "--time-limit", "1e-9", "-q")
    assert code == 3
    assert "// INCOMPLETE: stopped: the time limit of 1e-09 s ran out (--time-limit)" in out
    assert "program best =" in out
    code, out, _ = run_cli(capsys, "learn", PLANAR, "--time-limit", "1e-9", "-q", "--json", "--allow-incomplete")
    assert code == 0 and '"stopped": "time_limit"' in out


@pytest.mark.parametrize("bad", ["0", "-1", "abc"])
def test_time_limit_must_be_positive(capsys, bad):
    code, _, err = run_cli(capsys, "learn", PLANAR, "--time-limit", bad)
    assert code == 2 and "--time-limit" in err


BOUNCE = """problem bounce
system continuous {
  state x = [0]
  input u[1]
  flow x' = u
}
law up: u = [1]
law down: u = [-1]
interrupt hi: x[1] > 1
interrupt lo: x[1] < 0
program p = repeat 1000000 { repeat 1000000 { (up, hi) (down, lo) } }
simulate { max_switches: 1000000000, max_zero_length: 1000000000 }
"""


def test_run_time_limit_stops_a_program_that_would_run_for_days(capsys, in_tmp):
    (in_tmp / "bounce.mdl").write_text(BOUNCE)
    code, out, err = run_cli(capsys, "run", "bounce.mdl", "--time-limit", "0.3", "-q", "--json")
    assert code == 3
    record = json.loads(out)
    assert record["status"] == "incomplete" and record["cause"] == "deadline"
    assert "the time limit of 0.3 s ran out (--time-limit)" in record["message"]
    segments = record["segments"]
    assert len(segments) >= 2 and all(s["cause"] == "interrupt" for s in segments[:-1])
    # The clock is read between modes and between steps: the run stops in a mode or before one.
    if segments[-1]["cause"] == "deadline":
        assert "was stopped at t =" in err
    else:
        assert segments[-1]["cause"] == "interrupt" and "incomplete: stopped before mode" in err


def _slow_mode(n: int = 50) -> str:
    """A mode that never meets its interrupt, in 10^-4 steps for 10^6 s, each step costly:
    a nonlinear field of a 50-state system with a dense 50 x 50 matrix (200000 steps of it
    take about 5 s even compiled)."""
    rows = ", ".join("[" + ", ".join(f"{((i * 7 + j * 3) % 11 - 5) / 50}" for j in range(n)) + "]" for i in range(n))
    return (f"problem slow\nconst A = [{rows}]\nsystem continuous {{\n  state x = [{', '.join(['0'] * n)}]\n"
            f"  input u[{n}]\n  flow x' = u\n}}\nlaw k: u = sin(A * x) + 0.5\ninterrupt never: x[1] > 1e30\n"
            "modes (k, never)\nprogram p = (k, never)\nsimulate { time_limit: 1000000, max_step: 0.0001 }\n")


SLOW_MODE = _slow_mode()


@pytest.mark.slow
def test_run_time_limit_stops_inside_one_long_mode():
    # The compiled core itself must see the clock inside the mode (stopping between
    # modes would wait for the whole of it).  Where in the mode it stops depends on the
    # machine; that it stops there, with cause deadline, does not.  The problem is compiled
    # first (its 50-state field's machine code takes seconds) and a tenth of the mode's
    # 200000 steps timed; the run's limit is four tenths of the mode, so the mode starts at
    # once and is stopped well inside it.  (A limit on the whole command, compile included,
    # set from a compile timed here, let the whole mode run when this compile was slower
    # than the command's own: CI, twice.  The command line's message for the same stop is
    # the test above.)
    import dataclasses
    import time

    from mdl.sim.run_mode import CAUSES, run_mode

    problem = mdl.load(SLOW_MODE, file="slow.mdl")
    problem.system.compile_native()
    mode, x0 = problem.system.modes[0], problem.model.system.x0[None, :]
    run_mode(mode, x0, dataclasses.replace(problem.model.simulate, time_limit=1e-3))  # the core loaded
    tenth = dataclasses.replace(problem.model.simulate, time_limit=2.0)  # 20000 steps of 1e-4
    t0 = time.perf_counter()
    assert CAUSES[run_mode(mode, x0, tenth).cause[0]] == "time_limit"
    trace = problem.run("p", time_limit=0.3 + 4 * (time.perf_counter() - t0))
    assert trace.status == "incomplete" and trace.cause == "deadline"
    assert trace.segments[0].cause == "deadline"
    assert trace.segments[0].duration < 20  # not the whole mode: step_limit ends it at t = 20
    assert "was stopped at t =" in trace.message


@pytest.mark.slow
def test_a_time_limit_stops_the_core_within_a_mode():
    # With the model compiled first, the clock starts with the run: the core stops inside
    # the mode, at a real state, soon after the limit.
    # (No bound on the wall-clock time here: the machine's speed is not the test's; a
    # duration short of t = 20, where step_limit would end the mode, says it stopped inside.)
    problem = mdl.load(SLOW_MODE, file="slow.mdl")
    problem.system.compile_native()
    trace = problem.run(time_limit=0.5)
    seg = trace.segments[0]
    assert trace.cause == "deadline" and seg.cause == "deadline"
    assert 0 < seg.duration < 20 and all(math.isfinite(v) for v in seg.state)
