"""Output for people: rich tables and summaries on stderr, plain summaries on stdout.

(The JSON records are the results' own ``to_json()``; numbers are formatted by
mdl/base/numbers.py.)
"""

from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING

from ..base.numbers import short, vec
from ..base.shown import printable

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from ..api import RobustReport, Trace

# rich is imported when something is printed with it, not before: the plain summaries
# (``mdl run -q``, ``mdl learn -q``) go without it (a tenth of a second of imports).
stderr: Console | None = None  # the console of stderr (``console()``), made at its first use


def console() -> Console:
    """The rich console of stderr, wide enough for a segment table when stderr is a file
    or a pipe (rich assumes 80)."""
    global stderr
    if stderr is None:
        from rich.console import Console

        stderr = Console(stderr=True, highlight=False, width=None if sys.stderr.isatty() else 140)
    return stderr


_SHRINK = ("state at switch", "mode", "cause")  # wrapped at their spaces, in this order
_GAP = 2  # spaces between columns (no borders: 80 columns hold a 3-state system's table)


def segment_widths(rows: list[tuple[str, ...]], width: int, columns: tuple[str, ...]) -> list[int] | None:
    """Column widths that fit ``width``: numbers whole, and the state, then the mode, then
    the cause narrowed (they wrap at spaces) as far as their longest word; None when even
    that does not fit."""
    cells = [[r[j] for r in rows] + [col] for j, col in enumerate(columns)]
    widths = [max(map(len, c)) for c in cells]
    over = sum(widths) + _GAP * (len(widths) - 1) - width
    for col in _SHRINK:
        if over <= 0:
            break
        j = columns.index(col)
        word = max(len(w) for c in cells[j] for w in c.split())
        cut = min(over, widths[j] - word)
        widths[j] -= cut
        over -= cut
    return widths if over <= 0 else None


def trace_table(trace: Trace, width: int = 80) -> Table | None:
    """The segments of a run, one row each, in ``width`` columns; numbers are never cut
    (rich would end them in an ellipsis) and text wraps at its spaces. None when the
    table cannot fit: see ``trace_records``."""
    rows = [s.cells(i) for i, s in enumerate(trace.segments, start=1)]
    widths = segment_widths(rows, width, trace.COLUMNS)
    if widths is None:
        return None
    from rich import box
    from rich.table import Table

    table = Table(title="segments", title_justify="left", box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False,
                  padding=(0, _GAP // 2), collapse_padding=True)
    for col, w in zip(trace.COLUMNS, widths):
        text = col in _SHRINK
        table.add_column(col, justify="left" if text else "right", width=w, no_wrap=not text, overflow="fold")
    for r in rows:
        table.add_row(*r)
    return table


def trace_records(trace: Trace) -> str:
    """The segments as records of ``name: value`` lines, for a terminal too narrow for the
    table (every number still whole)."""
    out = []
    for i, s in enumerate(trace.segments, start=1):
        cells = dict(zip(trace.COLUMNS, s.cells(i)))
        out.append(f"segment {i}: {cells['mode']}")
        out += [f"  {col}: {cells[col]}" for col in trace.COLUMNS[2:]]
    return "\n".join(out)


def print_trace(trace: Trace) -> None:
    from rich.markup import escape

    stderr = console()
    table = trace_table(trace, stderr.width)
    if not trace.segments:
        stderr.print("segments: none (the empty program: the run ends where it starts)")
    elif table is None:
        stderr.print(trace_records(trace), markup=False, highlight=False)
    else:
        stderr.print(table)
    for w in trace.warnings:
        stderr.print(f"[yellow]warning:[/] {escape(printable(w))}", soft_wrap=True)  # one line each, for grep
    if trace.status == "incomplete":
        stderr.print(f"[red]incomplete:[/] {escape(printable(trace.message))}", soft_wrap=True)


def trace_summary(trace: Trace) -> str:
    """The plain lines ``mdl run`` prints on stdout."""
    return (
        f"status: {trace.status}\n"
        f"final state: {vec(trace.final_state)}\n"
        f"cost: {short(trace.cost, 10)}\n"
    )


active = None  # the Progress on screen, which shows the compile notice while it lasts
RATE_WINDOW = 1.0  # seconds of work a rate (and the time left) is measured over


class Progress:
    """The live display of ``learn`` on a terminal's stderr: depth k of N, states, pairs/s
    and the time left at this depth, and a line while the simulation core compiles.

    A Tick comes after each batch; rates are measured here, from the pairs integrated
    between ticks (the first batch of a depth after a compile would skew a mean).
    """

    def __init__(self):
        from rich.progress import BarColumn, SpinnerColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as RichProgress

        self._bar = RichProgress(
            SpinnerColumn(), BarColumn(bar_width=10), TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
            console=console(), transient=True,
            disable=not console().is_terminal,  # a log file gets the summary, not frames of a bar
        )
        self._tasks: dict[str, int] = {}
        self._since: tuple[float, int] | None = None  # (time, pairs) at the last rate sample
        self._rate = math.nan  # pairs/s

    def __enter__(self):
        global active
        self._bar.__enter__()
        active = self
        return self

    def __exit__(self, *exc):
        global active
        active = None
        self.note(None)
        return self._bar.__exit__(*exc)

    def _task(self, key: str, description: str) -> int:
        if key not in self._tasks:
            self._tasks[key] = self._bar.add_task(description, total=None, info="")
        return self._tasks[key]

    def note(self, text: str | None) -> None:
        """Show ``text`` (a compile under way) as a line of its own; None clears it."""
        if text is None:
            if "note" in self._tasks:
                self._bar.remove_task(self._tasks.pop("note"))
            return
        self._bar.update(self._task("note", "compile"), info=text)

    def update(self, phase: str, done: int, tick) -> None:
        self.note(None)
        now = time.perf_counter()
        if self._since is None:
            self._since = (now, tick.pairs)
        elif now - self._since[0] > RATE_WINDOW:
            # A rate over a second at least: over the first quarter second (the core's
            # first load from the cache, one chunk) it said "~154 min left" of a 4 s job.
            self._rate = (tick.pairs - self._since[1]) / (now - self._since[0])
            self._since = (now, tick.pairs)
        if phase == "explore":
            left = (tick.total - done) * tick.modes  # pairs still to integrate at this depth
            eta = f" · ~{_seconds(left / self._rate)} left" if left and self._rate > 0 else ""
            # Short enough for 80 columns with the bar (this depth's frontier) and the clock.
            info = (f"depth {tick.depth} of {tick.horizon} · {_count(tick.states)} states · "
                    f"{_count(self._rate)} pairs/s{eta}")
            self._bar.update(self._task("explore", "explore"), total=max(1, tick.total), completed=done, info=info)
        else:
            info = f"Q-learning · {_count(done)} updates over {_count(tick.nodes)} nodes"
            self._bar.update(self._task("learn", "learn"), total=None, completed=done, info=info)


def _count(x: float) -> str:
    """3 significant digits at most: 987, 9.75k, 194k, 1.19M (a live display, not a record)."""
    if not math.isfinite(x):
        return "-"
    for scale, unit in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if x >= scale:
            v = x / scale
            return f"{v:.3g}{unit}" if v < 100 else f"{v:.0f}{unit}"
    return f"{x:.0f}"


def _seconds(t: float) -> str:
    return "<1 s" if t < 1 else f"{t:.0f} s" if t < 120 else f"{t / 60:.0f} min"


def print_learn_stats(result) -> None:
    from rich.table import Table

    stderr = console()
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
    what = "cost" if r.over is None else f"{r.over.objective} over {r.over.size} starts"
    nominal = "" if r.nominal is None else f"; the single-start optimum gives {short(r.nominal.over.value, 10)}"
    # Stopped early, there is no exact optimum to name: the DP ran over the part explored, or not at all.
    optimum = ("no exact DP (stopped early)" if r.stopped and not math.isfinite(r.exact_cost) else
               f"best over the part explored {short(r.exact_cost, 10)}" if r.stopped else
               f"exact optimum {short(r.exact_cost, 10)}")
    console().print(
        f"{r.method}: {what} {short(r.cost, 10)} (learned {short(r.learned_cost, 10)}, {optimum}): {verdict}; "
        f"{len(r.program)} modes, {r.distinct} distinct states{nominal}",
        soft_wrap=True,  # one line, however long: a terminal wraps it, a log keeps it whole
    )


def aligned(header: tuple[str, ...], rows: list[tuple[str, ...]], left: tuple[int, ...] = ()) -> list[str]:
    """Plain text columns for stdout (no colour, no box): numbers right-aligned, the
    columns in ``left`` left-aligned, two spaces between, the header above."""
    widths = [max(len(c) for c in col) for col in zip(header, *rows)]

    def line(cells):
        return "  ".join(c.ljust(w) if j in left else c.rjust(w) for j, (c, w) in enumerate(zip(cells, widths)))

    return [line(header).rstrip()] + [line(r).rstrip() for r in rows]


PER_START_SHOWN = 50  # starts listed by `mdl robust --starts` without --per-start


def over_starts_text(over, program, per_start: bool = False) -> str:
    """The plain lines ``mdl robust --starts`` prints on stdout."""
    modes = program.flat() if hasattr(program, "flat") else tuple(program)
    s = over.summary()
    chi = sum(over.chi.values())
    q = "  ".join(f"{float(p) * 100:g}% {short(v, 6)}" for p, v in s["quantiles"].items())
    out = [f"program: {' '.join(m.name or m.key for m in modes) or 'the empty program'}",
           f"starts: {over.size}",
           f"cost over the starts: mean {short(s['mean'], 10)}, max {short(s['max'], 10)}, min {short(s['min'], 10)}",
           f"quantiles: {q}" + ("" if s["finite"] == over.size else f" (of the {s['finite']} finite)"),
           f"chi-infinity: {chi} of {over.size}" + ("" if not chi else " (" + ", ".join(
               f"{c} {k}" for k, c in over.chi.items()) + ")")]
    if per_start or over.size <= PER_START_SHOWN:
        rows = [(str(i + 1), vec(x), short(c, 10), e) for i, (x, c, e) in
                enumerate(zip(over.starts, over.costs, over.ends))]
        out += aligned(("start", "x0", "cost", "end"), rows, left=(1, 3))
    else:
        out.append(f"per start: {over.size} lines with --per-start (or --json)")
    return "\n".join(out) + "\n"


def robust_text(report: RobustReport) -> str:
    """The plain lines ``mdl robust`` prints on stdout."""

    s = report.sensitivity
    out = [f"status: {report.status} ({report.message})", f"program: {' '.join(report.program)}",
           f"final state: {vec(s.final_state)}", "sensitivity dx_f/dx0:"]
    out += [f"  {vec(row)}" for row in s.matrix]
    out.append(f"singular values: {vec(s.singular_values)}")
    out += aligned(s.COLUMNS, [w.cells() for w in s.switches], left=(1,))
    mc = report.monte_carlo
    if mc is not None:
        out += [f"monte carlo: {mc.samples} starts, {mc.distribution} of radius {short(mc.radius)}",
                f"  spread mean {short(mc.spread_mean)}, max {short(mc.spread_max)} "
                f"(linear model max {short(mc.linear_max)})",
                f"  prediction error mean {short(mc.error_mean)}, max {short(mc.error_max)}; relative error "
                f"{short(mc.relative_error, 3)}",
                f"  chi-infinity {mc.chi}; other no-op pattern {mc.changed}"]
    op = report.optimality
    if op is not None:
        bound = "at least " if op.censored else ""
        out.append(f"optimality: {op.message}; radius estimate {bound}{short(op.radius_estimate, 3)} "
                   f"(horizon {op.horizon}, {op.solves} exact solves, {op.seconds:.1f} s)")
    return "\n".join(out) + "\n"
