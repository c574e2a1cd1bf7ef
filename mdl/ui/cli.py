"""The ``mdl`` command: a thin shell over the public API.

Every command builds one library object, calls it, and prints: program text and JSON on
stdout, tables, progress and diagnostics on stderr.  Exit codes are ``mdl.ExitCode``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

# --time-limit counts from the start of the command: from this import when it is the
# console script (imports included, as a user timing the command sees it), else from main().
STARTED = time.monotonic()

from .. import ExitCode, MdlError, UsageError, __version__
from ..base.files import stream_file
from ..base.limits import check_limits
from ..base.shown import printable
from ..base.stopping import INTERRUPTED, Budget, catch_sigint
from . import streams
from .graph_cmd import graph_cmd
from .refine_cmd import refine_cmd
from .shell import (
    CONTEXT,
    POSITIVE,
    SEED,
    check_includable,
    check_outputs,
    compile_notices,
    emit_program,
    learning_options,
    load,
    load_program,
    parse_x0,
    plot_to,
)
from .streams import Group, ReaderGone, drop_stdout
from .text_cmds import check_cmd, fmt_cmd, lsp_cmd


def _report(err: MdlError) -> None:
    click.echo(err.render(), err=True)


@click.group(cls=Group, context_settings=CONTEXT)
@click.version_option(__version__, "--version", prog_name="mdl")
def cli() -> None:
    """Learn optimal multi-modal control programs.

    A problem file describes a dynamical system, feedback laws, interrupts, the modes built
    from them, a cost and a horizon. mdl checks and formats such files, runs control
    programs (strings of modes) on the system, and learns the optimal program by exploring
    the Lebesgue-sampled state machine (Mehta & Egerstedt, HSCC 2005).

    \b
    Example:
      mdl check programs/planar.mdl
      mdl learn programs/planar.mdl > best.mdl && mdl run best.mdl

    Exit codes: 0 ok, 1 bad input, 2 usage error, 3 runtime failure, 130 interrupted.
    """
    check_limits()  # a bad MDL_MAX_* is refused before any command starts its work


@cli.command("run", context_settings=CONTEXT)
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--program", "program_name", metavar="NAME", help="Which program of FILE to run.")
@click.option("--modes", metavar="STRING", help='An ad-hoc mode string, e.g. "(k1, xi1[3]) (k2, xi2[5])".')
@click.option("--x0", metavar="LIST", help="Start state instead of the declared one, e.g. 1,1.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout (schema in docs/commands.md).")
@click.option("--plot", "plot_file", type=click.Path(dir_okay=False), help="Draw the run to a PNG or SVG file.")
@click.option("--allow-incomplete", is_flag=True, help="Exit 0 even when the run ends in chi-infinity.")
@click.option("--time-limit", type=POSITIVE, metavar="SECONDS",
              help="Stop the run after this much wall-clock time (cause: deadline).")
@click.option("-q", "--quiet", is_flag=True,
              help="No table, warnings or compile notice on stderr (errors and 'incomplete' still).")
def run_cmd(file, program_name, modes, x0, as_json, plot_file, allow_incomplete, time_limit, quiet) -> None:
    """Run a control program on its system and show what happened.

    The program is the one named with --program, an ad-hoc string given with --modes, or
    else the only one in FILE (or the only one FILE declares itself, beside those of the
    files it includes). A table of segments (mode, start, duration, state at the switch,
    cause, |L_f g|) goes to stderr; the status, final state and cost to stdout. A run that
    ends in chi-infinity (an interrupt that never fires, divergence, NaN) exits 3.

    \b
    Example:
      mdl learn programs/planar.mdl -o best.mdl && mdl run best.mdl --plot run.png
      mdl run programs/planar.mdl --modes "(k2, xi2[3]) (k1, xi1[3])" --json
    """
    from . import report

    compile_notices(not quiet)
    problem, program = load_program(file, program_name, modes)
    check_outputs(problem, plot=plot_file, stdout=True)
    start = parse_x0(x0, problem.model.system.n)
    budget = Budget(time_limit, start=STARTED, label="--time-limit") if time_limit else None
    trace = problem.run(program, start, budget=budget)
    if as_json:
        click.echo(trace.to_json())
    else:
        if not quiet:
            report.print_trace(trace)
        click.echo(report.trace_summary(trace), nl=False)
    if plot_file:
        plot_to(lambda path: problem.plot(trace, path), plot_file)
    if trace.status == "incomplete" and not allow_incomplete:
        if quiet or as_json:
            click.echo(f"incomplete: {printable(trace.message)}", err=True)
        sys.exit(ExitCode.RUNTIME)
    sys.exit(ExitCode.OK)


@cli.command("learn", context_settings=CONTEXT)
@click.argument("file", type=click.Path(dir_okay=False))
@learning_options("Q-learning (the paper) or exact DP.")
@click.option("--time-limit", type=POSITIVE, metavar="SECONDS",
              help="Stop after this much wall-clock time.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Write the program here (atomically).")
@click.option("--name", metavar="NAME", help="Call the program NAME (default: best, or best_2, ... if FILE has one).")
@click.option("--cluster", metavar="ray|ray://HOST:PORT",
              help="Expand on a Ray cluster: RAY_ADDRESS's, or a local one; or the one at HOST:PORT (the ray extra).")
@click.option("--starts", "starts_text", metavar="SET",
              help='Learn the program best over a start set: "[[1, 1], [1.05, 0.95]]" or "box(LOW, HIGH, K)".')
@click.option("--objective", type=click.Choice(["mean", "max"]), help="Over the starts: mean (default) or max.")
@click.option("--plot", "plot_file", type=click.Path(dir_okay=False), help="Draw the learned program's run.")
@click.option("--stats", is_flag=True, help="A table of states per depth, merges, no-ops, chi-infinity, times.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of program text.")
@click.option("--allow-incomplete", is_flag=True, help="Exit 0 even when learning did not converge.")
@click.option("-q", "--quiet", is_flag=True,
              help="No progress, summary line or compile notice on stderr (errors, 'wrote' and 'incomplete' still).")
def learn_cmd(file, horizon, method, seed, max_states, time_limit, output, name, cluster, starts_text, objective,
              plot_file, stats, as_json, allow_incomplete, quiet):
    """Learn the optimal control program and print it as MDL text.

    Explores every state reachable with at most N modes (Lebesgue sampling), learns the
    best mode string by Q-learning with simultaneous exploration (--method q, the paper's
    algorithm) or exact dynamic programming (--method dp), and checks the result against
    the exact optimum. The output starts with a comment header of provenance and runs
    as it is with `mdl run`, wherever it is saved: its include of FILE is relative to the
    folder of the file it is written to (-o, or stdout redirected to a file), absolute when
    that is not known (a pipe, a terminal).

    With --starts (or learn.starts in FILE) it learns the one program whose mean (or,
    with --objective max, worst) cost over the start set is least, and says what the
    single-start optimum gives over the same starts.

    Stopped early by --max-states, --time-limit or Ctrl-C, it prints the best program
    found so far, marked INCOMPLETE, and exits 3 (130 for Ctrl-C, which writes no -o file).

    \b
    Example:
      mdl learn programs/planar.mdl > best.mdl && mdl run best.mdl
      mdl learn programs/maze45.mdl --method dp -o maze45_best.mdl --plot maze45.png
      mdl learn programs/planar.mdl --starts "box([0.997, 0.997], [1.003, 1.003], 64)"
    """
    from . import report

    compile_notices(not quiet)
    problem = load(Path(file))
    check_outputs(problem, output, plot_file, stdout=as_json or not output)
    if not as_json:
        check_includable(problem, output)
    try:
        name = problem.program_name(name)
    except UsageError as err:
        raise click.BadParameter(err.message, param_hint="--name") from None
    starts = problem.start_set(starts_text, label="--starts") if starts_text is not None else None
    progress = None if quiet else report.Progress()
    budget = Budget(time_limit, start=STARTED, label="--time-limit")
    settings = dict(horizon=horizon, method=method, seed=seed, max_states=max_states, budget=budget, cluster=cluster,
                    starts=starts, objective=objective)
    try:
        with catch_sigint(budget):
            if progress is not None:
                with progress:
                    result = problem.learn(**settings, progress=progress.update)
            else:
                result = problem.learn(**settings)
    except KeyboardInterrupt:
        click.echo("interrupted: no program was written", err=True)
        sys.exit(ExitCode.INTERRUPTED)
    interrupted = result.stopped == INTERRUPTED
    unwritten = output if interrupted else None
    if interrupted:
        # The best program so far goes to stdout only: an -o file is a finished result,
        # and an interrupted run must not leave one behind (nor a partial one).
        output = None
    # The text only where it goes (--json alone prints the record): a name that an include
    # cannot hold was refused with -o, and is no error for the record.
    text = result.program_text(file, output or stream_file(sys.stdout), name) if output or not as_json else ""
    emit_program(text, output, result.to_json() if as_json else None)
    if stats:
        report.print_learn_stats(result)
    if not quiet:
        report.print_learn_summary(result)
        for w in result.warnings:
            click.echo(f"warning: {w}", err=True)
    if plot_file:
        plot_to(lambda path: problem.plot(result.trace, path, over=result.over), plot_file)
    if interrupted:
        click.echo(f"incomplete: {printable(result.message)}", err=True)
        click.echo("interrupted: the program printed is the best found so far"
                   + (f"; {unwritten} was not written" if unwritten else ""), err=True)
        sys.exit(ExitCode.INTERRUPTED)
    if result.status != "ok" and not allow_incomplete:
        click.echo(f"incomplete: {printable(result.message)}", err=True)
        sys.exit(ExitCode.RUNTIME)
    sys.exit(ExitCode.OK)


@cli.command("robust", context_settings=CONTEXT)
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--program", "program_name", metavar="NAME", help="Which program of FILE to analyse.")
@click.option("--modes", metavar="STRING", help='An ad-hoc mode string, e.g. "(k1, xi1[3]) (k2, xi2[5])".')
@click.option("--x0", metavar="LIST", help="Nominal start state instead of the declared one.")
@click.option("--radius", type=POSITIVE, default=1e-3, show_default=True, help="Radius of the perturbations of x0.")
@click.option("--samples", type=click.IntRange(min=0), default=200, show_default=True,
              help="Monte-Carlo starts (0: none).")
@click.option("--optimality", "opt_samples", type=click.IntRange(min=0), default=0, show_default=True,
              help="Perturbed starts to re-solve exactly (explore + DP): slow.")
@click.option("--horizon", type=click.IntRange(min=1), help="Horizon of the re-solves (default: learn.horizon).")
@click.option("--seed", type=SEED, help="Seed of the random generator (default: learn.seed).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout (schema in docs/commands.md).")
@click.option("--starts", "starts_text", metavar="SET",
              help='Instead: the cost over a start set, "[[1, 1], ...]", "box(LOW, HIGH, K)" or "file" (learn.starts).')
@click.option("--per-start", is_flag=True, help="With --starts: a line per start (always in --json).")
@click.option("--plot", "plot_file", type=click.Path(dir_okay=False), help="Draw final states vs. the prediction.")
@click.option("-q", "--quiet", is_flag=True, help="No warnings or compile notice on stderr (errors and 'wrote' still).")
def robust_cmd(file, program_name, modes, x0, radius, samples, opt_samples, horizon, seed, starts_text, per_start,
               as_json, plot_file, quiet):
    """Appendix A: how the final state of a program depends on its start.

    Computes the sensitivity dx_f/dx0 through every switch (flow Jacobians composed with
    saltation matrices; the denominator is L_f g), the transversality margin of each
    switch (a warning where a switch grazes its surface), a Monte-Carlo check of the
    linear prediction within --radius, and with --optimality the fraction of perturbed
    starts for which the same string is still optimal.

    With --starts it instead runs the program from every start of a set and prints the
    mean, maximum and quantiles of its cost and how many runs end in chi-infinity: how
    to compare two programs over the starts a robot may really have.

    \b
    Example:
      mdl learn programs/planar.mdl -o best.mdl && mdl robust best.mdl --plot robust.png
      mdl robust best.mdl --starts "box([0.997, 0.997], [1.003, 1.003], 64)"
    """
    from ..plot.robust import plot_robust
    from .report import robust_text

    compile_notices(not quiet)
    problem, program = load_program(file, program_name, modes)
    check_outputs(problem, plot=plot_file, stdout=True)
    if starts_text is not None:
        _only_with_appendix_a(("x0", "radius", "samples", "opt_samples", "horizon"))
        over = problem.evaluate(program, starts=None if starts_text == "file" else problem.start_set(
            starts_text, label="--starts"), seed=seed)
        _print_over_starts(problem, program, over, as_json, per_start)
        if plot_file:
            trace = problem.run(program)
            plot_to(lambda path: problem.plot(trace, path, over=over), plot_file)
        sys.exit(ExitCode.OK)
    start = parse_x0(x0, problem.model.system.n)
    result = problem.analyse(program, x0=start, radius=radius, samples=samples, optimality=opt_samples,
                             horizon=horizon, seed=seed)
    click.echo(result.to_json() if as_json else robust_text(result), nl=as_json)
    for w in () if quiet else result.warnings:
        click.echo(f"warning: {printable(w)}", err=True)
    if plot_file:
        plot_to(lambda path: plot_robust(problem.model, result, path, system=problem.system), plot_file)
    sys.exit(ExitCode.OK)


def _only_with_appendix_a(names: tuple[str, ...]) -> None:
    """--starts replaces Appendix A's analysis: its options given with it are a usage error
    (they would be ignored)."""
    ctx = click.get_current_context()
    given = [p for p in ctx.command.params if p.name in names
             and ctx.get_parameter_source(p.name) is not click.core.ParameterSource.DEFAULT]
    if given:
        raise click.UsageError(f"{given[0].opts[0]} is Appendix A's (the perturbations of x0); with --starts the "
                               "program runs from every start of the set instead: give one or the other")


def _print_over_starts(problem, program, over, as_json: bool, per_start: bool) -> None:
    from ..base.numbers import dumps
    from .report import over_starts_text

    if as_json:
        names = [m.name or m.key for m in (program.flat() if hasattr(program, "flat") else program)]
        click.echo(dumps({"problem": problem.model.name, "program": names, **over.to_dict()}))
    else:
        click.echo(over_starts_text(over, program, per_start), nl=False)


cli.add_command(graph_cmd)  # mdl graph (mdl/ui/graph_cmd.py)
cli.add_command(check_cmd)  # mdl check, fmt and lsp (mdl/ui/text_cmds.py)
cli.add_command(fmt_cmd)
cli.add_command(lsp_cmd)
cli.add_command(refine_cmd)  # mdl refine (mdl/ui/refine_cmd.py)


def main(argv: list[str] | None = None, started: float | None = None) -> int:
    """Run the command line; return the exit code instead of exiting."""
    global STARTED
    STARTED = time.monotonic() if started is None else started
    streams.install()
    try:
        code = _dispatch(argv)
        sys.stdout.flush()  # here, not at exit: a full disk or a closed pipe is reported
        return code
    except (BrokenPipeError, ReaderGone):
        # The reader of stdout stopped (| head): it has what it wanted; nothing to say.
        drop_stdout()
        return ExitCode.OK
    except OSError as err:  # stdout on a full disk or a failing device
        drop_stdout()
        where = f"{printable(str(err.filename))}: " if err.filename else "stdout: "
        click.echo(f"{where}error: cannot write: {err.strerror or err}", err=True)
        return ExitCode.RUNTIME


def _dispatch(argv: list[str] | None) -> int:
    try:
        cli.main(args=argv, prog_name="mdl", standalone_mode=False)
    except SystemExit as exc:
        return int(exc.code or 0)
    except click.exceptions.Abort as exc:
        # click turns an EOFError into Abort too; only Ctrl-C is an interruption.
        if isinstance(exc.__context__, EOFError):
            click.echo("error: unexpected end of input", err=True)
            return ExitCode.RUNTIME
        click.echo("interrupted", err=True)
        return ExitCode.INTERRUPTED
    except click.ClickException as exc:
        if isinstance(exc, click.exceptions.NoSuchOption):
            _short_option_hint(exc)
        exc.show()
        return ExitCode.USAGE if isinstance(exc, click.UsageError) else ExitCode.BAD_INPUT
    except MdlError as err:
        _report(err)
        return int(err.exit_code)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return ExitCode.INTERRUPTED
    return ExitCode.OK


def _short_option_hint(exc: click.exceptions.NoSuchOption) -> None:
    """`-n` for `-N`: click suggests long options only; a short one in the other case is
    what a user meant, named with its long form."""
    name = exc.option_name
    if exc.possibilities or exc.ctx is None or len(name) != 2 or not name[1].isalpha():
        return
    for param in exc.ctx.command.params:
        opts = getattr(param, "opts", [])
        if name.swapcase() in opts:
            exc.possibilities = [f"{name.swapcase()} ({', '.join(o for o in opts if o.startswith('--'))})"]
            return


def entry() -> None:  # the console script
    sys.exit(main(started=STARTED))
