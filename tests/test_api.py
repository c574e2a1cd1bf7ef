"""The public Python API (mdl/api.py): the API is what the command line prints.

The example of the "Python API" page (docs/api.md) runs in tests/test_docs.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import mdl
from mdl.ui.cli import main

ROOT = Path(__file__).resolve().parent.parent
PLANAR = ROOT / "programs" / "planar.mdl"


def test_a_problem_compiles_once_and_reuses_it():
    p = mdl.load(PLANAR)
    system = p.system
    p.run("(k2, xi2[3])")
    p.learn(horizon=2, method="dp")
    assert p.system is system
    assert len(p.model.modes) == 10 and "planar" in repr(p)


def test_load_takes_a_path_or_text():
    by_path = mdl.load(str(PLANAR))
    by_text = mdl.load(PLANAR.read_text(), file=str(PLANAR))
    assert by_path.model.name == by_text.model.name == "planar"
    with pytest.raises(mdl.MdlError) as err:
        mdl.load("system continuous {\n state x = [0]\n", file="broken.mdl")
    assert err.value.render().startswith("broken.mdl:")


def test_program_choice_errors_are_usage_errors():
    p = mdl.load(PLANAR)
    with pytest.raises(mdl.UsageError, match="has no program"):
        p.run()
    with pytest.raises(mdl.UsageError, match="no program 'best'"):
        p.run("best")
    assert mdl.UsageError.exit_code == mdl.ExitCode.USAGE


def test_a_bad_mode_string_points_into_the_string():
    p = mdl.load(PLANAR)
    with pytest.raises(mdl.MdlError) as err:
        p.run("(k1, xi1[3]) (k9, xi2[1])")
    span = err.value.span
    assert span.file == "<modes>" and span.column == 15
    assert "^" in err.value.render()


def test_records_are_the_command_lines_json(capsys):
    p = mdl.load(PLANAR)
    trace = p.run("(k2, xi2[3]) (k1, xi1[3])")
    code = main(["run", str(PLANAR), "--modes", "(k2, xi2[3]) (k1, xi1[3])", "--json", "-q"])
    assert code == 0
    assert json.loads(capsys.readouterr().out) == json.loads(trace.to_json()) == trace.to_dict()
    result = p.learn(horizon=3, method="dp")
    code = main(["learn", str(PLANAR), "-N", "3", "--method", "dp", "--json", "-q"])
    assert json.loads(capsys.readouterr().out) == result.to_dict()
    assert result.to_dict()["program"] == [m.key for m in result.program]


def test_plots_draw_into_given_axes_and_return_the_figure(tmp_path):
    from matplotlib.figure import Figure

    from mdl.plot import plot_robust, plot_trace

    p = mdl.load(PLANAR)
    trace = p.run("(k2, xi2[3]) (k1, xi1[3])")
    fig = Figure()
    ax = fig.add_subplot()
    assert plot_trace(p.model, trace, ax=ax) is fig
    assert len(ax.lines) >= 2
    out = tmp_path / "run.png"
    assert isinstance(p.plot(trace, out), Figure)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = p.analyse("(k2, xi2[3]) (k1, xi1[3])", samples=20)
    fig2 = Figure()
    axes = fig2.subplots(1, 2)
    assert plot_robust(p.model, report, axes=tuple(axes)) is fig2


def test_analyse_takes_a_problem_or_a_path():
    a = mdl.analyse(PLANAR, "(k2, xi2[3]) (k1, xi1[3])", samples=10, seed=1)
    b = mdl.load(PLANAR).analyse("(k2, xi2[3]) (k1, xi1[3])", samples=10, seed=1)
    np.testing.assert_array_equal(a.sensitivity.matrix, b.sensitivity.matrix)
    assert a.to_dict() == b.to_dict()
