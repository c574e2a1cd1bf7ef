"""``mdl.interact``: sliders over constants, driven without a browser (the widgets' own
observers fire on a value set in code, as on a slider moved in a notebook).

Each change must give exactly what a fresh load of the edited text gives, and compile
nothing: the machine code of the problem's structure is reused (counted at LLVM's
compile call).
"""

from __future__ import annotations

from pathlib import Path

import pytest

import mdl
from mdl.base.errors import UsageError
from mdl.sim.compile import native
from mdl.widgets import with_constants

ROOT = Path(__file__).resolve().parent.parent
PATH = ROOT / "programs" / "planar.mdl"
PLANAR = PATH.read_text()


def edited(**values) -> mdl.Problem:
    text = PLANAR
    for name, old in (("M", "1"), ("delta", "0.75")):
        if name in values:
            text = text.replace(f"const {name} = {old}\n", f"const {name} = {values[name]}\n")
    return mdl.load(text, file=str(PATH))


@pytest.fixture
def compiles(monkeypatch):
    """How many LLVM modules are compiled from here on."""
    count = [0]
    real = native.llvm.create_mcjit_compiler

    def counted(*args, **kwargs):
        count[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(native.llvm, "create_mcjit_compiler", counted)
    return count


def test_with_constants_edits_the_text_and_nothing_else():
    p = mdl.load(PATH)
    q = with_constants(p, M=1.5, delta=0.5)
    assert float(q.model.consts["M"]) == 1.5 and float(q.model.consts["delta"]) == 0.5
    assert q.model.module.source == PLANAR.replace("const M = 1\n", "const M = 1.5\n") \
        .replace("const delta = 0.75\n", "const delta = 0.5\n")
    assert q.learn(method="dp").cost == edited(M=1.5, delta=0.5).learn(method="dp").cost


@pytest.mark.parametrize("values, message", [
    ({"N": 2.0}, "no constant 'N' in"),
    ({"M": float("nan")}, "constant 'M' is set to a finite number"),
    ({"M": "2"}, "constant 'M' is set to a finite number"),
])
def test_with_constants_refuses(values, message):
    with pytest.raises(UsageError, match=message):
        with_constants(mdl.load(PATH), **values)


def test_only_numbers_of_the_main_file(tmp_path):
    with pytest.raises(UsageError, match="'goal' is not a number"):
        with_constants(mdl.load(ROOT / "programs" / "unicycle.mdl"), goal=1.0)
    best = tmp_path / "best.mdl"
    best.write_text(f'include "{PATH}"\nprogram best = (k2, xi2[3])\n')
    with pytest.raises(UsageError, match="no constant 'M' in .*best.mdl .it is declared in an included file"):
        with_constants(mdl.load(best), M=2.0)


@pytest.mark.slow
def test_a_slider_relearns_without_compiling(compiles):
    p = mdl.load(PATH)
    view = mdl.interact(p, M=(0.5, 2.0), delta=(0.5, 0.95), method="dp")
    assert view.result.cost == 0.49498959636580664 and view.result.optimal
    assert set(view.sliders) == {"M", "delta"} and view.sliders["M"].value == 1.0
    first = compiles[0]  # the first learn compiles the structure once, unless it was already
    view.set(M=1.5)
    assert compiles[0] == first  # the edit compiled nothing
    assert float(view.problem.model.consts["M"]) == 1.5
    assert view.result.to_json() == edited(M=1.5).learn(method="dp").to_json()
    assert "M = 1.5, delta = 0.75: cost 1.011032262" in view.status.value
    view.sliders["delta"].value = 0.6  # as a reader's drag ends
    assert view.result.cost == edited(M=1.5, delta=0.6).learn(method="dp").cost
    assert compiles[0] == first


@pytest.mark.slow
def test_a_slider_reruns_a_program():
    p = mdl.load(PATH)
    view = mdl.interact(p, action="run", program="(k2, xi2[3]) (k1, xi1[3])", M=(1, 3))
    assert type(view.sliders["M"]).__name__ == "IntSlider"  # whole bounds, a whole value
    view.set(M=2)
    assert view.result.to_json() == edited(M=2).run("(k2, xi2[3]) (k1, xi1[3])").to_json()
    assert view.widget.children[0].children == tuple(view.sliders.values())


@pytest.mark.slow
def test_a_value_the_problem_cannot_take_is_said_and_the_last_result_kept():
    text = PLANAR.replace("const M = 1\n", "const M = 1\nconst K = 5\n").replace(
        "interrupt xi1[j in 1..5]", "interrupt xi1[j in 1..K]")
    p = mdl.load(text, file=str(PATH))
    view = mdl.interact(p, K=(1, 5), method="dp")
    shown = view.result
    view.set(K=4)  # (k1, xi1[5]) of the modes is no longer declared
    assert view.result is shown and view.error.startswith(f"{PATH}:23:16: error: index 5 is out of range 1..4")
    assert "^" in view.error and "error" in view.status.value
    view.set(K=5)
    assert view.error is None and view.result.cost == shown.cost


@pytest.mark.parametrize("options, message", [
    ({"Q": (0, 1)}, "no constant 'Q'"),
    ({"M": (2, 1)}, "low < high"),
    ({"M": 3}, "low < high"),
    ({}, "name the constants"),
    ({"action": "fly", "M": (0, 1)}, "'learn' or 'run'"),
])
def test_bad_calls(options, message):
    with pytest.raises(UsageError, match=message):
        mdl.interact(mdl.load(PATH), **options)
