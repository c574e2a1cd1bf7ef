"""Replay of the inputs fuzz/run.py found (tests/cases/fuzz/*.mdl): each once crashed or
hung the checker or a compiler; now each must check, or fail with a diagnostic, in time.

The ``.txt`` beside each file keeps the traceback it produced when it was found.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "fuzz"))
from run import main as fuzz_main  # noqa: E402
from target import one_input  # noqa: E402

FOUND = sorted((REPO / "tests" / "cases" / "fuzz").glob("*.mdl"))


@pytest.mark.parametrize("path", FOUND, ids=[p.name for p in FOUND])
def test_found_input_is_handled(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_input(path.read_bytes())  # only MdlError is caught inside; anything else fails here


@pytest.mark.slow
def test_fuzz_smoke(capsys):
    """A small run of the fuzz job itself (the CI job runs 10^4 inputs: .ci/run)."""
    assert fuzz_main(["--inputs", "300", "--seed", "12345", "-q"]) == 0
    out = capsys.readouterr().out
    assert "300 inputs" in out and "0 failures" in out
