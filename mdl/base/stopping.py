"""Stopping long work early: a wall-clock limit and Ctrl-C, checked between batches.

Long loops (exploration chunks, Q-learning rounds, the modes of ``mdl run``) call
``Budget.check()`` between pieces of work that each take well under a second; when the
time is up or the user pressed Ctrl-C it raises ``Stopped``, which the learner turns into
a result marked incomplete with the best program found so far.  The explorer's chunks
have fixed sizes (so that runs stay reproducible); inside a mode (``mdl run``, and the
exploration's chunks, whose modes may run to a limit of 10^5 steps) the compiled core
itself stops, told by a watcher thread when the budget runs out (run_mode._watch).
"""

from __future__ import annotations

import _thread
import contextlib
import dataclasses
import signal
import threading
import time

from .arguments import positive
from .errors import MdlRuntimeError

# Why a run stopped, as LearnResult.stopped and the JSON "stopped" field say it.
INTERRUPTED = "interrupted"
TIME_LIMIT = "time_limit"
STATE_LIMIT = "state_limit"
MEMORY_LIMIT = "memory_limit"
CLUSTER_FAULT = "cluster_fault"

# After a first Ctrl-C, if no check has stopped the work this long after it, a
# KeyboardInterrupt is raised in the main thread so that a stop never waits on a check.
GRACE = 0.8


class Stop(MdlRuntimeError):
    """Work stopped early for a ``reason`` (a name of ``--json``'s ``stopped``), the best
    found so far kept: the one base of every stop. ``Stopped`` is the budget's (the time
    limit, Ctrl-C); the learning's limits (states, memory) and a cluster's faults are in
    mdl/learn."""

    reason = ""


class Stopped(Stop):
    """Raised by ``Budget.check`` to end work early: ``reason`` is INTERRUPTED or
    TIME_LIMIT (the learner also records Q-learning's own stops as one)."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


class Budget:
    """A wall-clock limit in seconds (None: none) and a Ctrl-C flag."""

    def __init__(self, seconds: float | None = None, start: float | None = None, label: str = "time_limit"):
        if seconds is not None:
            seconds = positive(seconds, "time limit", "a positive finite number of seconds")
        self.seconds = seconds
        # From ``start`` (time.monotonic) when given: the command line counts from its own
        # start, imports included, as a user timing the command does.
        self.start = time.monotonic() if start is None else start
        self.deadline = None if seconds is None else self.start + seconds
        self.interrupted = False
        self._watchdog: threading.Timer | None = None
        self.label = label  # what set the limit, for the message: "--time-limit" on the command line

    def reason(self, reserve: float = 0.0) -> str | None:
        """Why work should stop now, or None; ``reserve`` seconds before the deadline
        count as past it (the time the next piece of work and the wrap-up will take)."""
        if self.interrupted:
            return INTERRUPTED
        if self.deadline is not None and time.monotonic() >= self.deadline - reserve:
            return TIME_LIMIT
        return None

    def why(self) -> str:
        """What the stop is, said as a message (the interrupt, else the time limit)."""
        if self.interrupted:
            return "interrupted (Ctrl-C)"
        return f"the time limit of {self.seconds:g} s ran out ({self.label})"

    def check(self, reserve: float = 0.0) -> None:
        reason = self.reason(reserve)
        if reason == INTERRUPTED:
            self.honoured()
            raise Stopped(INTERRUPTED, self.why())
        if reason == TIME_LIMIT:
            raise Stopped(TIME_LIMIT, self.why())

    def reserving(self, seconds: float) -> "Reserved":
        """This budget with ``seconds`` kept back before its deadline: what a piece of
        work checks when the wrap-up after it needs that long."""
        return Reserved(self, seconds)

    def honoured(self) -> None:
        """The stop was seen: the work winds down itself, so no KeyboardInterrupt follows."""
        if self._watchdog is not None:
            self._watchdog.cancel()
            self._watchdog = None


@dataclasses.dataclass(frozen=True)
class Reserved:
    """A ``Budget`` seen with ``seconds`` kept back: its ``reason`` and ``check`` count
    that much before the deadline as past it (made by ``Budget.reserving``)."""

    budget: Budget
    seconds: float

    def reason(self, reserve: float = 0.0) -> str | None:
        return self.budget.reason(self.seconds + reserve)

    def check(self, reserve: float = 0.0) -> None:
        self.budget.check(self.seconds + reserve)


@contextlib.contextmanager
def catch_sigint(budget: Budget):
    """While active, Ctrl-C sets ``budget.interrupted`` instead of raising at once.

    A second Ctrl-C raises KeyboardInterrupt as usual.  Only the main thread can install
    a handler; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield budget
        return

    def handler(signum, frame):
        if budget.interrupted:
            raise KeyboardInterrupt
        budget.interrupted = True
        timer = threading.Timer(GRACE, _thread.interrupt_main)
        timer.daemon = True
        budget._watchdog = timer
        timer.start()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield budget
    finally:
        signal.signal(signal.SIGINT, previous)
        budget.honoured()


__all__ = ["CLUSTER_FAULT", "INTERRUPTED", "MEMORY_LIMIT", "STATE_LIMIT", "TIME_LIMIT", "Budget", "Stopped",
           "catch_sigint"]
