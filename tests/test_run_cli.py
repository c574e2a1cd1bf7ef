"""Tests of ``mdl run`` (mdl/ui/cli.py): options, output channels and exit codes.

Each test calls ``mdl.ui.cli.main(argv)`` in-process and checks the exit code, stdout and
stderr apart.  Exit codes (docs/commands.md): 0 ok, 1 bad input (with ``file:line:col: error:`` and a
caret), 2 usage, 3 a run that ends in chi-infinity.  No run may print a traceback.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"
PLANAR = str(PROGRAMS / "planar.mdl")
A1 = np.array([[1.0, 0.1], [0.0, -1.0]])  # planar's law k1: x' = A1 x
TAU_K1 = 1.5 * math.log(4 / 3)  # (k1, xi1[3]) from [1, 1]: e^{-2t} = 0.75^3


def run_json(cli, *args: str) -> tuple[int, dict, str]:
    code, out, err = cli("run", *args, "--json")
    return code, json.loads(out), err


def planar_with_programs(tmp_path: Path, *programs: str) -> str:
    path = tmp_path / "planar_programs.mdl"
    path.write_text((PROGRAMS / "planar.mdl").read_text() + "\n" + "\n".join(programs) + "\n")
    return str(path)


# ---- exit 0 ---------------------------------------------------------------------------------
def test_modes_prints_the_summary_on_stdout_and_the_table_on_stderr(cli, capsys):
    code, out, err = cli("run", PLANAR, "--modes", "(k1, xi1[3]) (k2, xi2[3])")
    assert code == 0
    assert out.splitlines()[0] == "status: ok"
    assert out.splitlines()[1].startswith("final state: [")
    assert out.splitlines()[2].startswith("cost: ")
    assert "segments" in err and "(k1, xi1[3])" in err and "(k2, xi2[3])" in err and "interrupt" in err


def test_quiet_prints_no_table(cli, capsys):
    code, out, err = cli("run", PLANAR, "--modes", "(k1, xi1[3])", "-q")
    assert code == 0
    assert out.startswith("status: ok")
    assert "segments" not in err


def test_json_record_has_the_documented_fields_and_values(cli, capsys):
    code, rec, _err = run_json(cli, PLANAR, "--modes", "(k1, xi1[3]) (k2, xi2[3])")
    assert code == 0
    assert rec["status"] == "ok"
    assert isinstance(rec["cost"], float)
    final = rec["final_state"]
    assert isinstance(final, list) and len(final) == 2 and all(isinstance(v, float) for v in final)
    assert rec["cost"] == pytest.approx(math.hypot(*final), rel=1e-12)  # terminal: norm(x)
    segs = rec["segments"]
    assert [s["mode"] for s in segs] == ["(k1, xi1[3])", "(k2, xi2[3])"]
    for s in segs:
        assert {"mode", "start_time", "duration", "state", "cause"} <= set(s)
        assert s["cause"] == "interrupt"
        assert all(isinstance(v, float) for v in s["state"])
    first, second = segs
    assert first["start_time"] == 0.0
    assert first["duration"] == pytest.approx(TAU_K1, abs=1e-11)
    np.testing.assert_allclose(first["state"], scipy.linalg.expm(A1 * TAU_K1) @ [1, 1], rtol=1e-11)
    assert second["start_time"] == pytest.approx(first["duration"], abs=1e-15)
    assert second["state"] == final
    # (k2, xi2[3]) from there: x1' = -x1, so x1 = x1(tau) e^{-t} reaches 0.75^1.5.
    assert second["duration"] == pytest.approx(math.log(first["state"][0] / 0.75**1.5), abs=1e-10)
    assert final[0] == pytest.approx(0.75**1.5, abs=1e-11)


# x2 = 2t - t^2 touches the guard x2 >= 1 at t = 1, where L_f g = 2 (1 - x2) = 0; then a
# straight line crosses x1 >= 3 transversally (L_f g = 1).
GRAZE = """system continuous {
  state x = [0, 0]
  input u[2]
  flow x' = u
}
law k: u = [1, 2 * (1 - x[1])]
law j: u = [1, 0]
interrupt touch: x[2] >= 1
interrupt far: x[1] >= 3
modes (k, touch), (j, far)
program p = (k, touch) (j, far)
"""


def test_a_grazing_switch_is_flagged_per_segment_and_warned(cli, tmp_path, capsys):
    path = tmp_path / "graze.mdl"
    path.write_text(GRAZE)
    code, rec, err = run_json(cli, str(path))
    assert code == 0 and rec["status"] == "ok"  # flagged, not stopped
    touch, far = rec["segments"]
    assert touch["cause"] == "interrupt" and touch["grazing"] is True
    assert abs(touch["rate"]) < 1e-6 and touch["duration"] == pytest.approx(1, abs=1e-6)
    assert far["grazing"] is False and far["rate"] == pytest.approx(1, abs=1e-12)
    assert rec["warnings"] == [w for w in rec["warnings"] if "mode 1 (k, touch)" in w] and len(rec["warnings"]) == 1
    assert "grazing switch at the end of mode 1 (k, touch)" in rec["warnings"][0]
    code, _out, err = cli("run", str(path))
    assert "interrupt, grazing" in err and "warning: grazing switch" in err


# x bounces between 0 and 1 forever (each leg takes 1), or, from x0 = 2, every mode of the
# loop is a no-op: hi holds at entry.  Only the caps end these programs.
BOUNCE = """system continuous {
  state x = [0]
  input u[1]
  flow x' = u
}
law up: u = [1]
law down: u = [-1]
interrupt hi: x[1] > 1
interrupt lo: x[1] < 0
program bounce = repeat 1000000 { (up, hi) (down, lo) }
program stuck = repeat 1000000 { (up, hi) }
simulate { max_switches: 25, max_zero_length: 7 }
"""


def test_a_repeat_that_does_not_end_stops_at_max_switches(cli, tmp_path, capsys):
    path = tmp_path / "bounce.mdl"
    path.write_text(BOUNCE)
    code, rec, err = run_json(cli, str(path), "--program", "bounce")
    assert code == 3 and "Traceback" not in err
    assert rec["status"] == "incomplete" and rec["cause"] == "too_many_switches" and rec["cost"] is None
    assert "more than 25 modes (simulate.max_switches)" in rec["message"]
    segs = rec["segments"]
    assert len(segs) == 25 and all(s["cause"] == "interrupt" for s in segs)
    assert segs[-1]["start_time"] + segs[-1]["duration"] == pytest.approx(25, abs=1e-8)  # 25 legs of 1
    code, rec, _err = run_json(cli, str(path), "--program", "bounce", "--allow-incomplete")
    assert code == 0 and rec["cause"] == "too_many_switches"


def test_a_run_of_no_ops_stops_at_max_zero_length(cli, tmp_path, capsys):
    path = tmp_path / "bounce.mdl"
    path.write_text(BOUNCE)
    code, rec, _err = run_json(cli, str(path), "--program", "stuck", "--x0", "2")
    assert code == 3
    assert rec["status"] == "incomplete" and rec["cause"] == "zeno"
    assert "more than 7 zero-length modes in a row (simulate.max_zero_length)" in rec["message"]
    assert len(rec["segments"]) == 8 and all(s["cause"] == "noop" and s["duration"] == 0 for s in rec["segments"])


def test_x0_replaces_the_declared_start_state(cli, capsys):
    # From [2, 2], x2 = 2 e^{-t}: 4 e^{-2t} = 0.75^3 at t = ln(4 / 0.75^3) / 2.
    code, rec, _err = run_json(cli, PLANAR, "--modes", "(k1, xi1[3])", "--x0", "2,2")
    assert code == 0
    assert rec["x0"] == [2.0, 2.0]
    assert rec["segments"][0]["duration"] == pytest.approx(math.log(4 / 0.75**3) / 2, abs=1e-11)
    code, rec, _err = run_json(cli, PLANAR, "--modes", "(k1, xi1[3])", "--x0", "[2, 2]")
    assert code == 0 and rec["x0"] == [2.0, 2.0]


def test_program_option_picks_a_named_program(cli, tmp_path, capsys):
    file = planar_with_programs(tmp_path, "program best = (k2, xi2[3]) (k1, xi1[3])",
                                "program one = (k1, xi1[1])")
    code, rec, _err = run_json(cli, file, "--program", "best")
    assert code == 0
    assert rec["program"] == ["(k2, xi2[3])", "(k1, xi1[3])"]
    code, rec, _err = run_json(cli, file, "--program", "one")
    assert code == 0 and rec["program"] == ["(k1, xi1[1])"]


def test_the_only_program_of_a_file_runs_without_options(cli, tmp_path, capsys):
    file = planar_with_programs(tmp_path, "program best = repeat 2 { (k1, xi1[3]) (k2, xi2[3]) }")
    code, rec, _err = run_json(cli, file)
    assert code == 0
    assert len(rec["segments"]) == 4


def test_discrete_maze_run_through_the_command(cli, capsys):
    # E N N from the start: cells [1, 0] '.', [1, 1] '.', [1, 2] '#', terminal 1000.
    code, rec, _err = run_json(cli, str(PROGRAMS / "maze.mdl"), "--modes", "E N N")
    assert code == 0
    assert rec["final_state"] == [1.0, 2.0]
    assert rec["cost"] == 1102.0
    assert [s["duration"] for s in rec["segments"]] == [1.0, 1.0, 1.0]


@pytest.mark.parametrize("suffix, magic", [("png", b"\x89PNG\r\n\x1a\n"), ("svg", b"<svg")])
def test_plot_writes_a_picture(cli, tmp_path, capsys, suffix, magic):
    target = tmp_path / f"run.{suffix}"
    code, out, err = cli("run", PLANAR, "--modes", "(k1, xi1[3]) (k2, xi2[3])", "--plot", str(target))
    assert code == 0
    assert target.is_file() and target.stat().st_size > 0
    assert magic in target.read_bytes()[:2000]
    assert f"wrote {target}" in err
    assert out.startswith("status: ok")  # the picture is extra, not instead of the summary


def test_plot_of_a_grid_maze(cli, tmp_path, capsys):
    target = tmp_path / "maze.png"
    code, _out, _err = cli("run", str(PROGRAMS / "maze.mdl"), "--modes", "N N E E", "--plot", str(target))
    assert code == 0
    assert target.read_bytes().startswith(b"\x89PNG")


def test_plot_draws_sets_of_the_plane_only_where_they_do_not_depend_on_other_states():
    # The unicycle (p, th): near[1] (|p - goal| < 0.25) and the goal (< 0.3) are discs in the
    # p-plane; aimed depends on the heading th and cannot be drawn there.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import mdl
    from mdl.plot.sets import goal_patch, surfaces
    from mdl.sim.compile.compiled_system import CompiledSystem
    from mdl.sim.run_program import simulate

    model = mdl.check(path=PROGRAMS / "unicycle.mdl")
    system = CompiledSystem(model)
    modes = tuple(m for m in model.modes if m.key in ("(go, near[1])", "(left, aimed)"))
    trace = simulate(model, modes)
    fig, ax = plt.subplots()
    box = ((3.0, 5.0), (2.0, 4.0))
    goal_patch(ax, model, system, box)
    surfaces(ax, model, trace, system, box)
    labels = [line.get_label() for line in ax.get_lines()]
    assert labels == ["goal", "surface of near[1]"]
    # The drawn zero contour of near[1] is the circle of radius 0.25 around the goal (4, 3).
    drawn = [c for c in ax.collections if c.get_linestyle() and c.get_linewidth()[0] == 0.8][-1]
    ring = np.vstack([path.vertices for path in drawn.get_paths()])
    assert np.allclose(np.hypot(ring[:, 0] - 4, ring[:, 1] - 3), 0.25, atol=0.01)
    plt.close(fig)


def test_plot_to_an_unwritable_path_is_a_usage_error_before_the_run(cli, tmp_path, capsys):
    code, out, err = cli("run", PLANAR, "--modes", "(k1, xi1[3])", "--plot", str(tmp_path / "no" / "run.png"))
    assert code == 2 and out == ""  # refused before the run: no summary printed
    assert "cannot write: the folder" in err and "does not exist" in err and "Traceback" not in err


def test_plot_to_another_format_is_a_usage_error(cli, tmp_path, capsys):
    code, _out, err = cli("run", PLANAR, "--modes", "(k1, xi1[3])", "--plot", str(tmp_path / "run.gif"))
    assert code == 2
    assert ".png or .svg" in err


# ---- exit 1: bad input ----------------------------------------------------------------------
def test_unknown_law_in_modes_points_into_the_option_text(cli, capsys):
    modes = "(k1, xi1[3]) (k9, xi2[3])"
    code, out, err = cli("run", PLANAR, "--modes", modes)
    assert code == 1
    assert out == ""
    col = modes.index("k9") + 1
    head, line, caret = err.splitlines()[:3]
    assert head.startswith(f"--modes:1:{col}: error:") and "'k9'" in head
    assert line == "    " + modes
    assert caret == "    " + " " * (col - 1) + "^^"


def test_interrupt_used_as_a_law_is_bad_input(cli, capsys):
    modes = "(xi1[3], k1)"
    code, _out, err = cli("run", PLANAR, "--modes", modes)
    assert code == 1
    head, line, caret = err.splitlines()[:3]
    assert head.startswith("--modes:1:2: error:") and "interrupt" in head and "law" in head
    assert line == "    " + modes
    assert caret.strip().startswith("^") and caret.index("^") == 4 + 1


def test_syntax_error_in_modes_is_bad_input(cli, capsys):
    code, _out, err = cli("run", PLANAR, "--modes", "(k1, xi1[3]")
    assert code == 1
    assert err.startswith("--modes:1:") and "error:" in err and "^" in err


def test_missing_file_is_bad_input(cli, tmp_path, capsys):
    code, _out, err = cli("run", str(tmp_path / "missing.mdl"), "--modes", "(k1, xi1[3])")
    assert code == 1
    assert "error:" in err and "missing.mdl" in err


# ---- exit 2: usage --------------------------------------------------------------------------
def test_no_program_and_no_modes_is_a_usage_error(cli, capsys):
    code, out, err = cli("run", PLANAR)
    assert code == 2
    assert out == ""
    assert "has no program" in err and "--modes" in err


def test_several_programs_and_no_choice_is_a_usage_error(cli, tmp_path, capsys):
    file = planar_with_programs(tmp_path, "program a = (k1, xi1[1])", "program b = (k2, xi2[1])")
    code, _out, err = cli("run", file)
    assert code == 2
    assert "--program" in err
    code, _out, err = cli("run", file, "--program", "c")
    assert code == 2
    assert "no program 'c'" in err


@pytest.mark.parametrize("x0, says", [("1,a", "not a list of numbers"), ("1,2,3", "2 state components")])
def test_bad_x0_is_a_usage_error(cli, capsys, x0, says):
    code, out, err = cli("run", PLANAR, "--modes", "(k1, xi1[3])", "--x0", x0)
    assert code == 2
    assert out == ""
    assert "--x0" in err and says in err


# ---- exit 3: chi-infinity -------------------------------------------------------------------
def test_run_ending_in_chi_infinity_exits_3(cli, capsys):
    # (k1, xi2[5]): x1' = x1 + 0.1 x2 grows, x1^2 never drops below 0.75^5: divergence.
    code, out, err = cli("run", PLANAR, "--modes", "(k1, xi2[5])")
    assert code == 3
    assert out.startswith("status: incomplete")
    assert "cost: inf" in out
    assert "incomplete" in err and "chi-infinity" in err and "diverged" in err


def test_chi_infinity_json_has_null_cost_and_its_cause(cli, capsys):
    code, rec, err = run_json(cli, PLANAR, "--modes", "(k1, xi1[3]) (k1, xi2[5])")
    assert code == 3
    assert rec["status"] == "incomplete"
    assert rec["cause"] == "diverged"
    assert rec["cost"] is None  # JSON has no inf
    assert [s["cause"] for s in rec["segments"]] == ["interrupt", "diverged"]
    assert "incomplete:" in err


def test_allow_incomplete_exits_0(cli, capsys):
    code, out, _err = cli("run", PLANAR, "--modes", "(k1, xi2[5])", "--allow-incomplete")
    assert code == 0
    assert out.startswith("status: incomplete")


def test_time_limit_is_chi_infinity_too(cli, tmp_path, capsys):
    path = tmp_path / "slow.mdl"
    path.write_text("system continuous {\n  state x = [0, 0]\n  input u[2]\n  flow x' = u\n}\n"
                    "law k: u = [1, 0]\ninterrupt never: x[1] < -1\nmodes (k, never)\n"
                    "simulate { time_limit: 5 }\nprogram p = (k, never)\n")
    code, rec, _err = run_json(cli, str(path))
    assert code == 3
    assert rec["cause"] == "time_limit"
    assert rec["segments"][0]["duration"] == pytest.approx(5.0, abs=1e-12)


def test_the_no_op_warning_agrees_with_its_count(cli, capsys):
    _code, _out, err = cli("run", PLANAR, "--modes", "(k1, xi1[1]) (k1, xi1[1]) (k1, xi1[1])")
    assert "warning: 2 modes were no-ops: their interrupts already held at entry" in err
    _code, _out, err = cli("run", PLANAR, "--modes", "(k1, xi1[1]) (k1, xi1[1])")
    assert "warning: 1 mode was a no-op: its interrupt already held at entry" in err
