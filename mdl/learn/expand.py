"""The expansion of a batch of states by every mode, here or in worker processes.

``expand_chunk`` is a pure function of its batch: it touches no shared state, so batches
can be farmed out to processes of this machine (``Processes``) or to a cluster
(``cluster.RayFarm``), and the results are the same bits wherever they ran.
"""

from __future__ import annotations

import functools
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..base.stopping import Budget, Stopped
from ..model.ir import Model, SimSettings
from ..sim.compile.compiled_system import CompiledSystem
from ..sim.core import threads
from ..sim.run_mode import DEADLINE, run_mode


@dataclass(frozen=True)
class Expansion:
    """Results of one expanded chunk: arrays of shape (F, A[, n])."""

    x: np.ndarray
    tau: np.ndarray
    cost: np.ndarray
    cause: np.ndarray
    rate: np.ndarray


def pair_bytes(n: int) -> int:
    """The memory one (state, mode) pair of a batch takes while it is expanded and merged:
    its end state and columns here, its cell, slot and id in the merge (cells.py)."""
    return (8 * n + 25) + (8 * n + 13)


def expand_chunk(system, X: np.ndarray, modes: tuple[int, ...], sim: SimSettings, budget: Budget | None = None
                 ) -> Expansion:
    """Run every mode in ``modes`` from every row of X (F, n): a pure function of its inputs.

    It touches no shared state, so chunks can be farmed out to other processes.
    ``system`` is a ``CompiledSystem``, or a machine built on one (learn/product.py's,
    whose ``expand`` runs its components through this function).  ``budget`` is looked
    at before each mode (a mode's first run compiles and prepares it, and 10^4 modes of
    one state took half a minute) and watched inside the modes (a chunk of modes that run
    to a limit of 10^5 steps can take minutes): when it runs out, ``Stopped`` is raised
    and the chunk's results are dropped.
    """
    if not isinstance(system, CompiledSystem):
        return system.expand(X, modes, sim, budget)
    F, n = X.shape
    A = len(modes)
    out_x = np.empty((F, A, n))
    tau, cost, rate = np.empty((F, A)), np.empty((F, A)), np.empty((F, A))
    cause = np.empty((F, A), dtype=np.int8)
    for j, a in enumerate(modes):
        if budget is not None:
            budget.check()
        o = run_mode(system.modes[a], X, sim, budget)
        if budget is not None and (o.cause == DEADLINE).any():
            budget.check()  # the core was stopped because the budget says stop: Stopped
        out_x[:, j], tau[:, j], cost[:, j], cause[:, j], rate[:, j] = o.x, o.tau, o.cost, o.cause, o.rate
    return Expansion(out_x, tau, cost, cause, rate)


# The system a worker process expands with, built by _start_worker in each worker.
_WORKER: dict = {}


def _start_worker(model: Model, sim: SimSettings, build) -> None:
    """A worker process: the model compiled again here (milliseconds; the core comes from
    its object files) by ``build`` (a function of the model, picklable by name), one thread
    for the core (the processes share the cores), and Ctrl-C left to the parent, which
    stops the work between chunks."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threads.set_threads(1)
    _WORKER.update(system=build(model), modes=tuple(range(len(model.modes))), sim=sim)


def _expand_in_worker(X: np.ndarray, limit: tuple | None = None) -> Expansion | None:
    """A part of a chunk; None when the parent's time limit (``limit``: its seconds and
    start, on the machine's monotonic clock) ran out inside it."""
    budget = None if limit is None else Budget(*limit)
    try:
        return expand_chunk(_WORKER["system"], X, _WORKER["modes"], _WORKER["sim"], budget)
    except Stopped:
        return None


class Processes:
    """Worker processes of this machine, with the interface of ``cluster.RayFarm``."""

    def __init__(self, workers: int, model: Model, sim: SimSettings, build=CompiledSystem):
        self._pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_start_worker, initargs=(model, sim, build))

    def expand(self, parts: list[np.ndarray], budget: Budget | None = None):
        """The parts' expansions in order; None for a part the budget's time limit stopped."""
        limit = None if budget is None or budget.seconds is None else (budget.seconds, budget.start)
        return self._pool.map(functools.partial(_expand_in_worker, limit=limit), parts)

    def close(self) -> None:
        self._pool.shutdown(cancel_futures=True)


__all__ = ["Expansion", "Processes", "expand_chunk", "pair_bytes"]
