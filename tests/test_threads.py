"""The rows of a batch on several threads (mdl/sim/core/threads.py): every row once, the same
bits however many threads, errors and stops given to the caller, the pool usable after."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

import mdl
from mdl.sim.compile.compiled_system import CompiledSystem
from mdl.sim.core import threads
from mdl.sim.run_mode import run_mode

PROGRAMS = Path(__file__).resolve().parent.parent / "programs"


@pytest.fixture
def on(monkeypatch):
    """Set the number of threads for one test."""
    return lambda n: monkeypatch.setattr(threads, "_threads", n)


def _calls(rows: int, seconds: float = 0.0) -> list[tuple[int, int, str]]:
    seen, lock = [], threading.Lock()

    def run(a, b):
        time.sleep(seconds)  # as the core, without the GIL
        with lock:
            seen.append((a, b, threading.current_thread().name))

    threads.run_chunks(run, rows)
    return seen


@pytest.mark.parametrize("n", [1, 2, 3, 8])
@pytest.mark.parametrize("rows", [1, 5, 64, 1001])
def test_every_row_is_run_once_in_chunks_of_consecutive_rows(on, n, rows):
    on(n)
    seen = _calls(rows)
    spans = sorted((a, b) for a, b, _ in seen)
    assert spans[0][0] == 0 and spans[-1][1] == rows
    assert all(b0 == a1 for (_, b0), (a1, _) in zip(spans, spans[1:]))  # no gap, no overlap
    assert all(a < b for a, b in spans)
    assert len(spans) == min(rows, n * threads.CHUNKS_PER_THREAD) if n > 1 else len(spans) == 1


def test_the_calling_thread_works_with_the_others(on):
    on(2)
    names = {name for _, _, name in _calls(4000, 0.01)}
    assert threading.current_thread().name in names and len(names) == 2


@pytest.mark.parametrize("error", [ValueError("a chunk failed"), KeyboardInterrupt()])
def test_an_error_or_a_stop_in_a_chunk_reaches_the_caller_and_the_pool_goes_on(on, error):
    on(3)

    def run(a, b):
        if a == 0:
            raise error

    with pytest.raises(type(error)):
        threads.run_chunks(run, 100)
    spans = sorted((a, b) for a, b, _ in _calls(100))  # the next batch: whole
    assert spans[0][0] == 0 and spans[-1][1] == 100 and len(spans) == 3 * threads.CHUNKS_PER_THREAD


@pytest.mark.parametrize("name", ["planar", "unicycle"])
def test_a_batch_gives_the_same_bits_on_one_thread_and_on_several(on, name):
    model = mdl.check(path=PROGRAMS / f"{name}.mdl")
    system = CompiledSystem(model)
    rng = np.random.default_rng(7)
    X0 = model.system.x0 + rng.uniform(-2.0, 2.0, size=(3000 if name == "planar" else 600, model.system.n))
    for cm in system.modes[:3]:
        results = []
        for n in (1, 2, 5):
            on(n)
            results.append(run_mode(cm, X0, model.simulate))
        for other in results[1:]:
            for field in ("x", "tau", "cost", "cause", "rate"):
                np.testing.assert_array_equal(getattr(results[0], field), getattr(other, field),
                                              err_msg=f"{cm.mode.key}: {field}")


def test_fewer_threads_after_more_use_only_that_many(on):
    on(6)
    _calls(600, 0.002)
    on(2)
    assert len({name for _, _, name in _calls(4000, 0.01)}) == 2


def test_a_forked_child_runs_batches_on_threads_of_its_own(on):
    import multiprocessing

    on(2)
    _calls(400, 0.001)  # the parent's pool has its helper
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as child:
        calls = child.apply_async(_calls, (400, 0.01)).get(timeout=60)
    spans = sorted((a, b) for a, b, _ in calls)
    assert spans[0][0] == 0 and spans[-1][1] == 400 and len(spans) == 2 * threads.CHUNKS_PER_THREAD
    assert len({name for _, _, name in calls}) == 2  # not the parent's helper, which the child has not


def test_an_error_starts_no_more_chunks(on):
    on(2)
    started = []

    def run(a, b):
        started.append(a)
        time.sleep(0.005)
        if a == 0:
            raise ValueError("the first chunk failed")

    with pytest.raises(ValueError):
        threads.run_chunks(run, 800)
    assert len(started) <= 3  # the failing chunk, the helper's, perhaps one it began meanwhile


def test_ctrl_c_stops_the_batch_and_waits_for_the_chunks_running_elsewhere(on):
    import _thread
    import signal

    on(2)
    running, most, finished = [0], [0], []
    lock = threading.Lock()
    pressed, stopped = threading.Event(), threading.Event()

    def run(a, b):
        with lock:
            running[0] += 1
            most[0] = max(most[0], running[0])
        try:
            # Each chunk lasts until Ctrl-C is pressed (the caller's own chunk is interrupted
            # there; the core's ends a little after), so that the batch cannot end before the
            # press however slowly a busy machine runs the presser (a batch of fixed length
            # ended unstopped in three of seven full runs on two workers, all from fresh
            # clones).
            pressed.wait(30)
            time.sleep(0.05)
        finally:
            with lock:
                running[0] -= 1
                finished.append(a)

    def press():  # Ctrl-C as the stop's watchdog gives it, again until the batch has stopped
        while not stopped.wait(0.06):
            _thread.interrupt_main()
            pressed.set()

    # Python's own Ctrl-C (KeyboardInterrupt), whatever handler a library of an earlier test
    # in this process left (interrupt_main calls the handler there is).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    presser = threading.Thread(target=press, daemon=True)
    presser.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            threads.run_chunks(run, 8000)
    finally:
        signal.signal(signal.SIGINT, lambda *_: None)  # one still on its way: ignored
        stopped.set()
        presser.join()
        signal.signal(signal.SIGINT, previous)
    assert running[0] == 0  # no chunk still writes into the caller's arrays
    assert len(finished) < 2 * threads.CHUNKS_PER_THREAD  # stopped early: counted, not timed
    spans = sorted((a, b) for a, b, _ in _calls(100))  # and the pool serves the next batch
    assert spans[-1][1] == 100


def test_learning_gives_the_same_answer_on_one_thread_and_on_several(on):
    # End to end: the core's batches and the merge's look-up run on the threads; the graph,
    # its values and the program are the same bits on one thread and on three.
    problem = mdl.load(PROGRAMS / "planar.mdl")
    answers = []
    for n in (1, 3):
        on(n)
        answers.append(problem.learn(horizon=6, method="dp").to_json())  # (no timings in it)
    assert answers[0] == answers[1] and '"distinct_states": 38900' in answers[0]
