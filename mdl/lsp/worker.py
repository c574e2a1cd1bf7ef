"""Analyses off the request path: one thread analyses documents, the newest version wins.

A change submits the document's new version and returns at once.  If the thread is busy
with an older version of the same document, that analysis is cancelled: a ``Cancelled``
exception is raised in the thread (CPython's ``PyThreadState_SetAsyncExc``, delivered
between two bytecodes: the parser and the checker are Python code, and hold nothing that
an exception leaves broken).  The thread is warmed first (the parser's tables built, the
modules imported), so a cancel never lands in an import.  Requests answer from the last
analysis at once (``latest``); those that need the current text wait for its future.
"""

from __future__ import annotations

import ctypes
import threading
from concurrent.futures import Future
from dataclasses import dataclass, field

from .analysis import Analysis, analyse


class Cancelled(BaseException):
    """An analysis of a version that a newer one replaced (a BaseException: no handler of
    the code it interrupts takes it for one of its own errors)."""


@dataclass
class Job:
    uri: str
    file: str
    text: str
    version: int | None
    encoding: str
    futures: list = field(default_factory=list)
    cancelled: bool = False


def _raise_in(thread_id: int, exc) -> None:
    """Raise ``exc`` in the thread (None: take back one not yet delivered)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(exc) if exc else None)


class Analyser:
    """The analysis thread and what it has made: ``latest[uri]``, the newest analysis of
    each document, and ``good[uri]``, the newest in which something parsed (what requests
    on names answer from).  ``done(analysis)`` is called in the thread after each one that
    is still the newest of its document."""

    def __init__(self, done):
        self.done = done
        self.lock = threading.Condition()
        self.pending: dict[str, Job] = {}
        self.current: Job | None = None
        self.latest: dict[str, Analysis] = {}
        self.good: dict[str, Analysis] = {}
        self.thread = threading.Thread(target=self._loop, name="mdl-analysis", daemon=True)
        self.thread.start()

    def submit(self, uri: str, file: str, text: str, version: int | None, encoding: str) -> Future:
        """Analyse this version (replacing any older one not finished); its future."""
        future: Future = Future()
        with self.lock:
            job = Job(uri, file, text, version, encoding, [future])
            old = self.pending.pop(uri, None)
            if old is not None:
                job.futures[:0] = old.futures  # who waited for the old version gets this one
            cur = self.current
            if cur is not None and cur.uri == uri and not cur.cancelled and cur.version != version:
                cur.cancelled = True
                job.futures[:0] = cur.futures
                cur.futures = []
                _raise_in(self.thread.ident, Cancelled)
            self.pending[uri] = job
            self.lock.notify()
        return future

    def making(self, uri: str, version: int) -> Future | None:
        """A future of the analysis of this version if it is pending or under way."""
        with self.lock:
            for job in (self.pending.get(uri), self.current):
                if job is not None and job.uri == uri and job.version == version and not job.cancelled:
                    future: Future = Future()
                    job.futures.append(future)
                    return future
        return None

    def forget(self, uri: str) -> None:
        with self.lock:
            self.latest.pop(uri, None)
            self.good.pop(uri, None)
            job = self.pending.pop(uri, None)
        for f in job.futures if job is not None else ():
            f.cancel()

    def others(self, uri: str) -> list[Analysis]:
        with self.lock:
            return [a for u, a in self.good.items() if u != uri]

    def _loop(self) -> None:
        analyse("const A = 1\n", "<warm-up>")  # builds the parser: nothing left to import
        while True:
            with self.lock:
                while not self.pending:
                    self.lock.wait()
                uri = next(iter(self.pending))
                job = self.pending.pop(uri)
            self._run(job)

    def _run(self, job: Job) -> None:
        try:
            try:
                with self.lock:
                    self.current = job
                a = analyse(job.text, job.file, job.uri, job.encoding, job.version)
            finally:
                with self.lock:
                    self.current = None
                _raise_in(threading.get_ident(), None)  # one sent as it ended: taken back
        except Cancelled:
            with self.lock:
                self.current = None
            return
        with self.lock:
            newest = job.uri not in self.pending and not job.cancelled
            self.latest[job.uri] = a
            if a.diagnosis.parsed is not None or job.uri not in self.good:
                self.good[job.uri] = a
            futures, job.futures = job.futures, []
        for f in futures:
            if not f.done():
                f.set_result(a)
        if newest:
            self.done(a)


__all__ = ["Analyser", "Cancelled", "Job"]
