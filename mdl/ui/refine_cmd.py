"""The ``mdl refine`` command: a learned program's thresholds tuned, printed back as MDL text."""

from __future__ import annotations

import sys

import click

from .. import ExitCode
from ..base.files import stream_file
from ..base.numbers import short
from ..base.shown import printable
from .shell import CONTEXT, SEED, check_includable, check_outputs, compile_notices, emit_program, load_program, plot_to

# The text is checked and run anew before it is printed; its cost must be the optimiser's.
AGREE = 1e-9


@click.command("refine", context_settings=CONTEXT)
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--program", "program_name", metavar="NAME", help="Which program of FILE to refine.")
@click.option("--modes", metavar="STRING", help='An ad-hoc mode string, e.g. "(k1, xi1[3]) (k2, xi2[5])".')
@click.option("--starts", type=click.IntRange(min=1), default=1, show_default=True,
              help="Starts of the optimiser (at most 1000): the program's thresholds, then random ones within "
                   "the bounds.")
@click.option("--free", is_flag=True, help="Let thresholds leave the range their family spans (a clock's stays >= 0).")
@click.option("--seed", type=SEED, help="Seed of the random starts (default: learn.seed).")
@click.option("--iterations", type=click.IntRange(min=1), help="Iterations per start (default 200).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Write the refined program here (atomically).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of program text.")
@click.option("--plot", "plot_file", type=click.Path(dir_okay=False),
              help="Draw the run before and after refining in one picture (PNG or SVG).")
@click.option("-q", "--quiet", is_flag=True, help="No summary on stderr.")
def refine_cmd(file, program_name, modes, starts, free, seed, iterations, output, as_json, plot_file, quiet) -> None:
    """Tune the thresholds of a program's interrupts for a lower cost.

    Keeps the program's string of modes and their laws, and tunes the number in each
    comparison of each mode's interrupt (one per mode: two uses of xi2[3] may end at
    different levels), within the range the interrupt's family spans (--free: anywhere;
    clock thresholds t, steps, dist included). L-BFGS-B on the exact gradient (flow
    Jacobians, the switching-time derivative -(dg/da)/(L_f g)); the switching structure
    is kept, and a step that would change it (a switch vanishing, grazing, or firing at
    another crossing) stops at the boundary, which is reported. Discrete systems search
    the neighbouring whole numbers of thresholds over steps.

    The refined interrupts become new declarations (xi2_1r: the interrupt of mode 1),
    and the text runs with `mdl run` to the cost reported in its header.

    \b
    Example:
      mdl learn programs/planar.mdl -o best.mdl && mdl refine best.mdl -o refined.mdl
      mdl run refined.mdl
      mdl refine best.mdl --starts 3 --json --plot refine.png
    """
    compile_notices(not quiet)
    problem, program = load_program(file, program_name, modes)
    check_outputs(problem, output, plot_file, stdout=as_json or not output)
    if output or not as_json:
        check_includable(problem, output)
    result = problem.refine(program, starts=starts, free=free, seed=seed, iterations=iterations)
    trace, checked = result.rerun(file, program_name)
    if not abs(trace.cost - result.cost) <= AGREE * (1.0 + abs(result.cost)):
        # The text must run to the cost it reports: a disagreement is a fault, and no file.
        click.echo(f"error: the refined text runs to cost {trace.cost!r}, the optimiser found {result.cost!r}; "
                   "nothing was written", err=True)
        sys.exit(ExitCode.RUNTIME)
    text = result.program_text(file, output or stream_file(sys.stdout), program_name) if output or not as_json else ""
    emit_program(text, output, result.to_json() if as_json else None)
    if not quiet:
        for w in result.warnings:
            click.echo(f"warning: {printable(w)}", err=True)
        click.echo(f"refined: cost {short(result.cost_before, 12)} -> {short(result.cost, 12)} "
                   f"({printable(result.message)}; "
                   f"{result.iterations} iteration{'s' * (result.iterations != 1)}, {result.evaluations} "
                   f"run{'s' * (result.evaluations != 1)})",
                   err=True)
    if plot_file:
        from ..plot.refine import plot_refine

        plot_to(lambda path: plot_refine(problem.model, result.trace_before, checked, trace, path,
                                         system=problem.system), plot_file)
    sys.exit(ExitCode.OK)


__all__ = ["refine_cmd"]
