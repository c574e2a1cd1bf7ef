"""The language server's answers on text alone (mdl/lsp/analysis.py, navigate.py, complete.py, ...),
and its tables against the tables they describe."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("lsprotocol")

from lsprotocol import types  # noqa: E402

from mdl.lsp import analysis, complete, edits, lenses, navigate  # noqa: E402
from mdl.lsp.convert import to_column, to_range  # noqa: E402
from mdl.lsp.hover import FUNCTION_DOCS, setting_doc  # noqa: E402
from mdl.base.errors import Span  # noqa: E402
from mdl.model.optable import FUNCTIONS  # noqa: E402
from mdl.model.settings import LEARN_SCHEMA, MEANINGS, SIM_SCHEMA  # noqa: E402

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"


def test_every_function_has_a_signature_and_every_setting_a_meaning():
    assert set(FUNCTION_DOCS) == set(FUNCTIONS)
    assert set(MEANINGS) == set(LEARN_SCHEMA) | set(SIM_SCHEMA)
    assert all(setting_doc(k) for k in MEANINGS)
    assert "default `auto`" in setting_doc("updates") and "one of q, dp" in setting_doc("method")


@pytest.mark.parametrize("before,context", [
    ("modes (", "law"), ("modes (k1, ", "interrupt"), ("modes (k1, xi1[1..5]), (k2", "law"),
    ("modes {k1, k2} * {", "interrupt"), ("modes {k1, ", "law"), ("mode N = (k1, x", "interrupt"),
    ("program p = (k1, xi) ", "mode"), ("learn {\n  ", "learn"), ("learn { horizon: 5 me", "learn"),
    ("simulate { rtol: ", "expression"), ("cost {\n  terminal: norm(x)\n  ", "cost"),
    ("law k: u = ", "expression law"), ("", "statement"), ("modes (k1, xi1)\n", "statement"),
    ("modes (k1, xi1)\nla", "statement"), ("system continuous {\n  ", "system"),
    ("interrupt i: x[1] <\n  ", "expression interrupt"), ("cost { terminal: ", "expression cost"),
    ("system continuous {\n  flow x' = ", "expression system"), ("const A = ", "expression const"),
])
def test_what_the_grammar_expects_where(before, context):
    assert complete.completion_context(before) == context


def test_utf16_columns():
    lines = ["const é = 1 // 🙂 x"]
    r = to_range(Span("f", 1, 18, 1, 19), lines[0])
    assert (r.start.character, r.end.character) == (18, 19)  # the emoji is two code units
    assert to_column(lines, types.Position(line=0, character=19)) == (1, 19)


def test_every_shipped_program_analyses_without_a_diagnostic():
    for path in sorted(PROGRAMS.glob("*.mdl")):
        a = analysis.analyse(path.read_text(), str(path))
        assert a.diagnosis.diagnostics == (), path.name
        assert edits.document_symbols(a), path.name
        assert not edits.formatting(a.text, str(path)), f"{path.name} is not canonical"


def test_run_errors_are_records_not_exceptions():
    text = (PROGRAMS / "planar.mdl").read_text()
    result = lenses.run_program(text, str(PROGRAMS / "planar.mdl"), "nothing")
    assert result["status"] == "error" and "no program 'nothing'" in result["message"]
    assert lenses.lens_title(result).startswith("error: ")


def test_mutated_programs_never_break_an_answer():
    """Damaged copies of the shipped programs (the fuzz job's mutations) through every
    answer of the server, at the start, the middle and the end of the text: none raises."""
    import sys

    import numpy as np

    sys.path.insert(0, str(PROGRAMS.parent / "fuzz"))
    from run import mutate, seeds

    rng = np.random.default_rng(13)
    valid, broken = seeds()
    for _ in range(150):
        data = mutate(valid[int(rng.integers(0, len(valid)))], valid + broken, rng)
        text = data.decode("utf-8", "replace")
        a = analysis.analyse(text, "/nonexistent/fuzz.mdl")
        lines = a.text.split("\n")
        for line in (0, len(lines) // 2, len(lines) - 1):
            p = types.Position(line=line, character=int(rng.integers(0, len(lines[line]) + 1)))
            navigate.hover(a, p)
            complete.completion(a, p)
            navigate.definition(a, p)
            navigate.references(a, p, True)
        analysis.diagnostics(a)
        edits.document_symbols(a)
        lenses.lenses(a, {})
        edits.formatting(a.text, a.file)


def test_quick_fixes_take_the_suggestion():
    text = (PROGRAMS / "planar.mdl").read_text().replace("(k2, xi2[1..5])", "(k2, xj2[1..5])").replace(
        "x[2]^2 < M", "x[2]^2 < time + M")
    a = analysis.analyse(text, str(PROGRAMS / "planar.mdl"))
    found = analysis.diagnostics(a)
    fixes = edits.code_actions(a, found)
    found_edits = sorted((f.title, f.edit.changes[a.uri][0]) for f in fixes)
    assert [(t, e.new_text) for t, e in found_edits] == [("Change 'time' to 't'", "t"), ("Change 'xj2' to 'xi2'", "xi2")]
    xj2 = next(e for t, e in found_edits if "xj2" in t)
    line = text.split("\n")[xj2.range.start.line]
    assert line[xj2.range.start.character:xj2.range.end.character] == "xj2"  # the name, not its index


def test_a_run_in_chi_infinity_is_a_json_record_without_infinity():
    import json

    from mdl.lsp.lenses import lens_title, run_program

    case = Path(__file__).resolve().parent / "cases" / "faults" / "explosive_linear.mdl"
    record = run_program(case.read_text(), str(case), "p")
    json.dumps(record, allow_nan=False)  # what goes on the wire: NaN and Infinity are not JSON
    assert record["status"] == "incomplete" and record["cost"] is None
    assert lens_title(record).startswith("incomplete: cost nan, final state [1.48676e+40]")
