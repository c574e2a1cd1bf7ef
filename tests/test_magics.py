"""``%%mdl`` cells through IPython's own shell (InteractiveShell.run_cell, as a kernel runs a cell).

A cell's value is its result (the numbers of ``mdl learn``/``run``); its errors are the
positioned diagnostics of ``mdl check`` with their carets on stderr, never a traceback;
bad options are IPython's one-line usage errors.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import mdl
from mdl.learn.learner import LearnResult

ROOT = Path(__file__).resolve().parent.parent
PLANAR = (ROOT / "programs" / "planar.mdl").read_text()


@pytest.fixture(scope="module")
def shell():
    from IPython.core.interactiveshell import InteractiveShell

    sh = InteractiveShell.instance()
    sh.run_line_magic("load_ext", "mdl")
    return sh


def cell(shell, line: str, body: str):
    """Run ``%%mdl line`` over ``body`` as a notebook cell: IPython's ExecutionResult."""
    return shell.run_cell(f"%%mdl {line}\n{body}", store_history=True)


def test_load_ext_gives_the_cell_magic(shell):
    assert "mdl" in shell.magics_manager.magics["cell"]


def test_learn_binds_the_problem_and_the_cell_is_the_result(shell):
    out = cell(shell, "learn --method dp --as p", PLANAR)
    assert out.success and isinstance(out.result, LearnResult)
    assert out.result.cost == 0.49498959636580664 and out.result.optimal
    p = shell.user_ns["p"]
    assert isinstance(p, mdl.Problem) and p.model.name == "planar"
    assert shell.user_ns["_"] is out.result  # kept as a cell's value is
    data, _ = shell.display_formatter.format(out.result)
    assert "<img" in data["text/html"]  # shown with its picture


def test_run_a_mode_string(shell):
    out = cell(shell, 'run --modes "(k2, xi2[3]) (k1, xi1[3])" --x0 1,1', PLANAR)
    want = mdl.load(PLANAR).run("(k2, xi2[3]) (k1, xi1[3])")
    assert out.success and out.result.to_json() == want.to_json()
    assert round(out.result.cost, 9) == 2.694303005  # mdl run's "cost: 2.694303005"


def test_a_cell_includes_from_the_working_folder(shell, monkeypatch):
    monkeypatch.chdir(ROOT / "docs")  # the example cell of docs/notebooks.md, as the tutorial runs
    out = cell(shell, "learn --method dp --as p", 'include "../programs/planar.mdl"')
    assert out.result.cost == 0.49498959636580664 and shell.user_ns["p"].model.name == "planar"


def test_check_is_the_default_and_shows_the_problem(shell):
    out = cell(shell, "", PLANAR)
    assert isinstance(out.result, mdl.Problem)
    assert ">10: (k1, xi1[1..5]), (k2, xi2[1..5])<" in out.result._repr_html_()


def test_robust_and_refine(shell):
    out = cell(shell, 'robust --modes "(k2, xi2[3]) (k1, xi1[3])" --samples 10 --seed 0', PLANAR)
    assert out.success and out.result.program == ("(k2, xi2[3])", "(k1, xi1[3])")
    out = cell(shell, 'refine --modes "(k2, xi2[3]) (k1, xi1[3])"', PLANAR)
    assert out.success and out.result.cost < out.result.cost_before


def test_errors_are_diagnostics_with_carets_never_a_traceback(shell, capfd):
    bad = PLANAR.replace("x[2]^2 < M", "x[2]**2 < M").replace("law k2: u", "law k2: v")
    out = cell(shell, "learn", bad)
    err = capfd.readouterr().err
    assert out.success and out.result is None and out.error_in_exec is None
    assert "<cell>:18:31: error: '**' is not an operator: power is written `^`, as in x^2\n" \
           "    interrupt xi1[j in 1..5]: x[2]**2 < M * delta^j\n" \
           "                                  ^^\n" in err
    assert "<cell>:15:9: error: 'v' is not an input of the system\n" in err  # every error, as mdl check
    assert "Traceback" not in err


def test_a_bad_mode_string_points_into_itself(shell, capfd):
    out = cell(shell, 'run --modes "(k2, xi9[3])"', PLANAR)
    err = capfd.readouterr().err
    assert out.result is None and "Traceback" not in err
    assert ("<modes>:1:6: error: undefined interrupt 'xi9'; did you mean 'xi2'?\n"
            "    (k2, xi9[3])\n         ^^^^^^") in err


def test_no_program_to_run_is_said(shell, capfd):
    out = cell(shell, "run", PLANAR)
    err = capfd.readouterr().err
    assert out.result is None and "error: <cell> has no program" in err and "Traceback" not in err


def test_warnings_are_shown_and_the_cell_goes_on(shell, capfd):
    out = cell(shell, 'run --modes "(k1, xi1[1])"', PLANAR + "\nlaw unused: u = [0, 0]\n")
    err = capfd.readouterr().err
    assert out.success and out.result.status == "ok"
    assert "<cell>:32:5: warning: law 'unused' is in no mode and no program\n" in err


@pytest.mark.parametrize("line", ["learn --method sgd", "learn -N many", "sideways", "check --as 1x",
                                  'run --modes "(k1'])
def test_bad_options_are_usage_errors_without_a_traceback(shell, capfd, line):
    out = cell(shell, line, PLANAR)
    captured = capfd.readouterr()
    assert out.result is None and "UsageError" in captured.err + captured.out
    assert "Traceback" not in captured.err + captured.out
