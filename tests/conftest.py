"""What the tests share: the command line run in this process, and the shipped problems.

``cli("learn", path, "-N", 3)`` runs ``mdl learn ...`` as ``mdl.ui.cli.main`` does and gives
(exit code, stdout, stderr), each apart (sqlite-utils' CliRunner habit); no run may print a
traceback. ``planar`` is the paper's problem, loaded (parsed, checked, compiled) once.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import mdl
from mdl.ui.cli import main

ROOT = Path(__file__).resolve().parent.parent
PROGRAMS = ROOT / "programs"
PLANAR = str(PROGRAMS / "planar.mdl")


@pytest.fixture
def cli(capsys):
    """``mdl ARGS`` in this process: (exit code, stdout, stderr), never with a traceback."""

    def run(*args) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        out, err = capsys.readouterr()
        assert "Traceback" not in err and "Traceback" not in out
        return code, out, err

    return run


@pytest.fixture(scope="session")
def planar() -> mdl.Problem:
    """programs/planar.mdl, loaded once for the session (read only: a test that needs it
    otherwise, as a file to copy or with programs of its own, has a fixture of that name)."""
    return mdl.load(PLANAR)
