"""The lenses' commands: ``mdl.run`` (a program of the document) and ``mdl.learn`` (its
optimal program), each in a worker thread of the server, after the simulation core's
compile (shown as it happens), within its wall-clock cap, reported as ``$/progress``.
"""

from __future__ import annotations

from ..base.stopping import Budget
from . import lenses
from .analysis import analyse
from .convert import file_of
from .session import MdlServer, server


def _work(ls: MdlServer, key: tuple, document: tuple, title: str, work) -> dict:
    """A lens's work: what it needs of the core compiled first (for the ``document``, its
    text and file), then ``work(budget, report)`` within its budget (stopped by shutdown),
    reported as $/progress."""
    ls.warm_up(key, *document)
    report, end = ls.progress(title)
    with ls.lock:
        ls.busy[key] = f"⏳ {title}..."
    ls.refresh_lenses()
    budget = Budget(lenses.LEARN_SECONDS if key[1] == lenses.LEARN_COMMAND else lenses.RUN_SECONDS,
                    label="the lens's limit")
    with ls.lock:
        ls.budgets.add(budget)
    try:
        result = work(budget, report)
    finally:
        with ls.lock:
            ls.budgets.discard(budget)
            ls.busy.pop(key, None)
    end(result.get("status", ""))
    return result


@server.command(lenses.RUN_COMMAND)
@server.thread()
def run(ls: MdlServer, *args) -> dict:
    """``mdl.run [uri, program]``: run it, remember the result for the lens, say it."""
    if len(args) != 2 or not all(isinstance(a, str) for a in args):
        return {"status": "error", "message": "mdl.run takes a document URI and a program name"}
    uri, name = args
    text, _ = ls.text_of(uri)
    a = analyse(text, file_of(uri), uri, seconds=None)
    key = (uri, name, a.text)
    result = _work(ls, key, (a.text, a.file), f"mdl: running {name}",
                   lambda budget, report: lenses.run_program(a.text, a.file, name, budget=budget))
    ls.tell(key, result, f"{name}: {lenses.lens_title(result)}")
    return result


@server.command(lenses.LEARN_COMMAND)
@server.thread()
def learn(ls: MdlServer, *args) -> dict:
    """``mdl.learn [uri]``: learn the document's optimal program, show it on the lens."""
    if len(args) != 1 or not isinstance(args[0], str):
        return {"status": "error", "message": "mdl.learn takes a document URI"}
    (uri,) = args
    text, _ = ls.text_of(uri)
    key = (uri, lenses.LEARN_COMMAND, text.replace("\r\n", "\n"))

    def tick(phase, done, t):
        if t.total:
            report(f"{phase}: depth {t.depth} of {t.horizon}, {done} of {t.total}", min(100, 100 * done // t.total))

    def work(budget, progress):
        nonlocal report
        report = progress
        return lenses.learn_problem(key[2], file_of(uri), budget=budget, progress=tick)

    report = None
    result = _work(ls, key, (key[2], file_of(uri)), "mdl: learning", work)
    ls.tell(key, result, lenses.learn_title(result))
    return result


__all__ = ["learn", "run"]
