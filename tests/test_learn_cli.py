"""Tests of ``mdl learn`` (mdl/ui/cli.py, mdl/learn/emit.py): output, provenance, files, exit codes.

Each test calls ``mdl.ui.cli.main(argv)`` in-process from a temporary working directory and
checks the exit code, stdout and stderr apart.  The program text goes to stdout (or to
``-o``), tables and diagnostics to stderr; exit codes (docs/commands.md): 0 ok, 1 bad input, 2 usage,
3 runtime failure (state limit, learning incomplete).  No run may print a traceback.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import pytest

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
PLANAR = str(PROGRAMS / "planar.mdl")
MAZE = str(PROGRAMS / "maze.mdl")
MAZE45 = str(PROGRAMS / "maze45.mdl")


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    """Run every command from an empty folder, as a user writing best.mdl beside them."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def learn_json(cli, *args: str) -> tuple[int, dict, str]:
    code, out, err = cli("learn", *args, "--json", "-q")
    return code, json.loads(out), err


def program_line(text: str) -> list[str]:
    """The modes of ``program best = ...`` in the text, one per item (whitespace folded)."""
    body = " ".join(text.split("program best =", 1)[1].split())
    return re.findall(r"\([^)]*\)|[A-Za-z_][\w]*(?:\[[^\]]*\])?", body)


def header(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if line.startswith("//"))


def write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


# ---- the program text -------------------------------------------------------------------------
@pytest.mark.parametrize("problem, horizon", [(PLANAR, "5"), (MAZE, "40"), (MAZE45, "12")],
                         ids=["planar", "maze", "maze45"])
def test_learned_text_runs_as_it_is_and_reproduces_the_cost(cli, capsys, in_tmp, problem, horizon):
    code, text, err = cli("learn", problem, "--horizon", horizon, "-q")
    assert code == 0, err
    best = write(in_tmp / "best.mdl", text)
    code, run, err = cli("run", best, "--json")
    assert code == 0, err
    run = json.loads(run)
    code, learned, _ = learn_json(cli, problem, "--horizon", horizon)
    assert code == 0
    assert run["cost"] == pytest.approx(learned["cost"], rel=1e-12)
    assert run["cost"] == pytest.approx(learned["exact_cost"], rel=1e-9)
    assert run["program"] == learned["program"] == program_line(text)
    # The cost printed in the header is the one `mdl run` finds.
    m = re.search(r"simulated cost of this program: (\S+)", text)
    assert float(m.group(1)) == pytest.approx(run["cost"], rel=1e-9)


def test_an_empty_program_is_runnable(cli, capsys, in_tmp):
    """planar at N = 3: no string beats stopping at x0 (cost sqrt 2)."""
    code, text, _ = cli("learn", PLANAR, "--horizon", "3", "--method", "dp", "-q")
    assert code == 0 and program_line(text) == []
    code, out, err = cli("run", write(in_tmp / "best.mdl", text), "--json")
    assert code == 0, err
    assert json.loads(out)["cost"] == pytest.approx(math.sqrt(2), rel=1e-12)


def test_header_has_the_provenance(cli, capsys):
    code, text, _ = cli("learn", MAZE45, "--seed", "3", "-q")
    assert code == 0
    head = header(text)
    for pattern in (r"method q\b", r"seed 3\b", r"horizon 12\b", r"states \d+ \(state, depth\) nodes, 100 distinct",
                    r"pairs \d+", r"updates \d+", r"learned cost 6\b", r"exact optimum 6\b",
                    r"agree: exactly optimal"):
        assert re.search(pattern, head), pattern
    code, rec, _ = learn_json(cli, MAZE45, "--seed", "3")
    assert f"states {rec['states']} " in head and f"pairs {rec['pairs']};" in head
    assert f"updates {rec['updates']}" in head
    # DP has no updates, and says so.
    code, text, _ = cli("learn", MAZE45, "--method", "dp", "-q")
    assert re.search(r"method dp\b", text) and "updates 0" in text


def test_json_has_the_documented_fields(cli, capsys):
    code, rec, err = learn_json(cli, PLANAR, "--horizon", "4", "--method", "dp")
    assert code == 0, err
    assert {"program", "cost", "exact_cost", "optimal", "states", "pairs", "method"} <= set(rec)
    assert rec["method"] == "dp" and rec["optimal"] is True and rec["program"] == []
    assert isinstance(rec["states"], int) and isinstance(rec["pairs"], int)
    assert rec["cost"] == pytest.approx(math.sqrt(2)) and rec["exact_cost"] == pytest.approx(math.sqrt(2))
    code, rec, _ = learn_json(cli, PLANAR)
    assert rec["method"] == "q" and rec["optimal"] is True
    assert rec["program"] == ["(k2, xi2[3])", "(k1, xi1[3])", "(k2, xi2[1])", "(k1, xi1[4])", "(k2, xi2[5])"]
    assert rec["distinct_states"] == 7808  # explained in tests/test_learn.py::test_planar_state_count


def test_stdout_is_only_the_program_and_the_summary_goes_to_stderr(cli, capsys):
    code, out, err = cli("learn", MAZE45)
    assert code == 0
    assert out.startswith("// learned by mdl from maze45.mdl")
    assert "optimal" in err and "6 modes" in err


# ---- -o, --stats, --plot ----------------------------------------------------------------------
def test_output_file_is_the_text_and_nothing_goes_to_stdout(cli, capsys, in_tmp):
    code, printed, _ = cli("learn", MAZE45, "-q")
    code, out, err = cli("learn", MAZE45, "-q", "-o", "best.mdl")
    assert code == 0 and out == ""
    assert "wrote best.mdl" in err
    # The same text, but for the include: relative to the file's folder, not absolute.
    target = Path(MAZE45).resolve()
    relative = Path(os.path.relpath(target, in_tmp)).as_posix()
    assert f'include "{target.as_posix()}"' in printed
    assert (in_tmp / "best.mdl").read_text() == printed.replace(target.as_posix(), relative)
    assert sorted(p.name for p in in_tmp.iterdir()) == ["best.mdl"]  # no temporary left


def test_output_into_another_folder_includes_the_problem_from_there(cli, capsys, in_tmp):
    (in_tmp / "out").mkdir()
    code, _, _ = cli("learn", MAZE45, "-q", "-o", "out/best.mdl")
    assert code == 0
    code, run, err = cli("run", str(in_tmp / "out" / "best.mdl"), "--json")
    assert code == 0, err
    assert json.loads(run)["cost"] == 6


def test_output_into_a_missing_folder_fails_and_writes_nothing(cli, capsys, in_tmp):
    code, out, err = cli("learn", MAZE45, "-q", "-o", "missing/best.mdl")
    assert code == 2  # refused before learning, not after it
    assert "missing/best.mdl" in err and "does not exist" in err
    assert out == ""
    assert list(in_tmp.iterdir()) == []


def test_output_onto_a_folder_fails_and_leaves_it_alone(cli, capsys, in_tmp):
    (in_tmp / "best.mdl").mkdir()
    code, _, err = cli("learn", MAZE45, "-q", "-o", "best.mdl")
    assert code != 0 and "best.mdl" in err
    assert (in_tmp / "best.mdl").is_dir() and list((in_tmp / "best.mdl").iterdir()) == []
    assert sorted(p.name for p in in_tmp.iterdir()) == ["best.mdl"]


def test_stats_prints_a_table_on_stderr(cli, capsys):
    code, out, err = cli("learn", MAZE45, "-q", "--stats", "--method", "dp")
    assert code == 0 and out.startswith("// learned by mdl")
    for row in ("depth", "distinct states", "(state, depth) nodes", "transitions integrated", "no-ops",
                "into chi-infinity", "pruned nodes"):
        assert row in err, row
    assert "transitions integrated" not in out and "exploration" not in out


def test_plot_writes_a_png(cli, capsys, in_tmp):
    code, _, err = cli("learn", MAZE45, "-q", "--plot", "best.png")
    assert code == 0 and "wrote best.png" in err
    assert (in_tmp / "best.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---- determinism ------------------------------------------------------------------------------
@pytest.mark.slow
def test_same_seed_gives_identical_output(cli, capsys, in_tmp):
    runs = []
    for i in range(2):
        code, out, _ = cli("learn", PLANAR, "--seed", "5", "-q")
        code2, _, _ = cli("learn", PLANAR, "--seed", "5", "-q", "-o", f"best{i}.mdl")
        assert code == code2 == 0
        runs.append((out, (in_tmp / f"best{i}.mdl").read_bytes()))
    assert runs[0][0] == runs[1][0]
    assert runs[0][1] == runs[1][1]
    assert runs[0][1].split(b"include")[0] == runs[0][0].encode().split(b"include")[0]  # the header
    first, second = (cli("learn", MAZE45, "--seed", "5", "--json", "-q")[1] for _ in range(2))
    assert first == second


def test_different_seeds_give_the_same_optimum(cli, capsys):
    seen = [learn_json(cli, MAZE45, "--seed", str(seed))[1] for seed in (0, 1, 7)]
    assert {r["cost"] for r in seen} == {6.0} and all(r["optimal"] for r in seen)
    assert [r["seed"] for r in seen] == [0, 1, 7]


# ---- bad input and limits ---------------------------------------------------------------------
@pytest.mark.parametrize("value", ["0", "-2"])
def test_horizon_below_one(cli, capsys, value):
    code, out, err = cli("learn", MAZE45, "--horizon", value, "-q")
    assert code == 2  # a usage error: click checks the range of the option
    assert "--horizon" in err and "x>=1" in err and out == ""


def test_horizon_zero_in_the_file(cli, capsys, in_tmp):
    f = write(in_tmp / "h0.mdl", f'include "{MAZE45}"\nlearn {{ horizon: 0 }}\n')
    code, out, err = cli("learn", f, "-q")
    assert code == 1 and out == ""
    assert "h0.mdl:2:18: error: 'horizon' must be at least 1, got 0" in err
    assert "^" in err  # the caret line


def test_no_modes(cli, capsys, in_tmp):
    f = write(in_tmp / "p.mdl", "problem p\nsystem continuous {\n  state x = [1, 1]\n  input u[2]\n"
                                "  flow x' = u\n}\ncost { terminal: norm(x) }\n")
    code, out, err = cli("learn", f, "-q")
    assert code == 1 and out == ""
    assert "declares no modes" in err


WALLED_IN = '''problem walled
grid maze = [
  "..#G",
  "..##",
  "....",
  "S...",
]
system discrete {
  state p = maze.start
  input u[2]
  next p = clamp(p + u, 0, 3)
}
law north: u = [0, 1]
law east: u = [1, 0]
interrupt step: steps >= 1
modes (north, step), (east, step)
cost {
  running: if maze[p] then 100 else 1
  goal: p == maze.goal
  terminal: if p == maze.goal then 0 else 1000
}
learn { horizon: 4 }
'''


def test_goal_out_of_reach(cli, capsys, in_tmp):
    """Six steps to the goal, four allowed: the best program stops short, status incomplete."""
    f = write(in_tmp / "walled.mdl", WALLED_IN)
    code, out, err = cli("learn", f, "-q")
    assert code == 3
    assert "no program of at most 4 modes ends on the goal set" in err
    assert out.startswith("// learned by mdl") and "// INCOMPLETE: no program of at most 4 modes" in out
    code, out, err = cli("learn", f, "-q", "--allow-incomplete")
    assert code == 0 and "program best =" in out
    code, out, err = cli("learn", f, "-q", "--horizon", "6")
    assert code == 0, err


def test_goal_no_mode_can_end_on(cli, capsys, in_tmp):
    """A goal outside the clamped grid: no horizon helps, the status says so."""
    f = write(in_tmp / "nowhere.mdl", WALLED_IN.replace("goal: p == maze.goal", "goal: p == [7, 7]"))
    code, out, err = cli("learn", f, "-q", "--horizon", "8", "--method", "dp")
    assert code == 3 and "no program of at most 8 modes ends on the goal set" in err
    assert "program best =" in out


def test_state_limit(cli, capsys):
    code, out, err = cli("learn", PLANAR, "--max-states", "100", "-q")
    assert code == 3
    assert "more than 100 distinct states (raise --max-states" in err
    # The best program over the part explored is still printed, marked incomplete.
    assert "// INCOMPLETE: stopped: more than 100 distinct states" in out and "program best =" in out
    m = re.search(r"depth (\d) of 5 with (\d+) distinct states", out)
    assert m and int(m.group(2)) > 100


def test_update_budget(cli, capsys, in_tmp):
    f = write(in_tmp / "budget.mdl", f'include "{MAZE}"\nlearn {{ updates: 100 }}\n')
    code, out, err = cli("learn", f, "-q")
    assert code == 3
    assert "update budget of 100 ran out" in err
    assert "; updates 100\n" in out  # no more updates than the budget
    assert "DIFFER: not optimal" in out and "// INCOMPLETE:" in out
    assert "program best =" in out  # the best program so far is still printed
    code, out2, _ = cli("learn", f, "-q", "--allow-incomplete")
    assert code == 0 and out2 == out
    code, rec, _ = learn_json(cli, f)
    assert code == 3 and rec["status"] == "incomplete" and rec["optimal"] is False and rec["updates"] == 100


# ---- where the program is saved, and its name (a learned program runs wherever it lands) ----
def _problem_copy(folder: Path, extra: str = "") -> Path:
    folder.mkdir()
    problem = folder / "planar.mdl"
    problem.write_text(Path(PLANAR).read_text() + extra)
    return problem


@pytest.mark.slow  # a fresh process
def test_a_program_redirected_to_a_file_elsewhere_runs_from_anywhere(cli, capsys, in_tmp):
    import subprocess
    import sys

    _problem_copy(in_tmp / "programs")
    (in_tmp / "elsewhere").mkdir()
    with open(in_tmp / "elsewhere" / "best.mdl", "w") as out:  # the shell's `> elsewhere/best.mdl`
        done = subprocess.run([sys.executable, "-m", "mdl", "learn", "programs/planar.mdl", "-N", "2", "-q"],
                              stdout=out, stderr=subprocess.PIPE, text=True, cwd=in_tmp)
    assert done.returncode == 0, done.stderr
    text = (in_tmp / "elsewhere" / "best.mdl").read_text()
    assert 'include "../programs/planar.mdl"' in text  # from the file's own folder
    code, out, _ = cli("run", "elsewhere/best.mdl", "-q")
    assert code == 0 and "status: ok" in out
    os.chdir("/")
    assert cli("run", str(in_tmp / "elsewhere" / "best.mdl"), "-q")[0] == 0


def test_a_program_whose_destination_is_unknown_includes_an_absolute_path(cli, capsys, in_tmp):
    problem = _problem_copy(in_tmp / "programs")
    code, out, _ = cli("learn", "programs/planar.mdl", "-N", "2", "-q")  # stdout: a buffer
    assert code == 0
    assert f'include "{problem.resolve().as_posix()}"' in out
    (in_tmp / "deep" / "er").mkdir(parents=True)
    saved = in_tmp / "deep" / "er" / "best.mdl"
    saved.write_text(out)  # as `| tee deep/er/best.mdl` would
    assert cli("run", str(saved), "-q")[0] == 0


def test_a_problem_that_declares_best_gets_the_next_free_name(cli, capsys, in_tmp):
    _problem_copy(in_tmp / "programs", "\nprogram best = (k1, xi1[1])\nconst best_2 = 1\n")
    code, out, _ = cli("learn", "programs/planar.mdl", "-q", "-o", "mine.mdl")
    assert code == 0
    text = (in_tmp / "mine.mdl").read_text()
    assert "program best_3 = " in text and "program best " not in text
    # Two programs now (the problem's and the learned one): `run` takes the file's own.
    code, out, _ = cli("run", "mine.mdl", "--json")
    assert code == 0 and json.loads(out)["program"] == program_line(text.replace("best_3", "best"))


@pytest.mark.parametrize("name, message", [
    ("best", "already declares 'best'"), ("k1", "already declares 'k1'"), ("2x", "cannot name a program"),
    ("law", "cannot name a program"), ("a-b", "cannot name a program"),
])
def test_a_name_that_cannot_be_the_programs_is_a_usage_error_before_any_work(cli, capsys, in_tmp, name, message):
    _problem_copy(in_tmp / "programs", "\nprogram best = (k1, xi1[1])\n")
    code, out, err = cli("learn", "programs/planar.mdl", "--name", name, "-o", "mine.mdl")
    assert code == 2 and message in err and "--name" in err
    assert out == "" and not (in_tmp / "mine.mdl").exists()


def test_the_name_option_names_the_program(cli, capsys, in_tmp):
    code, out, _ = cli("learn", PLANAR, "-q", "--name", "short_run")
    assert code == 0 and "\nprogram short_run = " in out


STOCK = """
system discrete {
  state s = 20
  input order
  next s = max(s + order - 4, 0)
}
law none: order = 0
law buy: order = 8
interrupt week: steps >= 7
interrupt never: s < -1
modes (none, week), (buy, week)%s
cost { running: 0.1 * s  terminal: 0.5 * s }
simulate { time_limit: 3000 }
learn { horizon: 2 }
"""


def test_a_time_limit_that_takes_most_of_the_work_is_said(cli, capsys, tmp_path):
    """Modes whose interrupt never fires each run to the time limit: most of what learning
    integrates is waste, and the summary says so, whether or not stderr is a terminal."""
    path = tmp_path / "stock.mdl"
    path.write_text(STOCK % ", (buy, never)")
    code, out, err = cli("learn", str(path), "--method", "dp")
    assert code == 0
    assert "warning: " in err and "ran to the time limit" in err and "simulate.time_limit = 3000 steps" in err
    code, out, _ = cli("learn", str(path), "--method", "dp", "--json")
    r = json.loads(out)
    assert r["chi_causes"] == {"time_limit": 3} and r["time_limited"] == 3 * 3000
    assert r["time_limited"] / r["time_integrated"] > 0.5 and len(r["warnings"]) == 1
    path.write_text(STOCK % "")
    code, out, err = cli("learn", str(path), "--method", "dp", "--json")
    assert json.loads(out)["warnings"] == [] and "warning:" not in err


@pytest.mark.parametrize("cost", ["", "cost { }", "cost { goal: x > 1 }"])
def test_learning_a_problem_without_costs_says_so(cli, capsys, tmp_path, cost):
    """Every program costs 0: `mdl learn` prints the empty program, and says why (as
    `mdl check` does), in the summary and in --json."""
    path = tmp_path / "free.mdl"
    path.write_text("system continuous { state x = 0  input u  flow x' = u }\nlaw k1: u = 1\n"
                    f"interrupt lo: x > 1\nmodes (k1, lo)\n{cost}\n")
    code, out, err = cli("learn", str(path), "-N", "2")
    assert code == 0 and "program best =\n" in out
    assert "warning: " in err and "every program costs 0" in err
    code, out, _ = cli("learn", str(path), "-N", "2", "--json")
    assert any("every program costs 0" in w for w in json.loads(out)["warnings"])
    code, _, err = cli("check", str(path))
    assert "every program costs 0" in err


def test_a_short_option_in_the_wrong_case_is_suggested(cli, capsys):
    code, out, err = cli("learn", PLANAR, "-n", "3")
    assert code == 2 and "No such option '-n'. Did you mean '-N (--horizon)'?" in err
