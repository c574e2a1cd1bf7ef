"""The fuzz target: one input through the parser, the checker (one error, and all of them
with ``mdl.diagnose``) and the compilers.

``one_input(data)`` must return normally or raise ``MdlError``; anything else is a bug.
The compiled stage is exercised for real: the numpy closures of every mode (field,
guard, margin, rate, costs) are evaluated on a few states, with warnings as errors so a
leaking numpy warning is a failure too, and the model's tapes are compiled to machine code
(milliseconds) and its first modes run on the compiled core from those states for a short
time (a crash there would end the fuzzer: that is a finding too).

Used by ``fuzz/run.py`` (the mutation driver, and atheris when it is installed).
"""

from __future__ import annotations

import warnings

import numpy as np

import mdl
from mdl.base.errors import MdlError

STATES = np.array([[0.0], [1.0], [-2.5], [1e6], [-1e-9]])


def _states(n: int) -> np.ndarray:
    return np.repeat(STATES, n, axis=1)[:, :n] * (1 + np.arange(n) * 0.25)


def compile_all(model) -> None:
    """Build and evaluate every compiled callable of the model on a few states."""
    import dataclasses

    from mdl.sim.compile.compiled_system import CompiledSystem
    from mdl.sim.run_mode import run_mode

    system = CompiledSystem(model)
    X = _states(model.system.n)
    system.terminal_cost(X)
    system.mode_cost(X)
    system.at_goal(X)
    if not model.system.continuous:
        return
    for cm in system.modes:
        Y = np.zeros((X.shape[0], cm.layout.width))
        Y[:, : model.system.n] = X
        with np.errstate(all="ignore"):
            cm.field(Y)
            cm.holds(Y)
            cm.level(Y)
            cm.level_rate(Y)
    system.compile_native()
    short = dataclasses.replace(model.simulate, time_limit=min(model.simulate.time_limit, 0.01))
    for cm in system.modes[:8]:
        run_mode(cm, X, short)


EDGES = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 2.0**63, -(2.0**63), 1e300, -1e300, 5e-324,
                  1e-310, -2.5, 3.0])


class Disagree(AssertionError):
    """The numpy closures and the compiled tapes give different values for one field."""


def agree(model) -> None:
    """The field of every mode, by the numpy closures and by the compiled tapes, on every
    pair of edge values of (x[1], x[2]): the same NaNs, the same infinities, the same
    finite values to 1e-9 (the generated expressions have no sums whose order could differ).
    """
    from mdl.sim.compile.compiled_system import CompiledSystem
    from mdl.sim.run_mode import evaluate

    if not model.system.continuous or model.system.n < 2:
        return
    a, b = np.meshgrid(EDGES, EDGES, indexing="ij")
    for cm in CompiledSystem(model).modes:
        Y = np.zeros((a.size, cm.layout.width))
        Y[:, 0], Y[:, 1] = a.ravel(), b.ravel()
        with np.errstate(all="ignore"):
            want = np.real(cm.field(Y))
            got = evaluate(cm, Y)[0]
            same = (np.isnan(got) & np.isnan(want)) | (got == want) | np.isclose(got, want, rtol=1e-9, atol=1e-300)
        if not same.all():
            row, col = map(int, np.argwhere(~same)[0])
            raise Disagree(f"mode {cm.mode.key}, component {col + 1} at x = {Y[row, :2].tolist()}: "
                           f"numpy {want[row, col]!r}, compiled {got[row, col]!r}")


def one_input(data: bytes, compare: bool = False) -> bool:
    """Parse, check and compile ``data``; only MdlError may escape.  True when it checked.

    ``compare``: also check that both forms of every field agree on edge values (for the
    generated models of fuzz/generate.py, whose operations the generator chose).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a numpy warning leaking is a bug
        found = mdl.diagnose(data, file="fuzz.mdl")  # every error in one pass: raises nothing
        try:
            model = mdl.check(data, file="fuzz.mdl")
        except MdlError as err:
            if not found.errors:
                raise Disagree(f"mdl.check raises ({err.message}) where mdl.diagnose finds no error") from None
            return False
        try:
            compile_all(model)
            if compare:
                agree(model)
        except MdlError:
            pass
        return True


__all__ = ["Disagree", "agree", "compile_all", "one_input"]
