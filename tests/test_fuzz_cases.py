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


# ---- the generators of fuzz/generate.py ----------------------------------------------------
from generate import GENERATORS  # noqa: E402
from target import Disagree, agree  # noqa: E402

# The two generators of many-statement inputs take seconds each: the full suite runs them.
_HEAVY = ("huge_shapes", "include_graph")


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in _HEAVY else n for n in GENERATORS])
def test_generated_inputs_are_handled_and_reach_their_limits(name, tmp_path, monkeypatch):
    import numpy as np

    import mdl

    monkeypatch.chdir(tmp_path)  # include graphs are written here
    rng = np.random.default_rng(7)
    messages = []
    for _ in range(24):
        data = GENERATORS[name](rng)
        one_input(data, compare=True)
        try:
            mdl.check(data, file="fuzz.mdl")
            messages.append("ok")
        except mdl.MdlError as err:
            messages.append(err.message)
    # Each generator makes inputs that check and inputs that its class of limit refuses.
    assert "ok" in messages or name == "include_graph"
    wanted = {"include_graph": ("statements", "include cycle", "can only include", "cannot read"),
              "huge_shapes": ("limit", "more than"), "edge_model": ("no finite value", "ok")}[name]
    assert any(w in m for m in messages for w in wanted), messages


def test_the_agreement_check_finds_a_planted_difference(monkeypatch):
    import numpy as np

    import mdl
    import mdl.sim.run_mode as simulator

    text = ("system continuous {\n  state x = [0.5, -0.25]\n  input u[2]\n  flow x' = u\n}\n"
            "law k: u = [x[1] * x[2], 1]\ninterrupt i: x[1] > 1\nmodes (k, i)\n")
    model = mdl.check(text, file="gen.mdl")
    agree(model)  # the two forms agree
    real = simulator.evaluate

    def off_by_one_ulp(cm, Y):
        F, *rest = real(cm, Y)
        return (np.where(np.isfinite(F), np.nextafter(F, np.inf), F), *rest)

    monkeypatch.setattr(simulator, "evaluate", off_by_one_ulp)
    agree(model)  # one ulp is within the tolerance
    monkeypatch.setattr(simulator, "evaluate", lambda cm, Y: (real(cm, Y)[0] * (1 + 1e-6), *real(cm, Y)[1:]))
    with pytest.raises(Disagree):
        agree(model)
