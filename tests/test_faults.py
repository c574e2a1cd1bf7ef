"""Numerical faults end in their documented termination cause, with the time and state
where they happened, on both backends, and with no numpy warning reaching the user.

The cases are files in tests/cases/faults/, each with its expectation on the first line:
``// expect: CAUSE at t = T +- TOL``.  Each is run by ``mdl run`` (exit 3, the cause in
the JSON, the message on stderr) with RuntimeWarning turned into an error, and its mode
is run from a batch of rows on the compiled kernels, which must agree.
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
from mdl.ui.cli import main
from mdl.model.ir import SimSettings
from mdl.sim.simulator import CAUSES, run_mode
from mdl.sim.system import CompiledSystem

CASES = sorted((Path(__file__).resolve().parent / "cases" / "faults").glob("*.mdl"))
EXPECT = re.compile(r"// expect: (\w+) at t = (\S+) \+- (\S+)")


def expectation(path: Path) -> tuple[str, float, float]:
    m = EXPECT.match(path.read_text().splitlines()[0])
    assert m, f"{path.name}: first line must be '// expect: CAUSE at t = T +- TOL'"
    return m.group(1), float(m.group(2)), float(m.group(3))


def test_every_documented_cause_has_a_case():
    causes = {expectation(p)[0] for p in CASES}
    assert {"nan", "diverged", "singular", "stiff", "time_limit"} <= causes
    assert len(COMPILED) == 4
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


# The compiled backend on the Runge-Kutta cases of each kind (one kernel compile each):
# the NaN edge found by shrinking, a singularity, stiffness, divergence.
COMPILED = [p for p in CASES if p.stem in ("sqrt_of_negative", "division_by_zero_in_flow", "stiff",
                                           "explosive_nonlinear")]


@pytest.mark.parametrize("path", COMPILED, ids=[p.stem for p in COMPILED])
def test_both_backends_agree_on_the_fault(path):
    cause, t, tol = expectation(path)
    model = mdl.check(path=path)
    system = CompiledSystem(model)
    cm = system.mode(model.modes[0])
    X = np.repeat(model.system.x0[None, :], 64, axis=0)
    outs = {}
    for backend in ("numpy", "numba"):
        sim = SimSettings(**{**model.simulate.__dict__, "backend": backend})
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            outs[backend] = run_mode(cm, X, sim)
    for backend, out in outs.items():
        assert {CAUSES[c] for c in out.cause} == {cause}, backend
        assert np.all(np.abs(out.tau - t) <= tol + 1e-12), (backend, out.tau[:3])
    # Within the case's tolerance: the stiff case stops after a count of steps, and the two
    # backends' steps differ in the last bits.
    assert np.all(np.abs(outs["numba"].tau - outs["numpy"].tau) <= max(tol, 1e-9))
