"""The language server's answers on text alone (mdl/lsp/analysis.py, navigate.py, complete.py, ...),
and its tables against the tables they describe."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("lsprotocol")

from lsprotocol import types  # noqa: E402

from mdl.base.errors import Span  # noqa: E402
from mdl.lsp import analysis, complete, edits, lenses, navigate  # noqa: E402
from mdl.lsp.convert import to_column, to_range  # noqa: E402
from mdl.lsp.hover import FUNCTION_DOCS, setting_doc  # noqa: E402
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


@pytest.mark.slow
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
    assert [(t, e.new_text) for t, e in found_edits] == [("Change 'time' to 't'", "t"),
                                                          ("Change 'xj2' to 'xi2'", "xi2")]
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


def test_a_newer_version_cancels_the_analysis_of_an_older_one(monkeypatch):
    """The analysis thread (mdl/lsp/worker.py): a version submitted while an older one of the
    same document is analysed stops that analysis (it never finishes), and whoever waited
    for the old version gets the new one; only the newest is published."""
    import threading
    import time

    from mdl.lsp import worker

    started, finished = threading.Event(), []

    def slow(text, file, uri=None, encoding=None, version=None, seconds=None):
        if version == 1:
            started.set()
            for _ in range(10**9):  # Python code, as the parser's: a cancel lands between bytecodes
                if len(finished) > 10**9:
                    break
            finished.append(version)
        return analysis.analyse(text, file, uri, version=version)

    published = []
    monkeypatch.setattr(worker, "analyse", slow)
    a = worker.Analyser(published.append)
    first = a.submit("file:///d.mdl", "/d.mdl", "const A = 1\n", 1, "utf-16")
    assert started.wait(60)
    second = a.submit("file:///d.mdl", "/d.mdl", "const B = 2\n", 2, "utf-16")
    assert first.result(60).version == 2 and second.result(60).version == 2
    time.sleep(0.2)
    assert finished == [] and [p.version for p in published] == [2]
    burst = [a.submit("file:///e.mdl", "/e.mdl", f"const A = {k}\n", k, "utf-16") for k in range(3, 40)]
    assert {f.result(60).version for f in burst} <= {3, 39} and burst[-1].result().version == 39
    time.sleep(0.2)
    assert [p.version for p in published][-1] == 39 and len(published) <= 3


def test_codes_and_the_note_when_checking_stops():
    from mdl import diagnose
    from mdl.model.diagnose import MAX_ROUNDS

    system = "system continuous {\n  state x = [1, 1]\n  input u[2]\n  flow x' = u\n}\nlaw k: u = x\n"
    text = system + "interrupt i: x[1] < 0\nmodes (k, i)\n" + "".join(f"law b{j}: u = zz{j}\n" for j in range(70))
    found = diagnose(text, file="/nonexistent/many.mdl")
    assert sum(d.severity == "error" for d in found.diagnostics) == MAX_ROUNDS
    note = found.warnings[-1]
    assert note.code == "stopped" and note.render() == (
        f"/nonexistent/many.mdl: warning: checking stopped after {MAX_ROUNDS} errors (at most {MAX_ROUNDS} per "
        "file): more may follow; fix these and check again")
    assert {d.code for d in found.errors} == {"undefined"}
    assert diagnose("const A = \n").diagnostics[0].code == "syntax"
    assert [d.code for d in diagnose(system + "interrupt i: x[1] < 0\nmodes (k, i)\n").diagnostics] == ["no-cost"]


def test_semantic_tokens_of_a_version_behind_keep_the_unchanged_lines():
    from mdl.lsp import tokens

    text = (PROGRAMS / "planar.mdl").read_text()
    a = analysis.analyse(text, str(PROGRAMS / "planar.mdl"))
    now = tokens.tokens(a)
    assert tokens.tokens(a, text.replace("horizon: 5", "horizon: 4")) == now
    inserted = tokens.tokens(a, "const Z = 1\n" + text)
    assert inserted[:20] == [0, 0, 5, 0, 0, 0, 6, 1, 5, 3, 0, 2, 1, 12, 0, 0, 2, 1, 9, 0]  # const Z = 1
    assert inserted[20:] == [now[0] + 1] + now[1:]  # the rest as it was, a line down
    assert tokens.line_map(["a", "b", "c"], ["a", "x", "y", "c"]) == {0: 0, 3: 2}


_WARM_UP = """
import sys
from mdl.lsp import lenses
from mdl.sim.core import batches
text = open(sys.argv[1]).read()
lenses.warm_up("system {", "broken.mdl", lambda: None, lambda: None)  # errors: nothing to warm
lenses.warm_up(text, sys.argv[1], lambda: None, lambda: None)
print(" ".join(batches.loaded()))
"""


@pytest.mark.slow  # a fresh process each
@pytest.mark.parametrize("name, entry", [("maze", "run_discrete"), ("unicycle", "run_dop853")])
def test_a_lens_warms_up_the_core_of_its_documents_own_kind_of_modes(name, entry):
    # The core has an entry point per kind of mode, each compiled (or loaded) on first use:
    # the warm-up before a lens's budget takes the document's own kind and no other (the
    # geometry helpers a document's obstacles need come with it: the maze's grid).
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _WARM_UP, str(PROGRAMS / f"{name}.mdl")], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert [n for n in out.stdout.split() if n.startswith("run_")] == [entry]
