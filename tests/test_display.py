"""Results in a notebook: short reprs, each result's own HTML, and the pictures IPython's
formatters add (mdl/display.py) for results of the public API.

The HTML is read back as text (tags stripped) and must say the numbers ``mdl run``,
``mdl learn``, ``mdl robust`` and ``mdl refine`` say; the MDL a result shows must load and
run to the result's cost; a result's embedded picture must be the very PNG its ``--plot``
file is.
"""

from __future__ import annotations

import base64
import gc
import html
import re
import subprocess
import sys
from pathlib import Path

import pytest

import mdl
from mdl import display
from mdl.sim.run_program import simulate

ROOT = Path(__file__).resolve().parent.parent
PLANAR = ROOT / "programs" / "planar.mdl"
BEST = "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5])"


def text_of(markup: str) -> str:
    """What a reader sees: tags gone, entities decoded, blanks collapsed."""
    inline = re.sub(r"</?span[^>]*>", "", markup)  # highlighted MDL: a token per span
    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", " ", inline))).strip()


def picture(markup: str) -> bytes | None:
    m = re.search(r'src="data:image/png;base64,([^"]+)"', markup)
    return base64.b64decode(m.group(1)) if m else None


@pytest.fixture(scope="module")
def planar():
    p = mdl.load(PLANAR)
    return p, p.learn(method="dp")


@pytest.fixture(scope="module")
def analyses(planar):
    """(the robust report, the refined result) of the learned planar program."""
    p, r = planar
    return p.analyse(r.program, samples=50, seed=0), p.refine(r.program)


def test_plain_reprs_are_one_short_line(planar, analyses):
    p, r = planar
    trace = p.run(BEST)
    assert repr(trace) == "<Trace ok: 5 modes, cost 0.4949895964, final state [0.487139, -0.0878067]>"
    assert repr(r) == "<LearnResult ok: cost 0.4949895964, optimal, 5 modes, 7808 distinct states>"
    report, refined = analyses
    assert repr(report) == "<RobustReport ok: 5 modes, radius 0.001, singular values [827.941, 0]>"
    assert repr(refined) == "<RefineResult ok: cost 0.4949895964 -> 0.4871392896>"


def test_a_runs_html_is_its_segment_table(planar):
    p, _ = planar
    trace = p.run(BEST)
    shown = text_of(trace._repr_html_())
    assert shown.startswith("run: ok (the program ran to its end) cost 0.4949895964 final state [0.487139, "
                            "-0.0878067] start [1, 1] # mode start duration state at switch cause |L_f g| cost")
    for i, s in enumerate(trace.segments, start=1):
        assert " ".join(s.cells(i)) in shown  # the rows of mdl run's table
    assert "<img" not in trace._repr_html_()  # a run alone does not know its problem


def test_an_incomplete_run_says_why_in_red(planar):
    p, _ = planar
    bad = mdl.load(PLANAR.read_text().replace("x[2]^2 < M * delta^j", "x[2]^2 < -1"), file=str(PLANAR))
    trace = bad.run("(k1, xi1[1])")
    markup = trace._repr_html_()
    assert trace.status == "incomplete" and "#c62828" in markup and "chi-infinity" in text_of(markup)


def test_a_learn_results_html_has_the_program_as_mdl_and_the_verdict(planar):
    _, r = planar
    shown = text_of(r._repr_html_())
    assert shown.startswith(f"learned: cost 0.4949895964, optimal program best = {BEST} learned cost 0.494989596366 "
                            "exact optimum 0.494989596366 (DP on the explored graph)")
    assert "9748 (state, depth) nodes, 7808 distinct; 19410 pairs" in shown
    assert '<span style="color: #008000; font-weight: bold">program</span>' in r._repr_html_()  # highlighted


def test_a_robust_reports_html(analyses):
    report, _ = analyses
    shown = text_of(report._repr_html_())
    assert shown.startswith("robustness: ok (5 switches, all transversal) program " + BEST)
    assert "singular values [827.941, 0]" in shown and "50 starts, ball of radius 0.001" in shown
    for w in report.sensitivity.switches:
        assert " ".join(w.cells()) in shown  # the rows of mdl robust's table
    assert "x_f[2] -723.751 -402.084" in shown


def test_a_refine_results_mdl_runs_to_its_cost(analyses):
    _, refined = analyses
    markup = refined._repr_html_()
    shown = text_of(markup)
    assert shown.startswith("refined: cost 0.4949895964 → 0.4871392896, ok (converged)")
    text = html.unescape(re.sub(r"<[^>]+>", "", re.search(r"<pre[^>]*>(.*?)</pre>", markup, re.S).group(1)))
    assert text.startswith("interrupt xi2_1r: x[1]^2 < 0.42194126063407134\n")
    again = mdl.load(PLANAR.read_text() + "\n" + text, file=str(PLANAR)).run("refined")
    assert again.cost == refined.cost


def test_a_problems_summary():
    shown = text_of(mdl.load(PLANAR)._repr_html_())
    assert shown == (f"problem planar ({PLANAR}) system continuous, 2 states: x = [1, 1]; inputs u[2] "
                     "constants M = 1, delta = 0.75 laws k1, k2 interrupts xi1[1..5], xi2[1..5] "
                     "modes 10: (k1, xi1[1..5]), (k2, xi2[1..5]) cost terminal: norm(x) programs none "
                     "learn horizon 5, method q, seed 0")
    maze = text_of(mdl.load(ROOT / "programs" / "maze.mdl")._repr_html_())
    assert "modes 5: N, S, E, W, stay" in maze and "worlds grid maze (10 x 10)" in maze


def test_families_in_ranges():
    assert display.families(["a[1]", "a[2]", "a[3]", "b", "a[5]", "a[7]", "a[6]"]) == \
        ["a[1..3]", "b", "a[5]", "a[7]", "a[6]"]
    assert display.families([]) == []


@pytest.mark.slow
def test_the_picture_is_the_plot_files_png(planar, tmp_path):
    p, r = planar
    p.plot(r.trace, tmp_path / "run.png")  # mdl learn --plot
    assert picture(display.result_html(r)) == (tmp_path / "run.png").read_bytes()


@pytest.mark.slow
def test_the_pictures_of_the_analyses(planar, analyses, tmp_path):
    from mdl.plot.robust import plot_robust

    p, _ = planar
    report, refined = analyses
    plot_robust(p.model, report, tmp_path / "robust.png", system=p.system)  # mdl robust --plot
    assert picture(display.result_html(report)) == (tmp_path / "robust.png").read_bytes()
    png = picture(display.result_html(refined))
    assert png.startswith(b"\x89PNG") and len(png) > 20_000


def test_results_made_below_the_api_have_no_picture_and_are_forgotten_when_gone(planar):
    p, _ = planar
    below = simulate(p.model, p.program(BEST), system=p.system)
    assert display.origin(below) is None and picture(display.result_html(below)) is None
    trace = p.run(BEST)
    key = id(trace)
    assert display.origin(trace) is p and key in display._ORIGINS
    del trace
    gc.collect()
    assert key not in display._ORIGINS


@pytest.mark.slow
def test_formatters_in_a_shell(planar):
    from IPython.core.interactiveshell import InteractiveShell

    shell = InteractiveShell.instance()
    display.register(shell)
    display.register(shell)  # twice is once
    p, r = planar
    data, _ = shell.display_formatter.format(r)
    assert data["text/plain"] == repr(r) and picture(data["text/html"]) is not None
    fig = p.plot(r.trace)
    data, _ = shell.display_formatter.format(fig)
    assert data["image/png"][:4] == b"\x89PNG"  # a Figure made without pyplot is a picture too


@pytest.mark.slow
def test_import_mdl_does_not_import_ipython_and_registers_in_a_running_shell():
    code = ("import sys, mdl; assert 'IPython' not in sys.modules and 'ipywidgets' not in sys.modules\n"
            "from IPython.core.interactiveshell import InteractiveShell\n"
            "from mdl.sim.run_program import Trace\n"
            "shell = InteractiveShell.instance(); fmt = shell.display_formatter.formatters['text/html']\n"
            "assert Trace not in fmt.type_printers\n"
            "mdl._in_ipython(); assert Trace in fmt.type_printers; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.strip() == "ok", out.stderr
