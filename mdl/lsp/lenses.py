"""The run and learn lenses: what they show, and the work they start (through the public
API, ``Problem.run`` and ``Problem.learn``, with a wall-clock cap).

The simulation core is compiled by numba on its first use after an installation, once per
kind of mode (seconds; mdl/sim/core/batches.py says so on the ``mdl`` logger).  ``warm_up``
makes that compile happen before a lens's budget starts, on the document's modes cut short,
and tells its caller when it begins and ends (the server shows it as ``$/progress`` and on
the lens).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading

from lsprotocol import types

from .. import MdlError, Problem, check
from ..base.errors import Span
from ..base.numbers import plain, short, vec
from ..base.stopping import Budget
from ..lang import ast
from .analysis import Analysis

RUN_COMMAND = "mdl.run"
LEARN_COMMAND = "mdl.learn"
RUN_SECONDS = 10.0  # wall-clock cap of a run started from the editor
LEARN_SECONDS = 30.0  # of learning (the best program so far is kept)
COMPILING = "compiling mdl's simulation core"  # how mdl/sim/core/batches.py's notice starts
# The document's own problem, its every mode cut to this time (or one step): learning it
# at horizon 1 takes every entry point of the core (one per kind of mode) and of learning
# that the lens's work will take, in no time once they are compiled.
_WARM_TIME = 1e-9
_warm_lock = threading.Lock()


class _Notice(logging.Handler):
    """Tells ``begin`` when the core's compile notice is logged (it is logged before)."""

    def __init__(self, begin):
        super().__init__(logging.WARNING)
        self.begin = begin
        self.seen = False

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage().startswith(COMPILING) and not self.seen:
            self.seen = True
            self.begin()


def warm_up(text: str, file: str, begin, end) -> None:
    """Compile what the document's lenses need of the simulation core and of learning, if
    it is not compiled (the first caller waits, the others too until it is done):
    ``begin()`` when a compile starts, ``end()`` after it."""
    with _warm_lock:
        notice = _Notice(begin)
        log = logging.getLogger("mdl")
        log.addHandler(notice)
        try:
            model = check(text, file=file)
            cut = 1.0 if not model.system.continuous else _WARM_TIME
            model = dataclasses.replace(model, simulate=dataclasses.replace(model.simulate, time_limit=cut))
            Problem(model).learn(horizon=1)
        except MdlError:  # nothing to warm: the lens's own work will say what is wrong
            pass
        finally:
            log.removeHandler(notice)
            if notice.seen:
                end()


def lenses(a: Analysis, results: dict, busy: dict | None = None) -> list[types.CodeLens]:
    """A "run" lens on each program of the file, after a run its status, cost and final
    state; a "learn" lens on the first ``modes`` (or ``mode``), after it the learned program.
    ``busy``: what runs now, by the same keys as ``results``, and what to say of it."""
    loaded = a.diagnosis.parsed
    if loaded is None:
        return []
    uri, busy, out = a.uri, busy or {}, []
    first_modes = next((i for i in loaded.module.items if isinstance(i, (ast.ModesDecl, ast.ModeDecl))), None)
    for item in loaded.module.items:
        if isinstance(item, ast.Program):
            key = (uri, item.name, a.text)
            done = results.get(key)
            title = f"▶ run {item.name}" if done is None else f"{lens_title(done)}  (▶ run again)"
            command, arguments, word = RUN_COMMAND, [uri, item.name], "program"
        elif item is first_modes:
            key = (uri, LEARN_COMMAND, a.text)
            done = results.get(key)
            title = "▶ learn" if done is None else f"{learn_title(done)}  (▶ learn again)"
            command, arguments, word = LEARN_COMMAND, [uri], "modes" if isinstance(item, ast.ModesDecl) else "mode"
        else:
            continue
        title = busy.get(key, title)
        span = item.span
        r = a.range(Span(span.file, span.line, span.column, span.line, span.column + len(word)))
        out.append(types.CodeLens(range=r, command=types.Command(title=title, command=command, arguments=arguments)))
    return out


def _finite(v):
    """A record's number back for display: JSON has no infinity or NaN (None there)."""
    return math.nan if v is None else v


def lens_title(result: dict) -> str:
    if result["status"] == "error":
        return f"error: {result['message']}"
    state = vec([_finite(v) for v in result["final_state"]])
    return f"{result['status']}: cost {short(_finite(result['cost']), 8)}, final state {state}"


def learn_title(result: dict) -> str:
    if result["status"] == "error":
        return f"error: {result['message']}"
    program = result["program"] or "the empty program"
    if len(program) > 70:
        program = program[:67] + "..."
    exact = "optimal" if result["optimal"] else "not the exact optimum"
    return f"learned ({result['status']}, {exact}): cost {short(_finite(result['cost']), 8)}, {program}"


def learn_problem(text: str, file: str, seconds: float = LEARN_SECONDS, budget: Budget | None = None,
                  progress=None) -> dict:
    """Learn a document's optimal program through the public API (``Problem.learn``, its
    settings the file's) within ``seconds`` (or ``budget``); the record the lens and the
    command show.  ``progress(phase, done, tick)``: learning's reports (learn/progress.py)."""
    try:
        budget = budget or Budget(seconds, label="the lens's limit")
        result = Problem(check(text, file=file)).learn(budget=budget, progress=progress)
    except MdlError as err:
        return {"status": "error", "message": err.message}
    return plain({"status": result.status, "message": result.message, "cost": result.cost,  # JSON: no inf
                  "optimal": bool(result.optimal), "program": " ".join(m.name or m.key for m in result.program)})


def run_program(text: str, file: str, name: str, seconds: float = RUN_SECONDS, budget: Budget | None = None) -> dict:
    """Run one program of a document through the public API (``mdl.load``, ``Problem.run``),
    within ``seconds`` of wall-clock time (or ``budget``); the record the lens and the
    command show."""
    try:
        problem = Problem(check(text, file=file))  # text, never taken for a path
        trace = problem.run(name, budget=budget or Budget(seconds, label="the lens's limit"))
    except MdlError as err:
        return {"program": name, "status": "error", "message": err.message}
    return plain({"program": name, "status": trace.status, "message": trace.message, "cost": trace.cost,
                  "final_state": trace.final_state})  # JSON: no inf or NaN (a run in chi-infinity)


__all__ = ["LEARN_COMMAND", "LEARN_SECONDS", "RUN_COMMAND", "RUN_SECONDS", "learn_problem", "learn_title",
           "lens_title", "lenses", "run_program", "warm_up"]
