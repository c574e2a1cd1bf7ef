"""Run one mode from a batch of states: Lebesgue sampling with interrupt semantics.

This is the hot path of ``run``, ``learn`` and ``robust``: one call advances a whole
batch of (state, mode) pairs.  Continuous modes run on the compiled core
(mdl/sim/core/integrator.py), the one implementation of the event semantics (docs/semantics.md): the
interrupt is looked for from t = 0; one already true at entry ends the mode at once (a
no-op) unless the state lies on the interrupt surface with the flow leaving the set (the
right limit t -> 0+); the event is the first time the interrupt holds, found to
``event_tol``, including crossings that enter and leave the set within one integrator
step; a mode that never fires ends in chi-infinity with its cause.  Discrete modes run on
the same core, step by step (mdl/sim/core/discrete.py).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from ..model.ir import SimSettings
from . import run_straight
from .compile.compiled_system import CompiledMode
from .core import batches
from .core.constants import (
    DEADLINE,
    DIVERGED,
    I_AFFINE,
    I_COST,
    I_DISCRETE,
    I_EDGE,
    I_LIMIT_CAUSE,
    I_N,
    I_NLOCK,
    I_STEPS,
    I_W,
    INTERRUPT,
    MAX_STEPS,
    NAN,
    NOOP,
    R_ATOL,
    R_DIVERGENCE,
    R_EVENT_TOL,
    R_H_AFFINE,
    R_MAX_STEP,
    R_RTOL,
    R_T,
    SINGULAR,
    STEP_LIMIT,
    STIFF,
    TIME_LIMIT,
)

# The causes by their codes in the compiled core (core/constants.py).
CAUSES = ("interrupt", "noop", "time_limit", "diverged", "nan", "step_limit", "singular", "stiff", "deadline")
assert [CAUSES.index(c) for c in CAUSES] == [INTERRUPT, NOOP, TIME_LIMIT, DIVERGED, NAN, STEP_LIMIT, SINGULAR,
                                             STIFF, DEADLINE]


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """Results of running one mode from B states.

    Attributes
    ----------
    x : ndarray, shape (B, n)
        State where the mode ended (for chi-infinity: where it was abandoned).
    tau : ndarray, shape (B,)
        Duration in the mode (model time, or steps for a discrete system).
    cost : ndarray, shape (B,)
        Running cost over the mode plus the per-mode cost; inf for chi-infinity.
    cause : ndarray of int8, shape (B,)
        Index into ``CAUSES``.
    rate : ndarray, shape (B,)
        L_f g, the rate of the interrupt's level function along the flow at the switch
        (transversality; NaN where it does not apply).
    """

    x: np.ndarray
    tau: np.ndarray
    cost: np.ndarray
    cause: np.ndarray
    rate: np.ndarray

    @property
    def finite(self) -> np.ndarray:
        return self.cause <= NOOP

    def row(self, i: int) -> tuple:
        """Row i as plain values: (end state, a copy; duration; cost; cause; rate)."""
        return self.x[i].copy(), float(self.tau[i]), float(self.cost[i]), int(self.cause[i]), float(self.rate[i])


def run_mode(cm: CompiledMode, X0: np.ndarray, sim: SimSettings, budget=None) -> Outcome:
    """Run mode ``cm`` from every row of ``X0`` (B, n) until its interrupt fires.

    ``budget`` (a ``stopping.Budget``, optional) is watched while the mode runs: when it
    says stop (its time limit, Ctrl-C), the rows still running end with ``DEADLINE``.
    """
    X0 = np.asarray(X0, dtype=float)
    if X0.ndim != 2:
        raise ValueError("X0 must have shape (B, n)")
    with np.errstate(all="ignore"):
        if cm.system.model.system.continuous and cm.straight is not None:
            out = run_straight.run(cm.straight, X0, sim.time_limit, sim.divergence)
            rest = out["cause"] != INTERRUPT
            if rest.any():
                # The closed form ends the rows its interrupt ends; how a row ends in
                # chi-infinity (when it is seen to diverge, a tie with the time limit) is
                # the core's rule, written once there.
                again = _run_core(cm, X0[rest], sim, budget)
                for key, values in again.items():
                    out[key][rest] = values
        else:
            out = _run_core(cm, X0, sim, budget)
        fin = out["cause"] <= NOOP
        if cm.system.per_mode is None:  # (+ 0.0, as the sum below would: -0.0 becomes 0.0)
            np.add(out["cost"], 0.0, out=out["cost"], where=fin)
        elif fin.any():
            out["cost"][fin] += cm.system.mode_cost(out["x"][fin]) * cm.system.model.cost.in_mode(out["tau"][fin])
    return Outcome(**out)


def parameters(cm: CompiledMode, sim: SimSettings) -> tuple:
    """What the compiled core takes besides the states: (md, ints, reals, E, MT, eig)."""
    lay = cm.layout
    affine = cm.affine is not None
    if affine:
        flow = cm.affine_flow(sim.time_limit)
        E, MT, h_aff, eig = flow.E, flow.MT, flow.h, flow.driver_eigen()
    else:
        E = MT = np.zeros((1, 1))
        h_aff = 0.0
        eig = (np.zeros(0, complex), np.zeros((0, 0), complex), np.zeros((0, 0), complex), np.zeros(0))
    ints = np.zeros(9, dtype=np.int64)
    ints[I_N], ints[I_W] = lay.n, lay.width
    ints[I_COST] = -1 if lay.cost_col is None else lay.cost_col
    ints[I_NLOCK], ints[I_AFFINE], ints[I_EDGE] = len(lay.lock_cols), affine, cm.edge
    if not cm.system.model.system.continuous:
        # The time limit counts steps; past MAX_STEPS (the integrator's cap too) the mode
        # ends in step_limit instead.
        steps = int(min(sim.time_limit, 2.0**62))
        ints[I_DISCRETE], ints[I_STEPS] = 1, min(steps, MAX_STEPS)
        ints[I_LIMIT_CAUSE] = TIME_LIMIT if steps <= MAX_STEPS else STEP_LIMIT
    reals = np.zeros(7)
    reals[R_MAX_STEP], reals[R_T], reals[R_RTOL], reals[R_ATOL] = sim.max_step, sim.time_limit, sim.rtol, sim.atol
    reals[R_EVENT_TOL], reals[R_DIVERGENCE], reals[R_H_AFFINE] = sim.event_tol, sim.divergence, h_aff
    return cm.native, ints, reals, E, MT, eig


def load_core(modes, sim: SimSettings) -> list[str]:
    """Compile, or load from the cache, the core's entry point of every kind of mode among
    ``modes`` (CompiledModes) now, by a batch of no rows for one mode of each kind; the
    entry points, in order.  What a first run would do, before it is needed (learn/ahead.py)."""
    seen = []
    for cm in modes:
        name = batches.entry_point(parameters(cm, sim)[1])
        if name not in seen:
            seen.append(name)
            _run_core(cm, np.empty((0, cm.system.model.system.n)), sim)
    return seen


def _augmented(cm: CompiledMode, X0: np.ndarray) -> np.ndarray:
    Y0 = np.zeros((X0.shape[0], cm.layout.width))
    Y0[:, : X0.shape[1]] = X0
    return Y0


def _run_core(cm: CompiledMode, X0: np.ndarray, sim: SimSettings, budget=None) -> dict:
    B, n = X0.shape
    args = parameters(cm, sim)
    out_x = np.empty((B, n))
    res = np.zeros((B, 4))
    res[:, 3] = np.nan
    with _Watch(budget) as stop:
        batches.run_batch(*args, _augmented(cm, X0), out_x, res, stop)
    return {"x": out_x, "tau": res[:, 0], "cost": res[:, 1], "cause": res[:, 2].astype(np.int8), "rate": res[:, 3]}


class _Watch:
    """The compiled core's stop flag, set from another thread when ``budget`` says stop."""

    def __init__(self, budget):
        self.budget = budget
        self.stop = np.zeros(1, dtype=np.int64)
        self._done = threading.Event()
        self._thread = None

    def __enter__(self) -> np.ndarray:
        b = self.budget
        if b is None:
            return self.stop
        if b.reason() is not None:
            self.stop[0] = 1
            return self.stop
        self._thread = threading.Thread(target=self._wait, daemon=True)
        self._thread.start()
        return self.stop

    def _wait(self) -> None:
        # The compiled core holds no lock (nogil): this thread looks at the budget every
        # few milliseconds while a mode runs, so a stop is seen within a step.
        while not self._done.wait(0.005):
            if self.budget.reason() is not None:
                self.stop[0] = 1
                return

    def __exit__(self, *exc) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()


def evaluate(cm: CompiledMode, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The compiled functions of a mode at augmented states Y (B, w): the field (B, w),
    the level function g and its rate L_f g (B,) each, whether the interrupt holds (B,),
    and the running cost's conditions (B, locks) as 0/1."""
    Y = np.ascontiguousarray(Y, dtype=float)
    B, w = Y.shape
    F, L = np.empty((B, w)), np.empty((B, 3))
    bits = np.empty((B, max(1, len(cm.layout.lock_cols))))
    with np.errstate(all="ignore"):
        batches.evaluate(cm.native, Y, F, L, bits)
    return F, L[:, 0], L[:, 1], L[:, 2] != 0.0, bits[:, : len(cm.layout.lock_cols)]


def sample_segment(cm: CompiledMode, x: np.ndarray, tau: float, sim: SimSettings, per_step: int = 8,
                   times: bool = False) -> np.ndarray:
    """States along one mode from x, for plots: (K, n), x first.

    A continuous mode is run again by the compiled core from x, recording its state at every
    integrator step and ``per_step`` points inside it, up to where it ended (``tau`` is
    not needed: the run is the same run); a discrete mode is recorded at every step.
    ``times``: a first column of the time since the mode began (steps, when discrete).
    """
    n = x.size
    with np.errstate(all="ignore"):
        if tau <= 0:
            x0 = np.array(x, dtype=float)[None, :]
            return np.column_stack([np.zeros(1), x0]) if times else x0
        args = parameters(cm, sim)
        Y0 = _augmented(cm, np.asarray(x, dtype=float)[None, :])
        size = 4096
        while True:
            rec = np.empty((size, cm.layout.width))
            out_x, res = np.empty((1, n)), np.zeros((1, 4))
            count = batches.run_recorded(*args, Y0, out_x, res, np.zeros(1, dtype=np.int64), rec, per_step)
            if count <= size:
                # Column n is the mode's own clock: the time since it began.
                return np.column_stack([rec[:count, n], rec[:count, :n]]) if times else rec[:count, :n].copy()
            size = int(count)


__all__ = ["CAUSES", "MAX_STEPS", "Outcome", "evaluate", "load_core", "run_mode", "sample_segment"]
