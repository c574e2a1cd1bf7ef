"""A command imports what its work needs, and no more (issue 25: start-up).

Each case runs a command in a fresh interpreter, in-process through ``mdl.ui.cli.main``,
and then lists which of the heavy packages it loaded: numba (and the simulation core it
compiles) and scipy are half a second or more of imports, matplotlib and rich a tenth, and
a command that only reads MDL text, or prints plain lines, needs none of them.  The times
are bench/bench_startup.py's; here only what was imported is asserted.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("numba", "llvmlite", "scipy", "scipy.linalg", "matplotlib", "rich", "mdl.sim", "mdl.sim.core", "mdl.api",
         "lark", "mdl.lang")


def imported(*argv: str, then: str = "") -> set[str]:
    """Which of ``HEAVY`` are in ``sys.modules`` after ``mdl ARGV`` (and the code ``then``)."""
    code = ("import json, sys\n"
            "from mdl.ui.cli import main\n"
            f"main({list(argv)!r})\n"
            f"{then}\n"
            f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    return set(json.loads(p.stdout.splitlines()[-1]))


def test_help_imports_neither_the_parser_nor_the_api():
    assert imported("--help") == set()


@pytest.mark.parametrize("argv", [("check", "programs/planar.mdl"), ("fmt", "--check", "programs/planar.mdl"),
                                  ("check", "programs/maze.mdl", "programs/unicycle.mdl")])
def test_commands_that_read_text_import_no_simulation(argv):
    # The parser and the checker, nothing of the simulation nor of the pictures.
    assert imported(*argv) == {"lark", "mdl.lang"}


@pytest.mark.slow
def test_the_language_server_imports_no_simulation_until_a_lens_runs():
    # What ``mdl lsp`` imports before it answers, and the analysis of a document.
    got = imported("--version", then="import mdl.lsp.server\nfrom mdl.lsp.analysis import analyse\n"
                                     "analyse(open('programs/planar.mdl').read(), 'programs/planar.mdl')")
    assert not got & {"numba", "llvmlite", "scipy", "matplotlib", "rich", "mdl.sim"}, got


@pytest.mark.slow
def test_a_quiet_run_and_learn_import_neither_rich_nor_matplotlib():
    # They print plain lines: rich is for the tables and the progress display, matplotlib
    # for --plot.  A run or a learning loads the compiled code's kept object files without
    # numba (sim/core/objects.py), and a known affine mode's e^{Mh} without scipy.
    for argv in (("run", "programs/planar.mdl", "--modes", "(k2, xi2[3])", "-q"),
                 ("run", "programs/maze.mdl", "--modes", "N E", "-q"),
                 ("run", "programs/unicycle.mdl", "--modes", "(go, near[1])", "-q"),
                 ("learn", "programs/planar.mdl", "-N", "1", "--method", "dp", "-q")):
        imported(*argv)  # what it needs of the core compiled and kept, if it was not
        got = imported(*argv)
        assert "mdl.sim.core" in got and not got & {"rich", "matplotlib"}, (argv, got)
        assert not got & {"numba", "scipy"}, (argv, got)
