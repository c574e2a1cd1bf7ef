"""Human and machine output of runs: rich tables on stderr, JSON records on stdout."""

from __future__ import annotations

import json
import math

from rich.console import Console
from rich.table import Table

from .interpreter import Trace

import sys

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
        table.add_row(str(i), s.mode, short(s.start_time), short(s.duration), vec(s.state), s.cause, rate, short(s.cost))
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
                "cost": json_number(s.cost),
            }
            for s in trace.segments
        ],
        "warnings": list(trace.warnings),
    }
    return json.dumps(record, indent=2)
