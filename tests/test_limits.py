"""Size limits (mdl/limits.py): huge input is refused before work starts, with the limit
and the environment variable that raises it; raising it lets the same input through.

The small cases live as files in tests/cases/errors (limit_*.mdl); the ones here are too
big to keep in the repository and are generated.  No test measures time: "before work
starts" is shown by the refusal coming from the stage that must refuse it (the token
count, before any parsing), which also keeps the 10^6-element literal from being parsed.
"""

from __future__ import annotations

import pytest

import mdl
from mdl.base.limits import LIMITS, limit, limit_hint
from mdl.lang import parser
from mdl.ui.cli import main

BASE = """system continuous {
  state x = [1, 1]
  input u[2]
  flow x' = u
}
law k: u = -x
interrupt xi: x[1] < 0
modes (k, xi)
"""


def run_check(capsys, path) -> tuple[int, str]:
    code = main(["check", str(path)])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, err


def test_every_limit_has_a_variable_and_a_default():
    for name, spec in LIMITS.items():
        assert spec.env.startswith("MDL_MAX_") and 0 < spec.default <= spec.hard
        assert limit(name) == spec.default


def test_a_limit_is_raised_by_its_variable_and_bad_values_are_usage_errors(monkeypatch):
    monkeypatch.setenv("MDL_MAX_FAMILY", "20_000")
    assert limit("family") == 20_000
    monkeypatch.setenv("MDL_MAX_FAMILY", " ")
    assert limit("family") == 10_000  # empty: the default
    for bad in ("-5", "0", "lots"):
        monkeypatch.setenv("MDL_MAX_FAMILY", bad)
        with pytest.raises(mdl.UsageError, match=f"MDL_MAX_FAMILY='{bad}' is not a whole number of at least 1"):
            limit("family")
    monkeypatch.setenv("MDL_MAX_NESTING", "100000")
    assert limit("nesting") == 200  # past the hard cap: stays at the cap
    assert "cannot be raised" in limit_hint("nesting")


def test_a_million_element_literal_is_refused_before_parsing(capsys, tmp_path, monkeypatch):
    row = "[" + ", ".join(["1"] * 1000) + "]"
    f = tmp_path / "huge.mdl"
    f.write_text(BASE + "const big = [" + ", ".join([row] * 1000) + "]\n")
    calls = []
    monkeypatch.setattr(parser, "lark_parser", lambda: calls.append(1) or pytest.fail("the parser was reached"))
    code, err = run_check(capsys, f)
    assert code == 1 and not calls
    assert "huge.mdl:9:" in err
    assert "more than 100000 tokens in one file" in err and "set MDL_MAX_TOKENS to raise it" in err
    # The source line is shown as a window around the caret, not 4 MB of it.
    assert len(err) < 1000


def test_raising_the_token_limit_lets_a_big_literal_through(monkeypatch):
    body = BASE + "const big = [" + ", ".join(["1"] * 600) + "]\n"
    monkeypatch.setenv("MDL_MAX_TOKENS", "1000")
    with pytest.raises(mdl.MdlSyntaxError, match="more than 1000 tokens.*set MDL_MAX_TOKENS to raise it"):
        mdl.check(body, file="big.mdl")
    monkeypatch.setenv("MDL_MAX_TOKENS", "2000")
    assert mdl.check(body, file="big.mdl").system.n == 2


def test_comments_do_not_count_as_tokens():
    body = BASE + "// " + " ".join(["1"] * 200_000) + "\n"
    mdl.check(body, file="commented.mdl")


def test_a_file_past_the_size_limit_is_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("MDL_MAX_SOURCE_BYTES", "1000")
    f = tmp_path / "long.mdl"
    f.write_text(BASE + "// " + "x" * 2000 + "\n")
    code, err = run_check(capsys, f)
    assert code == 1 and "file is larger than 1000 bytes; the limit is 1000; set MDL_MAX_SOURCE_BYTES" in err


def chain(tmp_path, depth: int) -> str:
    for i in range(depth):
        (tmp_path / f"inc{i}.mdl").write_text(f'include "inc{i + 1}.mdl"\n')
    (tmp_path / f"inc{depth}.mdl").write_text(BASE)
    return str(tmp_path / "inc0.mdl")


def test_a_deep_include_chain_is_refused_and_the_limit_can_be_raised(capsys, tmp_path, monkeypatch):
    top = chain(tmp_path, 20)
    code, err = run_check(capsys, top)
    assert code == 1
    assert "includes nested deeper than 16 files; the limit is 16; set MDL_MAX_INCLUDE_DEPTH to raise it" in err
    monkeypatch.setenv("MDL_MAX_INCLUDE_DEPTH", "32")
    code, err = run_check(capsys, top)
    assert code == 0, err


@pytest.mark.slow
def test_a_family_can_be_raised(monkeypatch):
    text = BASE.replace("interrupt xi: x[1] < 0\nmodes (k, xi)",
                        "interrupt xi[j in 1..20000]: x[1] < j\nmodes (k, xi[1])")
    with pytest.raises(mdl.CheckError, match="family of 20000 members; the limit is 10000; set MDL_MAX_FAMILY"):
        mdl.check(text, file="fam.mdl")
    monkeypatch.setenv("MDL_MAX_FAMILY", "20000")
    assert len(mdl.check(text, file="fam.mdl").modes) == 1
