"""Bad input gives one diagnostic with the right position, a source line and a caret.

Every top-level file of ``tests/cases/errors/`` is one case (``include/`` holds helper files
that cases include; they are not cases).  A case's first line says what ``mdl check`` must
report::

    // expect: LINE:COL: MESSAGE-SUBSTRING
    // expect: include/broken.mdl:LINE:COL: MESSAGE-SUBSTRING

The second form is for errors inside an included file; its path is relative to the case.
LINE and COL are 1-based, as lark counts them: lines end at ``\\n`` only and a tab is one
column.  To add a case, add a file; nothing here changes.
"""

from __future__ import annotations

import re
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest

import mdl
from mdl.base.errors import SHOWN_WIDTH
from mdl.ui.cli import main

CASES_DIR = Path(__file__).resolve().parent / "cases" / "errors"
CASE_FILES = sorted(CASES_DIR.glob("*.mdl"))
MIN_CASES = 40

EXPECT = re.compile(r"^// expect: (?:(?P<file>[^:]+\.mdl):)?(?P<line>\d+):(?P<col>\d+): (?P<message>.*\S)\s*$")
HEADER = re.compile(r"^(?P<path>.+?):(?P<line>\d+):(?P<col>\d+): error: (?P<message>.+)$")


@dataclass(frozen=True)
class Expected:
    file: Path
    line: int
    col: int
    message: str


def expectation(case: Path) -> Expected:
    first = case.read_bytes().split(b"\n", 1)[0].decode("utf-8").rstrip("\r")
    m = EXPECT.match(first)
    assert m, f"{case.name}: the first line must be '// expect: LINE:COL: MESSAGE', got {first!r}"
    file = (case.parent / m["file"]).resolve() if m["file"] else case
    return Expected(file, int(m["line"]), int(m["col"]), m["message"])


def source_line(file: Path, line: int) -> tuple[str, bool]:
    """Line ``line`` of ``file`` split the way the lexer counts lines, and whether it is text."""
    raw = file.read_bytes().split(b"\n")[line - 1].removesuffix(b"\r")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("utf-8", errors="replace"), False
    return text, "\x00" not in text


def run_check(path: Path, capsys) -> tuple[int, str, str]:
    try:
        code = main(["check", str(path)])
    except BaseException:  # noqa: BLE001 - the point is that nothing escapes
        pytest.fail(f"an exception escaped `mdl check {path.name}`:\n{traceback.format_exc()}")
    out, err = capsys.readouterr()
    return code, out, err


def test_there_are_enough_cases():
    assert len(CASE_FILES) >= MIN_CASES, f"only {len(CASE_FILES)} error cases in {CASES_DIR}"


def test_helper_files_are_not_cases():
    helpers = sorted((CASES_DIR / "include").glob("*.mdl"))
    assert helpers, "the include cases need their helper files"
    assert not set(helpers) & set(CASE_FILES)


@pytest.mark.parametrize("case", CASE_FILES, ids=lambda p: p.stem)
def test_diagnostic(case: Path, capsys):
    want = expectation(case)
    code, out, err = run_check(case, capsys)

    assert "Traceback" not in err, err
    assert code == 1, f"exit code {code}, expected 1 (bad input); stdout={out!r} stderr={err!r}"
    assert out == "", "diagnostics go to stderr, nothing to stdout"
    lines = err.splitlines()
    assert lines, "no diagnostic printed"

    head = HEADER.match(lines[0])
    assert head, f"first stderr line is not 'file:line:col: error: message': {lines[0]!r}"
    if want.file == case:
        assert lines[0].startswith(f"{case}:"), f"diagnostic names another file: {lines[0]!r}"
    else:
        assert Path(head["path"]).resolve() == want.file, f"diagnostic names {head['path']}, expected {want.file}"
    got = (int(head["line"]), int(head["col"]))
    assert got == (want.line, want.col), f"reported at {got[0]}:{got[1]}, expected {want.line}:{want.col}: {lines[0]!r}"
    assert want.message in head["message"], f"message {head['message']!r} lacks {want.message!r}"

    assert len(lines) >= 3, f"expected the source line and a caret under the header, got {lines!r}"
    shown, caret = lines[1], lines[2]
    text, is_text = source_line(want.file, want.line)
    expanded = text.expandtabs(1)  # one column per tab, as the lexer counts them
    if len(expanded) > SHOWN_WIDTH:
        # A long line is shown as a window around the caret, "..." marking the cuts.
        core = shown.strip().removeprefix("...").removesuffix("...")
        assert len(core) == SHOWN_WIDTH and core in expanded, f"{shown!r} is not a window of line {want.line}"
        assert shown[caret.index("^")] == expanded[want.col - 1], f"caret not under column {want.col}"
        return
    indent = len(shown) - len(expanded)
    assert indent >= 0, f"source line {shown!r} is shorter than line {want.line} of the file {expanded!r}"
    if is_text:
        assert shown[indent:] == expanded, f"shown line {shown!r} is not line {want.line} of the file {expanded!r}"
    assert caret.strip() and set(caret.strip()) == {"^"}, f"not a caret line: {caret!r}"
    assert caret.index("^") == indent + want.col - 1, f"caret not under column {want.col}:\n{shown}\n{caret}"


# ---- regressions found while writing the cases -------------------------------------------------
# Inputs that are valid but rejected, or errors that escape as other exceptions through the API.

VALID_BASE = """system continuous {
  state x = [1, 1]
  input u[2]
  flow x' = u
}
law k: u = -x
interrupt xi: norm(x) < 0.1
modes (k, xi)
"""


def test_constant_can_use_a_grid_declared_before_it():
    # Grids are declared after every constant is evaluated, so the grid is "undefined" here.
    text = 'grid g = ["S.", ".G"]\nconst home = g.start\n' + VALID_BASE
    mdl.check(text, file="const_grid.mdl")


def test_include_path_with_nul_is_an_mdl_error(tmp_path, monkeypatch):
    # Through the API a str may hold a NUL; Path.resolve() raises ValueError on it.
    monkeypatch.chdir(tmp_path)
    with pytest.raises(mdl.MdlError):
        mdl.check('include "a\x00b.mdl"\n', file="nul_include.mdl")
