"""Numerical faults end in their documented termination cause, with the time and state
where they happened, whatever the batch, and with no numpy warning reaching the user.

The cases are files in tests/cases/faults/, each with its expectation on the first line:
``// expect: CAUSE at t = T +- TOL``.  Each is run by ``mdl run`` (exit 3, the cause in
the JSON, the message on stderr) with RuntimeWarning turned into an error, and its mode
is run from a batch of rows on the compiled core, which must end every row alike.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import mdl
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.run_mode import CAUSES, run_mode
from mdl.ui.cli import main

CASES = sorted((Path(__file__).resolve().parent / "cases" / "faults").glob("*.mdl"))
EXPECT = re.compile(r"// expect: (\w+) at t = (\S+) \+- (\S+)")


def expectation(path: Path) -> tuple[str, float, float]:
    m = EXPECT.match(path.read_text().splitlines()[0])
    assert m, f"{path.name}: first line must be '// expect: CAUSE at t = T +- TOL'"
    return m.group(1), float(m.group(2)), float(m.group(3))


def test_every_documented_cause_has_a_case():
    causes = {expectation(p)[0] for p in CASES}
    assert {"nan", "diverged", "singular", "stiff", "time_limit"} <= causes
    assert causes <= set(CAUSES)


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_fault_ends_in_its_cause(path, capsys):
    cause, t, tol = expectation(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a leaking numpy warning fails the test
        code = main(["run", str(path), "--json", "-q"])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Warning" not in err
    assert code == 3, err
    record = json.loads(out)
    assert record["status"] == "incomplete" and record["cause"] == cause
    last = record["segments"][-1]
    assert last["cause"] == cause
    end = last["start_time"] + last["duration"]
    assert abs(end - t) <= tol + 1e-12, f"{cause} at t = {end}, expected {t} +- {tol}"
    assert all(v is None or math.isfinite(v) for v in record["final_state"])  # the last finite state
    assert record["cost"] is None  # chi-infinity: no finite cost (JSON null)
    assert "t = " in err and "chi-infinity" in err


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_a_batch_of_the_fault_ends_every_row_alike(path):
    # The same start 64 times in one batch of the compiled core: every row ends in the
    # case's cause, at the same time to the last bit (rows do not depend on their batch).
    cause, t, tol = expectation(path)
    model = mdl.check(path=path)
    system = CompiledSystem(model)
    cm = system.mode(model.modes[0])
    X = np.repeat(model.system.x0[None, :], 64, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        out = run_mode(cm, X, model.simulate)
    assert {CAUSES[c] for c in out.cause} == {cause}
    assert np.all(np.abs(out.tau - t) <= tol + 1e-12), out.tau[:3]
    assert np.all(out.tau == out.tau[0]) and np.all(out.x == out.x[0])
