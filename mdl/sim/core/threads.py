"""The rows of a large batch on the threads of this process.

The core's entry points (``entries.run_affine``, ``run_dop853``, ``run_discrete``, C functions
called through ctypes) release the GIL, so threads of this process run their chunks of rows
side by side (numba's parallel loop would need an entry point of its own for each, and each
entry point compiles its kind's whole core into itself: seconds more once per installation,
and numba's threading layer loaded at start-up). A batch is cut into chunks of consecutive
rows (a few per thread, so that slow rows, a Runge-Kutta run to the time limit, do not hold
the others up), and the calling thread works through them with the pool's threads. Rows are
independent, so the results are the same bits however the batch is cut and whichever thread
runs a chunk.

The number of threads is numba's (``NUMBA_NUM_THREADS``, else one per core, as
base/numba_env.num_threads reads it without importing numba); worker
processes, which share the cores with each other, set one (``set_threads``).
"""

from __future__ import annotations

import os
import threading

from ...base import numba_env

CHUNKS_PER_THREAD = 4

_threads = numba_env.num_threads()


def set_threads(n: int) -> None:
    """Run batches on ``n`` threads from now on (the caller's and n - 1 others)."""
    global _threads
    _threads = max(1, int(n))


class _Batch:
    """The chunks of one batch not started, the first error of one, the number of the
    pool's threads that may still join it, and how many of them are inside a chunk."""

    def __init__(self, jobs: list, seats: int):
        self.jobs = jobs[::-1]  # popped from the end: in order
        self.error: BaseException | None = None
        self.seats = seats
        self.running = 0


class _Pool:
    """Threads that take chunks of the current batch until none is left.

    An error in a chunk (or Ctrl-C on the calling thread) starts no more of them; the
    caller of ``run`` always waits for the chunks running on other threads, because they
    write into arrays the caller holds, before it raises. Only the main thread sees
    Ctrl-C, so the helpers' counts cannot be cut short."""

    def __init__(self):
        self._lock = threading.Condition()
        self._batch: _Batch | None = None
        self._helpers = 0

    def _hire(self, n: int) -> None:
        while self._helpers < n:
            threading.Thread(target=self._serve, name=f"mdl-rows-{self._helpers}", daemon=True).start()
            self._helpers += 1

    def _serve(self) -> None:
        while True:
            with self._lock:
                while self._batch is None or not self._batch.jobs or not self._batch.seats:
                    self._lock.wait()
                batch = self._batch
                batch.seats -= 1
            self._work(batch, helper=True)

    def _work(self, batch: _Batch, helper: bool) -> None:
        while True:
            with self._lock:
                if not batch.jobs:
                    return
                job = batch.jobs.pop()
                batch.running += helper
            try:
                job()
            except BaseException as err:  # noqa: BLE001 - given to the caller of run
                with self._lock:
                    batch.error = batch.error or err
                    batch.jobs.clear()  # no chunk starts after an error
            finally:
                if helper:
                    with self._lock:
                        batch.running -= 1
                        self._lock.notify_all()

    def run(self, jobs: list, helpers: int) -> None:
        """Every job of ``jobs`` (callables), on this thread and ``helpers`` others;
        returns when all have finished, raising the first error of one."""
        self._hire(helpers)
        batch = _Batch(jobs, helpers)
        with self._lock:
            self._batch = batch
            self._lock.notify_all()
        stop = None
        try:
            self._work(batch, helper=False)
        except BaseException as err:  # noqa: BLE001 -- Ctrl-C between chunks on this thread, re-raised below
            stop = err
        while True:  # the chunks running on the other threads finish first
            try:
                with self._lock:
                    if stop is not None:
                        batch.jobs.clear()
                    while batch.jobs or batch.running:
                        self._lock.wait()
                    if self._batch is batch:
                        self._batch = None
                break
            except BaseException as err:  # noqa: BLE001 -- Ctrl-C while waiting: noted, re-raised below
                stop = stop or err
        if stop is not None:
            raise stop
        if batch.error is not None:
            raise batch.error


_POOL = _Pool()
_RUN = threading.Lock()  # one batch at a time on the pool (another thread's waits its turn)


def _after_fork() -> None:
    """A forked child has none of the pool's threads (only the forking one): a new pool,
    which hires its own, instead of one that would wait for threads that are not there."""
    global _POOL, _RUN
    _POOL, _RUN = _Pool(), threading.Lock()


os.register_at_fork(after_in_child=_after_fork)


def run_chunks(run, rows: int) -> None:
    """``run(first, end)`` over consecutive chunks of ``rows`` rows, on the threads."""
    n = min(_threads, rows)
    if n <= 1:
        run(0, rows)
        return
    chunks = min(rows, n * CHUNKS_PER_THREAD)
    jobs = [(lambda a=c * rows // chunks, b=(c + 1) * rows // chunks: run(a, b)) for c in range(chunks)]
    with _RUN:
        _POOL.run(jobs, n - 1)


__all__ = ["run_chunks", "set_threads"]
