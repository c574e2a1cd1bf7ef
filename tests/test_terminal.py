"""What a person sees on a terminal: tables at 80 columns, the progress display, -q, the
robustness table, and a reader of stdout that goes away.

The tables are rendered through the same rich Console the commands use, at a fixed width,
so that what a test reads is what an 80-column terminal would show.
"""

from __future__ import annotations

import io
import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest
from rich.console import Console

import mdl
from mdl.base.numbers import short, vec
from mdl.learn.progress import Tick
from mdl.ui import report
from mdl.ui.cli import main
from mdl.ui.shell import compile_notices

ROOT = Path(__file__).resolve().parent.parent
PROGRAMS = ROOT / "programs"
PLANAR = str(PROGRAMS / "planar.mdl")
BEST = {  # learned programs of the shipped problems (mdl learn), as mode strings
    "planar": "(k2, xi2[3]) (k1, xi1[3]) (k2, xi2[1]) (k1, xi1[4]) (k2, xi2[5])",
    "unicycle": "(go, ran[1]) (left, aimed) (go, ran[1]) (go, ran[3])",
    "maze45": "(north, go[3]) (east, go[5]) (south, go[2]) (east, go[2]) (north, go[8]) (east, go[2])",
}


def console(width: int, terminal: bool = False) -> Console:
    return Console(width=width, file=io.StringIO(), highlight=False, force_terminal=terminal,
                   color_system=None)


def shown(trace, width: int, monkeypatch) -> str:
    """What ``mdl run`` puts on a stderr ``width`` columns wide."""
    out = console(width)
    monkeypatch.setattr(report, "stderr", out)
    report.print_trace(trace)
    return out.file.getvalue()


def cells(trace) -> list[str]:
    """Every number of the segment table, as the table formats it."""
    got = []
    for s in trace.segments:
        got += [short(s.start_time), short(s.duration), short(s.cost)] + vec(s.state).strip("[]").split(", ")
    return got


# ---- the segment table ---------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(BEST))
def test_at_80_columns_the_run_table_keeps_every_number_whole(name, monkeypatch):
    trace = mdl.load(PROGRAMS / f"{name}.mdl").run(BEST[name])
    text = shown(trace, 80, monkeypatch)
    assert "…" not in text and "..." not in text
    assert all(len(line) <= 80 for line in text.splitlines())
    assert text.startswith("segments") and "│" not in text  # a table, without borders
    folded = " ".join(text.split())  # a state may wrap between its components
    for number in cells(trace):
        assert re.search(rf"(?<![\w.]){re.escape(number)}(?![\w.])", folded), number


def test_a_narrow_terminal_gets_the_segments_as_records(monkeypatch):
    trace = mdl.load(PROGRAMS / "unicycle.mdl").run(BEST["unicycle"])
    text = shown(trace, 50, monkeypatch)
    assert "…" not in text and all(len(line) <= 50 for line in text.splitlines())
    assert text.startswith("segment 1: (go, ran[1])")
    for s in trace.segments:
        assert f"state at switch: {vec(s.state)}" in text and f"duration: {short(s.duration)}" in text


def test_a_wide_terminal_keeps_one_line_per_segment(monkeypatch):
    trace = mdl.load(PROGRAMS / "unicycle.mdl").run(BEST["unicycle"])
    text = shown(trace, 140, monkeypatch)
    rows = [line for line in text.splitlines() if re.match(r"\d+ ", line)]
    assert len(rows) == len(trace.segments)


# ---- stderr ----------------------------------------------------------------------------------
@pytest.mark.slow  # fresh processes
def test_stderr_begins_with_what_happened_not_a_blank_line():
    # A fresh process with stderr a pipe, as a log file or CI sees it.
    done = subprocess.run([sys.executable, "-m", "mdl", "learn", PLANAR, "-N", "3"],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    first = done.stderr.splitlines()[0]
    assert first.startswith("q: cost "), done.stderr
    assert "\x1b[" not in done.stderr  # no frames of a progress bar, no colour codes


def test_a_summary_is_one_line_whatever_the_width(monkeypatch):
    result = mdl.load(PLANAR).learn()
    out = console(40)  # stderr not a terminal, and narrow
    monkeypatch.setattr(report, "stderr", out)
    report.print_learn_summary(result)
    lines = out.file.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("q: cost 0.4949895964") and "7808 distinct states" in lines[0]


def test_the_progress_display_says_depth_states_rate_and_time_left(monkeypatch):
    out = console(80, terminal=True)
    monkeypatch.setattr(report, "stderr", out)
    times = iter([0.0, 0.3, 1.25, 2.5, 3.0])
    monkeypatch.setattr(report.time, "perf_counter", lambda: next(times))
    with report.Progress() as progress:
        def tick(done, states, pairs):
            return Tick(phase="explore", done=done, total=400, depth=3, horizon=5, states=states, pairs=pairs, modes=10)

        progress.update("explore", 0, tick(0, 1200, 10_000))
        # A quarter second is no rate (the core's first load, one chunk): no time left yet.
        progress.update("explore", 10, tick(10, 1210, 10_100))
        assert progress._bar.tasks[0].fields["info"] == "depth 3 of 5 · 1.21k states · - pairs/s"
        progress.update("explore", 100, tick(100, 1500, 20_000))
        line = progress._bar.tasks[0].fields["info"]
        # 10,000 pairs in 1.25 s; 300 states x 10 modes left: 3000 pairs, 0.4 s.
        assert line == "depth 3 of 5 · 1.5k states · 8k pairs/s · ~<1 s left"
        progress.update("explore", 300, tick(300, 2000, 40_000))
        assert progress._bar.tasks[0].fields["info"].endswith("· 16k pairs/s · ~<1 s left")
        progress.update("learn", 250_000, Tick(phase="learn", done=250_000, nodes=9748, horizon=5))
        assert progress._bar.tasks[-1].fields["info"] == "Q-learning · 250k updates over 9.75k nodes"
    assert report.active is None


def test_the_progress_display_says_when_it_waits_for_a_compile(monkeypatch):
    out = console(80, terminal=True)
    monkeypatch.setattr(report, "stderr", out)
    compile_notices(True)
    with report.Progress() as progress:
        logging.getLogger("mdl").warning("compiling mdl's simulation core (once per installation, 20-90 s)")
        notes = [t.fields["info"] for t in progress._bar.tasks]
        assert notes == ["waiting for the simulation core to compile (once)"]
        progress.update("explore", 0,
                        Tick(phase="explore", done=0, total=1, depth=1, horizon=5, states=1, pairs=0, modes=10))
        assert all("compile" not in t.fields["info"] for t in progress._bar.tasks)  # work goes on: gone


@pytest.mark.parametrize("command, hides", [
    ("learn", "No progress, summary line or compile notice"),
    ("run", "No table, warnings or compile notice"),
    ("robust", "No warnings or compile notice"),
])
def test_the_help_says_what_quiet_hides(capsys, command, hides):
    assert main([command, "--help"]) == 0
    assert hides in " ".join(capsys.readouterr().out.split())


def test_quiet_learning_prints_the_program_and_no_summary(capsys):
    assert main(["learn", PLANAR, "-q"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("// learned by mdl") and err == ""


# ---- mdl robust --------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_robust_switch_table_is_aligned_and_quiet_silences_stderr(capsys, tmp_path):
    program = tmp_path / "best.mdl"
    program.write_text(f'include "{PROGRAMS.as_posix()}/unicycle.mdl"\nprogram best = {BEST["unicycle"]}\n')
    assert main(["robust", str(program), "--samples", "20", "-q"]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    lines = out.splitlines()
    head = lines.index(next(line for line in lines if line.startswith("switch")))
    table = lines[head:head + 5]
    assert table[0].split() == ["switch", "mode", "tau", "L_f", "g", "margin", "flip", "radius"]
    # Right-aligned numbers: every row ends its tau, rate and margin columns where the header does.
    for word in ("tau", "L_f g", "margin"):
        end = table[0].index(word) + len(word)
        assert all(row[end - 1] != " " and (len(row) == end or row[end] == " ") for row in table[1:]), word
    assert table[2].split()[:3] == ["2", "(left,", "aimed)"]
    assert lines[head + 5].startswith("monte carlo: 20 starts")


# ---- a reader of stdout that goes away -----------------------------------------------------------
def _piped(*args: str, read: int = 1) -> tuple[int, str]:
    """Run mdl with stdout to a pipe whose reader takes ``read`` lines and closes it."""
    p = subprocess.Popen([sys.executable, "-m", "mdl", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         cwd=ROOT)
    for _ in range(read):
        p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read().decode()
    return p.wait(timeout=300), err


@pytest.mark.slow  # fresh processes
def test_a_reader_that_goes_away_leaves_the_code_of_the_work_done(tmp_path):
    bad = tmp_path / "bad.mdl"
    bad.write_text("law x\n")
    many = [PLANAR] * 200  # lines written after the reader has gone (each is flushed)
    code, err = _piped("check", *many, str(bad))
    assert code == 1 and "bad.mdl:1:6: error:" in err and "Traceback" not in err  # the bad file still counts
    code, err = _piped("check", *many)
    assert code == 0 and err == ""


# ---- every --help example runs as written ----------------------------------------------------
def _examples() -> list[tuple[str, str]]:
    """(command, example line) of every command's --help, as a user would copy them."""
    from click.testing import CliRunner

    from mdl.ui.cli import cli

    found = []
    for name in [None, *sorted(cli.commands)]:
        args = ["--help"] if name is None else [name, "--help"]
        text = CliRunner().invoke(cli, args, prog_name="mdl").output  # the help as the command prints it
        block = text.split("Example:", 1)[1].split("\n\n", 1)[0] if "Example:" in text else ""
        found += [(name or "mdl", line.split("  #")[0].strip()) for line in block.splitlines() if line.strip()]
    return found


@pytest.mark.slow  # a dozen fresh processes
def test_every_help_example_runs_as_written(tmp_path):
    import os
    import shutil

    examples = _examples()
    commands = {c for c, _ in examples}
    assert {"mdl", "check", "fmt", "run", "learn", "robust", "graph", "refine"} <= commands  # each has one
    bin_dir = Path(sys.executable).parent  # where pip put the mdl script
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")

    def session(command: str) -> tuple[str, list[str], subprocess.CompletedProcess]:
        # A command's example lines are one session, in order (a line may use the file
        # the one before wrote), in a folder with a copy of programs/.
        lines = [line for c, line in examples if c == command]
        if shutil.which("dot") is None:
            lines = [line for line in lines if not ("graph" in line and ".png" in line)]  # Graphviz draws it
        work = tmp_path / command
        shutil.copytree(PROGRAMS, work / "programs")
        done = subprocess.run(["bash", "-e", "-c", "\n".join(lines)], cwd=work, env=env, capture_output=True,
                              text=True)
        return command, lines, done

    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:  # the sessions are independent
        for command, lines, done in pool.map(session, sorted(commands)):
            assert done.returncode == 0, f"mdl {command} --help:\n" + "\n".join(lines) + f"\n{done.stderr}"
            assert "Traceback" not in done.stderr


@pytest.mark.slow  # fresh processes
def test_python_dash_m_mdl_and_shell_completion_work_as_the_readme_says():
    import os

    done = subprocess.run([sys.executable, "-m", "mdl", "--version"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("mdl, version ")
    env = dict(os.environ, COMP_WORDS="mdl le", COMP_CWORD="1", _MDL_COMPLETE="bash_complete")
    done = subprocess.run([sys.executable, "-c", "from mdl.ui.cli import entry; entry()"], env=env,
                          capture_output=True, text=True)
    assert done.stdout.split() == ["plain,learn"]
    env["_MDL_COMPLETE"] = "bash_source"
    done = subprocess.run([sys.executable, "-c", "from mdl.ui.cli import entry; entry()"], env=env,
                          capture_output=True, text=True)
    assert "_mdl_completion()" in done.stdout and "complete -o nosort -F _mdl_completion" in done.stdout
