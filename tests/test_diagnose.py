"""Every error and warning of a file in one pass (``mdl.diagnose``, what ``mdl check`` and the
editor show), from data files.

Every top-level file of ``tests/cases/diagnose/`` is one case (``include/`` holds files the
cases include).  Its first lines list, in file order, every diagnostic it must give::

    // expect: LINE:COL: error: MESSAGE-SUBSTRING
    // expect: LINE:COL: warning: MESSAGE-SUBSTRING

no more and no fewer.  To add a case, add a file.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import mdl

CASES = sorted((Path(__file__).resolve().parent / "cases" / "diagnose").glob("*.mdl"))
EXPECT = re.compile(r"^// expect: (\d+):(\d+): (error|warning): (.*\S)\s*$")


def expectations(case: Path) -> list[tuple[int, int, str, str]]:
    found = []
    for line in case.read_text(encoding="utf-8").splitlines():
        m = EXPECT.match(line)
        if not m:
            break
        found.append((int(m[1]), int(m[2]), m[3], m[4]))
    assert found, f"{case.name} starts with no '// expect:' line"
    return found


@pytest.mark.parametrize("case", CASES, ids=lambda p: p.stem)
def test_every_diagnostic_once_at_its_place(case: Path):
    want = expectations(case)
    got = mdl.diagnose(path=case).diagnostics
    assert [(d.span.line, d.span.column, d.severity) for d in got] == [w[:3] for w in want], \
        "\n".join(d.render() for d in got)
    for d, w in zip(got, want):
        assert w[3] in d.message, f"{d.message!r} lacks {w[3]!r}"


def test_the_same_text_gives_the_same_diagnostics_through_the_api():
    case = next(c for c in CASES if c.stem == "every_error_once")
    by_path = mdl.diagnose(path=case).diagnostics
    by_text = mdl.diagnose(case.read_text(), file=str(case)).diagnostics
    assert [(d.span, d.message) for d in by_path] == [(d.span, d.message) for d in by_text]


def test_first_error_is_the_one_check_raises():
    # mdl.check stops at the first error; diagnose reports it first, then goes on.
    for case in (c for c in CASES if c.stem != "warnings"):
        with pytest.raises(mdl.MdlError) as raised:
            mdl.check(path=case)
        first = mdl.diagnose(path=case).errors
        assert any(d.message == raised.value.message or raised.value.message in d.message for d in first), case.name


def test_a_file_that_is_not_text_is_one_diagnostic(tmp_path):
    path = tmp_path / "binary.mdl"
    path.write_bytes(b"const A = 1\x00\n")
    (only,) = mdl.diagnose(path=path).diagnostics
    assert "binary file" in only.message
    (bad,) = mdl.diagnose(b"const A = \xff\n", file="x.mdl").diagnostics
    assert "invalid UTF-8" in bad.message


@pytest.mark.slow
def test_a_time_budget_bounds_the_rounds_and_keeps_what_was_found():
    import mdl

    lines = ["problem p", "system continuous {", "  state x[2] = [1, 1]", "  input u[2]", "  flow x' = u", "}"]
    lines += [f"law k{i}: u = [1, zz{i}] * x" for i in range(60)]  # 60 errors, a checker round each
    lines += ["law k: u = [1, 0]", "interrupt i: x[1] < 0"] + [f"interrupt j{i}: x[1] < {i}" for i in range(400)]
    lines += ["modes (k, i)"]
    text = "\n".join(lines) + "\n"
    whole = mdl.diagnose(text, file="many.mdl")
    assert sum(d.severity == "error" for d in whole.diagnostics) == 60
    quick = mdl.diagnose(text, file="many.mdl", seconds=0.0)  # one round, then the budget is spent
    errors = [d for d in quick.diagnostics if d.severity == "error"]
    assert 1 <= len(errors) < 60 and errors[0] == next(d for d in whole.diagnostics if d.severity == "error")
