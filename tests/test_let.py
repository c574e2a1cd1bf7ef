"""Named expressions (``let E = ...``): written once, used in laws, interrupts, costs and
other lets, checked for cycles and for what each place may read (mdl/model/typecheck.py)."""

from __future__ import annotations

import pytest

import mdl

PENDULUM = """
problem pendulum
const g = 9.81
system continuous {
  state th = 0.1
  state om = 0
  input torque
  flow th' = om
  flow om' = -g * sin(th) + torque
}
%s
law pump: torque = 2 * sign(om + 1e-9)
law brake: torque = -om
interrupt full: %s < 0.5
interrupt calm: %s < 0.01
modes (pump, full), (brake, calm)
cost { terminal: abs(%s)  running: 0.01 * torque^2 }
learn { horizon: 3 }
"""
ENERGY = "0.5 * om^2 + g * (1 - cos(th))"
GAP = f"2 * g - ({ENERGY})"


def test_a_let_is_the_expression_written_out():
    """The same learned program, cost and machine as the file with the energy written out
    three times: a let is its expression, nothing more."""
    with_lets = mdl.load(PENDULUM % (f"let E = {ENERGY}\nlet gap = 2 * g - E", "gap", "E", "gap"))
    written = mdl.load(PENDULUM % ("", GAP, ENERGY, GAP))
    a, b = with_lets.learn(method="dp"), written.learn(method="dp")
    assert [m.key for m in a.program] == [m.key for m in b.program] and a.cost == b.cost
    assert (a.states, a.distinct) == (b.states, b.distinct)
    run = "(pump, full) (brake, calm)"
    assert with_lets.run(run).to_json() == written.run(run).to_json()


def test_lets_may_use_each_other_in_any_order():
    p = mdl.load(PENDULUM % (f"let gap = 2 * g - E\nlet E = {ENERGY}", "gap", "E", "gap"))
    assert p.run("(pump, full)").status == "ok"


@pytest.mark.parametrize("lets, uses, message, where", [
    ("let a = b + 1\nlet b = a * 2", ("a", "a"), "defined in terms of itself: a cycle of lets", "let b"),
    ("let a = a + 1", ("a", "a"), "defined in terms of itself", "let a"),
    ("let a = torque", ("th", "th"), "'a' reads the input", "law"),
    ("let a = t", ("th", "th"), "'a' reads a clock", "law"),
    ("let a = zz + th", ("th", "th"), "undefined name 'zz'", "let a"),
])
def test_what_a_let_may_not_do_is_an_error_where_it_is_done(lets, uses, message, where):
    text = PENDULUM % (lets, *uses, "th")
    if where == "law":
        text = text.replace("law brake: torque = -om", "law brake: torque = -om + 0 * a")
    d = mdl.diagnose(text, file="lets.mdl")
    assert d.errors and message in d.errors[0].message, [e.message for e in d.errors]
    line = text.split("\n")[d.errors[0].span.line - 1]
    assert (where == "law" and line.startswith("law brake")) or line.startswith(where)


def test_a_let_in_a_family_does_not_see_the_family_index():
    text = (PENDULUM % ("let lim = 0.5 * j", "th", "th", "th")).replace("interrupt full: th < 0.5",
                                                                       "interrupt full[j in 1..2]: th < lim")
    text = text.replace("(pump, full)", "(pump, full[1..2])")
    d = mdl.diagnose(text, file="lets.mdl")
    assert d.errors and "undefined name 'j'" in d.errors[0].message


def test_a_let_formats_and_parses_back():
    text = f"let E = {ENERGY}\n"
    module = mdl.parse(text)
    assert mdl.format(module) == text and mdl.parse(mdl.format(module)) == module


def test_a_let_is_a_name_like_the_others():
    for bad, message in (("let sin = 1", "built-in"), ("let g = 1", "already defined"), ("let in = 1", "")):
        d = mdl.diagnose(PENDULUM % (bad, "th", "th", "th"), file="lets.mdl")
        assert d.errors and message in d.errors[0].message


def test_the_editor_knows_a_let():
    """Hover shows the let as written; rename changes it everywhere; `let` is a keyword
    to the server's tokens and a name the server will not take."""
    pytest.importorskip("lsprotocol")
    from lsprotocol import types

    from mdl.lsp import navigate
    from mdl.lsp.analysis import analyse

    text = PENDULUM % (f"let E = {ENERGY}\nlet gap = 2 * g - E", "gap", "E", "gap")
    a = analyse(text, "/tmp/lets.mdl", "file:///tmp/lets.mdl", "utf-16", 1)
    assert not a.diagnosis.errors
    lines = text.split("\n")
    row = lines.index("let gap = 2 * g - E")
    hover = navigate.hover(a, types.Position(row, len(lines[row]) - 1))
    assert f"let E = {ENERGY}" in hover.contents.value
    edit = navigate.rename(a, types.Position(row, len(lines[row]) - 1), "energy")
    changes = next(iter(edit.changes.values()))
    assert len(changes) == 3  # the let, its use in gap, the interrupt
    with pytest.raises(mdl.UsageError):
        navigate.rename(a, types.Position(row, len(lines[row]) - 1), "let")


def test_names_being_defined_are_not_suggested():
    """`const gain = gainn` does not mean gain itself, nor `let E2 = E3` E2; a constant
    that reads a let is told what the let is."""
    for stmt, bad in (("const gain = gainn", "gain"), ("let E2 = E3", "E2")):
        d = mdl.diagnose(PENDULUM % (stmt, "th", "th", "th"), file="lets.mdl")
        assert d.errors and f"did you mean '{bad}'" not in d.errors[0].message
    d = mdl.diagnose(PENDULUM % ("let E = th\nconst F = E", "th", "th", "th"), file="lets.mdl")
    assert "'E' is a named expression (let) and cannot be used in a constant" in d.errors[0].message
