"""Human and machine output of runs: rich tables on stderr, JSON records on stdout."""

from __future__ import annotations

import json
import math
import sys

from rich.console import Console
from rich.table import Table

from ..sim.interpreter import Trace

# Wide enough for a segment table when stderr is a file or a pipe (rich assumes 80).
stderr = Console(stderr=True, highlight=False, width=None if sys.stderr.isatty() else 140)


def short(x: float, digits: int = 6) -> str:
    """The one formatter of numbers in tables and summaries."""
    if x is None:
        return "-"
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = f"{x:.{digits}g}"
    return "0" if text in ("-0", "0") else text


def vec(v) -> str:
    return "[" + ", ".join(short(a) for a in v) + "]"


def json_number(x: float):
    """JSON has no inf or NaN: they become null (the README says so)."""
    x = float(x)
    return x if math.isfinite(x) else None


def trace_table(trace: Trace) -> Table:
    table = Table(title="segments", title_justify="left", show_lines=False)
    for col in ("#", "mode", "start", "duration", "state at switch", "cause", "|L_f g|", "cost"):
        table.add_column(col, justify="right" if col not in ("mode", "cause", "state at switch") else "left",
                         no_wrap=True)
    for i, s in enumerate(trace.segments, start=1):
        rate = "-" if math.isnan(s.rate) else short(abs(s.rate), 3)
        cause = f"{s.cause}, grazing" if s.grazing else s.cause
        table.add_row(str(i), s.mode, short(s.start_time), short(s.duration), vec(s.state), cause, rate, short(s.cost))
    return table


def print_trace(trace: Trace) -> None:
    stderr.print(trace_table(trace))
    for w in trace.warnings:
        stderr.print(f"[yellow]warning:[/] {w}")
    if trace.status == "incomplete":
        stderr.print(f"[red]incomplete:[/] {trace.message}")


def trace_summary(trace: Trace) -> str:
    """The plain lines ``mdl run`` prints on stdout."""
    return (
        f"status: {trace.status}\n"
        f"final state: {vec(trace.final_state)}\n"
        f"cost: {short(trace.cost, 10)}\n"
    )


def trace_json(trace: Trace, program: list[str]) -> str:
    record = {
        "status": trace.status,
        "message": trace.message,
        "cause": trace.cause,
        "program": program,
        "x0": [json_number(v) for v in trace.x0],
        "final_state": [json_number(v) for v in trace.final_state],
        "cost": json_number(trace.cost),
        "terminal_cost": json_number(trace.terminal_cost),
        "segments": [
            {
                "mode": s.mode,
                "start_time": json_number(s.start_time),
                "duration": json_number(s.duration),
                "start_state": [json_number(v) for v in s.start_state],
                "state": [json_number(v) for v in s.state],
                "cause": s.cause,
                "rate": json_number(s.rate),
                "grazing": s.grazing,
                "cost": json_number(s.cost),
            }
            for s in trace.segments
        ],
        "warnings": list(trace.warnings),
    }
    return json.dumps(record, indent=2)


class Progress:
    """A rich progress display on stderr for the phases of ``learn``."""

    def __init__(self):
        from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as RichProgress

        self._bar = RichProgress(
            TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(), console=stderr, transient=True,
        )
        self._tasks: dict[str, int] = {}
        self._done: dict[str, int] = {}

    def __enter__(self):
        self._bar.__enter__()
        return self

    def __exit__(self, *exc):
        return self._bar.__exit__(*exc)

    def update(self, phase: str, done: int, extra) -> None:
        if phase not in self._tasks:
            self._tasks[phase] = self._bar.add_task(phase, total=None, info="")
            self._done[phase] = 0
        if phase == "explore":
            self._done[phase] += done
            info = f"{self._done[phase]} states expanded"
        else:
            self._done[phase] = done
            info = f"{done} updates, {extra} nodes"
        self._bar.update(self._tasks[phase], completed=self._done[phase], info=info)


def learn_json(model, result) -> str:
    r = result
    record = {
        "status": r.status,
        "message": r.message,
        "method": r.method,
        "horizon": r.horizon,
        "seed": r.seed,
        "program": [model.mode_name(m) for m in r.program],
        "cost": json_number(r.cost),
        "learned_cost": json_number(r.learned_cost),
        "exact_cost": json_number(r.exact_cost),
        "optimal": r.optimal,
        "states": r.states,
        "distinct_states": r.distinct,
        "pairs": r.pairs,
        "updates": r.updates,
        "converged": r.converged,
        "stopped": r.stopped,
        "states_per_depth": list(r.stats.per_depth),
        "merges": r.stats.merges,
        "noops": r.stats.noops,
        "chi_infinity": r.stats.chi,
        "chi_causes": dict(sorted(r.stats.chi_causes.items())),
        "integrated": r.stats.integrated,
        "pruned": r.stats.pruned,
        "final_state": [json_number(v) for v in r.trace.final_state],
    }
    return json.dumps(record, indent=2)


def print_learn_stats(result) -> None:
    s = result.stats
    table = Table(title="exploration", title_justify="left")
    table.add_column("depth", justify="right")
    table.add_column("(state, depth) nodes", justify="right")
    for k, c in enumerate(s.per_depth):
        table.add_row(str(k), str(c))
    stderr.print(table)
    facts = Table(show_header=False, title="totals", title_justify="left")
    facts.add_column("what")
    facts.add_column("value", justify="right")
    for what, value in (
        ("distinct states", result.distinct), ("(state, depth) nodes", result.states), ("pairs", result.pairs),
        ("transitions integrated", s.integrated), ("merged into a known state", s.merges), ("no-ops", s.noops),
        ("into chi-infinity", s.chi), ("pruned nodes", s.pruned), ("Q updates", result.updates),
    ):
        facts.add_row(what, str(value))
    for cause, count in sorted(s.chi_causes.items()):
        facts.add_row(f"  chi-infinity: {cause}", str(count))
    for phase, sec in s.seconds.items():
        facts.add_row(f"time: {phase}", f"{sec:.3f} s")
    stderr.print(facts)


def print_learn_summary(result) -> None:
    r = result
    verdict = "[green]optimal[/]" if r.optimal else "[red]not optimal[/]"
    if r.stopped:
        verdict = f"[red]stopped early ({r.stopped.replace('_', ' ')})[/], not verified"
    stderr.print(
        f"{r.method}: cost {short(r.cost, 10)} (learned {short(r.learned_cost, 10)}, exact optimum "
        f"{short(r.exact_cost, 10)}): {verdict}; {len(r.program)} modes, {r.distinct} distinct states"
    )
