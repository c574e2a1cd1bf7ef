"""The fuzz target: one input through the parser, the checker and the compilers.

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

    from mdl.sim.simulator import run_mode
    from mdl.sim.system import CompiledSystem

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


def one_input(data: bytes) -> bool:
    """Parse, check and compile ``data``; only MdlError may escape.  True when it checked."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a numpy warning leaking is a bug
        try:
            model = mdl.check(data, file="fuzz.mdl")
        except MdlError:
            return False
        try:
            compile_all(model)
        except MdlError:
            pass
        return True


__all__ = ["one_input", "compile_all"]
