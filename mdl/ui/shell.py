"""What the commands share: option types, notices, the checks of outputs and starts.

Every command-line value is checked here, where click can say which option is wrong and
exit 2, before any work: a NaN time limit, a negative seed, a start that is not finite.
"""

from __future__ import annotations

import logging
import math
import os
import sys
from pathlib import Path

import click

from .. import ExitCode, UsageError
from ..base.files import same_file, stream_file, why_no_picture, why_unwritable, write_atomic
from ..base.shown import printable

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


def load(path: Path):
    """``mdl.load``, imported by the first command that loads a problem: the parser, the
    checker and the API are a tenth of a second of imports that ``mdl --help`` goes without."""
    from .. import load as load_problem

    return load_problem(path)


class PositiveNumber(click.ParamType):
    """A finite number above zero (click's FloatRange lets NaN and infinity through)."""

    name = "number"

    def convert(self, value, param, ctx):
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"'{value}' is not a number", param, ctx)
        if not (math.isfinite(x) and x > 0):
            self.fail(f"must be a positive finite number, got {value}", param, ctx)
        return x


POSITIVE = PositiveNumber()
SEED = click.IntRange(min=0)  # numpy's generators take a non-negative integer of any size


def learning_options(method_help: str):
    """The options of every command that learns: -N, --method, --seed, --max-states."""
    options = [
        click.option("--horizon", "-N", type=click.IntRange(min=1), help="At most N modes (default: learn.horizon)."),
        click.option("--method", type=click.Choice(["q", "dp"]), help=method_help),
        click.option("--seed", type=SEED, help="Seed of the one random generator (default: learn.seed)."),
        click.option("--max-states", type=click.IntRange(min=1),
                     help="Stop past this many distinct states (default: learn.max_states)."),
    ]

    def decorate(command):
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


class _Notices(logging.Handler):
    """The ``mdl`` logger's notices (a first compile of the core) as ``mdl: ...`` on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        click.echo(f"mdl: {record.getMessage()}", err=True)
        report = sys.modules.get("mdl.ui.report")  # a progress display, if one is on screen
        if report is not None and report.active is not None and record.getMessage().startswith("compiling"):
            report.active.note("waiting for the simulation core to compile (once)")


_NOTICES = _Notices()


def compile_notices(show: bool) -> None:
    """Say on stderr, terminal or not, when the simulation core is compiled (once, ~1 min)."""
    log = logging.getLogger("mdl")
    if _NOTICES not in log.handlers:
        log.addHandler(_NOTICES)
        log.propagate = False
    log.setLevel(logging.WARNING if show else logging.ERROR)


def plot_to(draw, path: str) -> None:
    """Draw to PNG or SVG; an unwritable path is a one-line error (exit 3)."""
    try:
        draw(path)
    except OSError as err:
        click.echo(f"{printable(path)}: error: cannot write: {err.strerror or err}", err=True)
        sys.exit(ExitCode.RUNTIME)
    click.echo(f"wrote {printable(path)}", err=True)


def check_outputs(problem, output: str | None = None, plot: str | None = None, stdout: bool = False) -> None:
    """Refuse, before any work, a picture that is not .png/.svg, an output that mdl could
    not write (``files.why_unwritable``: not a regular file, a folder that is missing, is
    not one or is not writable), one that would overwrite the problem or a file it
    includes (the program would include itself), and two outputs of the command that are
    one file (``-o X --plot X``: the picture would replace the program). ``stdout``: the
    command writes to stdout too, which counts when it is redirected to a file."""
    named = [(option, path) for option, path in (("-o", output), ("--plot", plot)) if path is not None]
    for option, path in named:
        reason = why_unwritable(path) if option == "-o" else why_no_picture(path)
        if reason is not None:
            hint = " (without -o the program goes to stdout)" if option == "-o" and "regular" in reason else ""
            raise click.BadParameter(f"'{printable(path)}': cannot write: {reason}{hint}", param_hint=option)
        for source in problem.model.sources:
            if same_file(path, source):
                what = ("the problem file" if source == problem.model.file else
                        f"{printable(source)}, a file the problem includes")
                alias = "" if os.path.abspath(path) == os.path.abspath(source) else \
                    f" (the same file as {printable(source)})"
                raise click.BadParameter(f"'{printable(path)}'{alias} is {what}: writing there would replace it; "
                                         "choose another file", param_hint=option)
    redirected = stream_file(sys.stdout) if stdout else None
    named += [("stdout", redirected)] if redirected else []
    for i, (first, a) in enumerate(named):
        for second, b in named[i + 1:]:
            if same_file(a, b):
                raise click.BadParameter(f"{first} and {second} are one file, '{printable(b)}': each output needs a "
                                         "file of its own (the second would replace the first)", param_hint=second)


def emit_program(text: str, output: str | None, record: str | None = None) -> None:
    """A program's text to ``output`` (atomically) or to stdout; ``record`` (JSON) goes
    to stdout instead of the text when given."""
    if output:
        try:
            write_atomic(output, text)
        except OSError as err:
            raise click.FileError(printable(output), hint=err.strerror or str(err)) from None
        click.echo(f"wrote {printable(output)}", err=True)
    if record is not None:
        click.echo(record)
    elif not output:
        click.echo(text, nl=False)


def check_includable(problem, output: str | None) -> None:
    """A learned program includes its problem by name, in an MDL string of a UTF-8 file:
    a name that one cannot hold (not UTF-8, a quote, a newline) is refused before any
    work, by the rule that writes the include (``Problem.include_path``)."""
    try:
        problem.include_path(output or stream_file(sys.stdout))
    except UsageError as err:
        raise click.BadParameter(err.message, param_hint="FILE") from None


def load_program(file: str, name: str | None, modes: str | None):
    """(problem, program) for run and robust: --modes, --program NAME, or the problem's
    default program (the only one, or the only one the file declares itself)."""
    if modes is not None and name is not None:
        raise click.UsageError("give either --program or --modes, not both")
    problem = load(Path(file))
    model = problem.model
    if modes is None and name is None and problem.default_program() is None:
        if not model.programs:
            raise click.UsageError(f"{printable(model.file)} has no program: give --modes \"(law, interrupt) ...\" or "
                                   "add one")
        raise click.UsageError(f"{printable(model.file)} has {len(model.programs)} programs; choose one with --program "
                               f"({', '.join(model.programs)})")
    if name is not None and name not in model.programs:
        have = ", ".join(model.programs) or "none"
        raise click.UsageError(f"no program '{printable(name)}' in {printable(model.file)} (programs: {have})")
    try:
        return problem, problem.program(modes if modes is not None else name, label="--modes")
    except UsageError as err:
        raise click.UsageError(err.message) from None


def parse_x0(text: str | None, n: int):
    """The start state of --x0 ("1,1" or "[1, 1]"): n finite numbers."""
    if text is None:
        return None
    try:
        values = [float(v) for v in text.replace("[", "").replace("]", "").split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"'{printable(text)}' is not a list of numbers such as 1,1",
                                 param_hint="--x0") from None
    if len(values) != n:
        raise click.BadParameter(f"the system has {n} state components, got {len(values)}", param_hint="--x0")
    if not all(math.isfinite(v) for v in values):
        raise click.BadParameter(f"'{printable(text)}': every component must be a finite number", param_hint="--x0")
    return values


__all__ = ["CONTEXT", "POSITIVE", "SEED", "check_includable", "check_outputs", "compile_notices", "emit_program",
           "learning_options", "load", "load_program", "parse_x0", "plot_to"]
