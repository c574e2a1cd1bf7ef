"""The formatter round trip: canonical text is a fixed point and keeps the tree and comments.

Inputs are every ``programs/*.mdl`` and the golden cases of ``tests/cases/format/``: each
``NAME.mdl`` there has its canonical text in ``NAME.expected`` (black-style goldens).  To
add a golden case, add the pair of files.
"""

from __future__ import annotations

import shutil
import traceback
from collections import Counter
from pathlib import Path

import pytest

import mdl
from mdl.ui.cli import main

REPO = Path(__file__).resolve().parents[1]
PROGRAMS = sorted((REPO / "programs").glob("*.mdl"))
FORMAT_DIR = Path(__file__).resolve().parent / "cases" / "format"
GOLDEN_INPUTS = sorted(FORMAT_DIR.glob("*.mdl"))
GOLDEN_EXPECTED = [p.with_suffix(".expected") for p in GOLDEN_INPUTS]
ALL_INPUTS = PROGRAMS + GOLDEN_INPUTS + GOLDEN_EXPECTED
CANONICAL = PROGRAMS + GOLDEN_EXPECTED
NON_CANONICAL = [p for p in GOLDEN_INPUTS if p.read_bytes() != p.with_suffix(".expected").read_bytes()]


def _id(path: Path) -> str:
    return f"{path.parent.name}/{path.name}"


def read(path: Path) -> str:
    return path.read_bytes().decode("utf-8")


def comments(text: str) -> list[str]:
    """Every ``//`` comment of ``text`` outside a string, right-stripped, in order.

    Independent of mdl's own scanner: lines end at ``\\n`` only, as in the lexer.
    """
    found = []
    for line in text.split("\n"):
        in_string = False
        for col, ch in enumerate(line):
            if ch == '"':
                in_string = not in_string
            elif not in_string and line.startswith("//", col):
                found.append(line[col:].rstrip())
                break
    return found


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except BaseException:  # noqa: BLE001 - nothing may escape the command
        pytest.fail(f"an exception escaped `mdl {' '.join(argv)}`:\n{traceback.format_exc()}")
    out, err = capsys.readouterr()
    return code, out, err


def test_the_inputs_exist():
    assert len(PROGRAMS) >= 5
    assert len(GOLDEN_INPUTS) >= 5
    missing = [p.name for p in GOLDEN_EXPECTED if not p.is_file()]
    assert not missing, f"golden inputs without a .expected file: {missing}"
    assert NON_CANONICAL, "some golden inputs must need reformatting"


@pytest.mark.parametrize("path", ALL_INPUTS, ids=_id)
def test_format_is_idempotent(path: Path):
    once = mdl.format(mdl.parse(read(path), str(path)))
    twice = mdl.format(mdl.parse(once, str(path)))
    assert twice == once


@pytest.mark.parametrize("path", ALL_INPUTS, ids=_id)
def test_format_keeps_the_tree(path: Path):
    tree = mdl.parse(read(path), str(path))
    again = mdl.parse(mdl.format(tree), "formatted.mdl")
    assert again == tree


@pytest.mark.parametrize("path", ALL_INPUTS, ids=_id)
def test_format_keeps_every_comment(path: Path):
    text = read(path)
    before = comments(text)
    formatted = mdl.format(mdl.parse(text, str(path)))
    assert Counter(comments(formatted)) == Counter(before)


@pytest.mark.parametrize("path", GOLDEN_INPUTS, ids=_id)
def test_golden_output(path: Path):
    expected = read(path.with_suffix(".expected"))
    assert mdl.format(mdl.parse(read(path), str(path))) == expected


@pytest.mark.parametrize("path", CANONICAL, ids=_id)
def test_canonical_text_formats_to_itself(path: Path):
    text = read(path)
    assert mdl.format(mdl.parse(text, str(path))) == text


@pytest.mark.parametrize("path", CANONICAL, ids=_id)
def test_fmt_check_accepts_canonical_files(path: Path, tmp_path: Path, capsys):
    copy = tmp_path / path.name
    shutil.copyfile(path, copy)
    code, out, err = run(["fmt", "--check", str(copy)], capsys)
    assert (code, out, err) == (0, "", "")
    assert copy.read_bytes() == path.read_bytes()


@pytest.mark.parametrize("path", NON_CANONICAL, ids=_id)
def test_fmt_check_rejects_non_canonical_files(path: Path, tmp_path: Path, capsys):
    copy = tmp_path / path.name
    shutil.copyfile(path, copy)
    code, out, err = run(["fmt", "--check", str(copy)], capsys)
    assert code == 1
    assert out == ""
    assert f"would reformat {copy}" in err
    assert "Traceback" not in err
    assert copy.read_bytes() == path.read_bytes(), "--check must not change the file"


@pytest.mark.parametrize("path", NON_CANONICAL, ids=_id)
def test_fmt_rewrites_to_the_golden(path: Path, tmp_path: Path, capsys):
    copy = tmp_path / path.name
    shutil.copyfile(path, copy)
    code, _, err = run(["fmt", str(copy)], capsys)
    assert code == 0, err
    assert copy.read_bytes() == path.with_suffix(".expected").read_bytes()
    code, _, _ = run(["fmt", "--check", str(copy)], capsys)
    assert code == 0


def test_fmt_check_reports_a_syntax_error(tmp_path: Path, capsys):
    bad = tmp_path / "bad.mdl"
    bad.write_text("const a = = 1\n", encoding="utf-8")
    code, out, err = run(["fmt", "--check", str(bad)], capsys)
    assert code == 1
    assert out == ""
    assert err.startswith(f"{bad}:1:11: error: ")
    assert "Traceback" not in err


# ---- line ends ------------------------------------------------------------------------------
@pytest.mark.parametrize("end", ["\r", "\r\n"], ids=["cr", "crlf"])
def test_cr_and_crlf_end_lines(end: str):
    # A lone CR (old Mac files) and CR LF (Windows) end lines as LF does: comments stop
    # there and diagnostics give the right line.
    text = end.join(["// a comment", "const a = 1  // trails a", "const b = 2", ""])
    tree = mdl.parse(text, "cr.mdl")
    assert [i.name for i in tree.items] == ["a", "b"]
    assert tree.items[0].trailing == "// trails a"
    with pytest.raises(mdl.MdlError) as err:
        mdl.parse(end.join(["const a = 1", "const = 2", ""]), "cr.mdl")
    assert str(err.value.span) == "cr.mdl:2:7"


# ---- comment text that the line scanner and the lexer disagree on -----------------------------
# The lexer ends lines at "\n" only; str.splitlines() also splits at \r, \v, \f, \x1c-\x1e,
# \x85, \u2028 and \u2029, which a comment (or string) may contain.


@pytest.mark.parametrize("sep", ["\u2028", "\x0c", "\x85"], ids=["u2028", "formfeed", "nel"])
def test_comment_containing_a_line_separator_is_kept_whole(sep: str):
    text = f"const a = 1  // one{sep}two\n// before b\nconst b = 2\n"
    tree = mdl.parse(text, "sep.mdl")
    assert tree.items[0].trailing == f"// one{sep}two"
    assert tree.items[1].comments == ("// before b",)
    formatted = mdl.format(tree)
    assert formatted == text
    assert mdl.parse(formatted, "sep.mdl") == tree


@pytest.mark.parametrize("sep", ["\u2028", "\x0c"], ids=["u2028", "formfeed"])
def test_string_containing_a_line_separator_keeps_comments_in_place(sep: str):
    # Every later comment is scanned one line too far down: each `mdl fmt` pass moves it
    # one statement further, so formatting is not even idempotent.
    text = f'learn {{\n  method: "a{sep}b"\n}}\nconst a = 1\n// leads b\nconst b = 2  // trails b\nconst c = 3\n'
    once = mdl.format(mdl.parse(text, "sep.mdl"))
    assert mdl.format(mdl.parse(once, "sep.mdl")) == once, "formatting is not idempotent"
    tree = mdl.parse(text, "sep.mdl")
    assert tree.items[0].items[0].value.value == f"a{sep}b"
    assert tree.items[2].comments == ("// leads b",)
    assert tree.items[2].trailing == "// trails b"
    assert once == text


def test_form_feed_between_statements_keeps_comments_in_place():
    # The grammar ignores \f as whitespace (a page break); the comment scanner counts it as a line.
    text = "const a = 1\n\x0c\n// leads b\nconst b = 2\n"
    tree = mdl.parse(text, "ff.mdl")
    assert tree.items[1].comments == ("// leads b",)
    assert tree.footer == ()
