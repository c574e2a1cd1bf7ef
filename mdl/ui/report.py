"""Output for people: rich tables and summaries on stderr, plain summaries on stdout.

(The JSON records are the results' own ``to_json()``; numbers are formatted by
mdl/base/numbers.py.)
"""

from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from ..base.numbers import short, vec
from ..sim.interpreter import Trace

if TYPE_CHECKING:
    from ..analysis.robust import RobustReport

# Wide enough for a segment table when stderr is a file or a pipe (rich assumes 80).
stderr = Console(stderr=True, highlight=False, width=None if sys.stderr.isatty() else 140)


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


def robust_text(report: RobustReport) -> str:
    """The plain lines ``mdl robust`` prints on stdout."""

    s = report.sensitivity
    out = [f"status: {report.status} ({report.message})", f"program: {' '.join(report.program)}",
           f"final state: {vec(s.final_state)}", "sensitivity dx_f/dx0:"]
    out += [f"  {vec(row)}" for row in s.matrix]
    out.append(f"singular values: {vec(s.singular_values)}")
    out.append("switch  mode  tau  L_f g  margin  flip radius")
    out += [f"  {w.index}  {w.mode}  {short(w.tau)}  {short(w.rate, 3)}  {short(w.transversality, 3)}  "
            f"{short(w.flip_radius, 3)}" + ("  (no-op)" if w.cause == "noop" else "") for w in s.switches]
    mc = report.monte_carlo
    if mc is not None:
        out.append(f"monte carlo: {mc.samples} starts, {mc.distribution} of radius {short(mc.radius)}: spread mean "
                   f"{short(mc.spread_mean)}, max {short(mc.spread_max)} (linear model max {short(mc.linear_max)}); "
                   f"prediction error mean {short(mc.error_mean)}, max {short(mc.error_max)}; relative error "
                   f"{short(mc.relative_error, 3)}; chi-infinity {mc.chi}; other no-op pattern {mc.changed}")
    op = report.optimality
    if op is not None:
        bound = "at least " if op.censored else ""
        out.append(f"optimality: {op.message}; radius estimate {bound}{short(op.radius_estimate, 3)} "
                   f"(horizon {op.horizon}, {op.solves} exact solves, {op.seconds:.1f} s)")
    return "\n".join(out) + "\n"
