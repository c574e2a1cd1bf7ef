"""mdl check, mdl fmt and mdl lsp: the commands that read MDL as text (a file or stdin)."""

from __future__ import annotations

import difflib
import sys

import click

from .. import ExitCode, MdlError
from ..base.files import write_atomic
from ..base.shown import printable
from .shell import CONTEXT

STDIN = "-"
STDIN_NAME = "<stdin>"


def _report(err: MdlError) -> None:
    click.echo(err.render(), err=True)


def _read_stdin() -> bytes:
    return sys.stdin.buffer.read() if hasattr(sys.stdin, "buffer") else sys.stdin.read().encode("utf-8")


@click.command("check", context_settings=CONTEXT)
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False, allow_dash=True))
@click.option("-q", "--quiet", is_flag=True, help="Print nothing for files that pass.")
def check_cmd(files: tuple[str, ...], quiet: bool) -> None:
    """Parse and check MDL files; report every error found and the warnings.

    Errors are printed as `file:line:col: error: message` with the source line and a
    caret, each statement with an error left out and the rest checked on; warnings as
    `file:line:col: warning: message`. `-` reads stdin. Exits 1 if any file has an error.

    \b
    Example:
      mdl check programs/planar.mdl programs/maze.mdl
      cat programs/planar.mdl | mdl check -
    """
    from .. import diagnose

    failed = False
    for f in files:
        found = diagnose(_read_stdin(), file=STDIN_NAME) if f == STDIN else diagnose(path=f)
        for d in found.errors + found.warnings:  # errors first: the first line is the first error
            click.echo(d.detail or d.render(), err=True)
        if found.errors:
            failed = True
            continue
        model = found.model
        if not quiet and model is not None:
            s = model.system
            click.echo(
                f"{STDIN_NAME if f == STDIN else printable(f)}: ok: {s.kind} system, {s.n} state{'s' * (s.n != 1)}, "
                f"{len(model.modes)} mode{'s' * (len(model.modes) != 1)}, "
                f"{len(model.programs)} program{'s' * (len(model.programs) != 1)}"
            )
    sys.exit(ExitCode.BAD_INPUT if failed else ExitCode.OK)


@click.command("fmt", context_settings=CONTEXT)
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False, allow_dash=True))
@click.option("--check", "check_only", is_flag=True, help="Change nothing; exit 1 if a file is not canonical.")
@click.option("--diff", is_flag=True, help="Print a unified diff instead of rewriting.")
@click.option("--stdout", "to_stdout", is_flag=True, help="Print the canonical text instead of rewriting.")
def fmt_cmd(files: tuple[str, ...], check_only: bool, diff: bool, to_stdout: bool) -> None:
    """Rewrite MDL files in canonical form, keeping comments.

    Formatting is idempotent and parsing the output gives back the same syntax tree.
    Only syntax is checked; `mdl check` checks meaning. `-` reads stdin and writes the
    canonical text to stdout.

    \b
    Example:
      mdl fmt programs/*.mdl
      mdl fmt --check programs/*.mdl   # for CI
      mdl fmt - < programs/maze.mdl > clean.mdl
    """
    from .. import format as format_module
    from .. import parse, parse_file

    status = ExitCode.OK
    for f in files:
        try:
            module = parse(_read_stdin(), STDIN_NAME) if f == STDIN else parse_file(f)
        except MdlError as err:
            _report(err)
            status = ExitCode.BAD_INPUT
            continue
        new = format_module(module)
        if to_stdout or (f == STDIN and not (check_only or diff)):
            click.echo(new, nl=False)
            continue
        if new == module.source:
            continue
        if diff:
            click.echo("".join(difflib.unified_diff(
                module.source.splitlines(True), new.splitlines(True), printable(f), printable(f) + " (formatted)")),
                nl=False)
        if check_only or diff:
            click.echo(f"would reformat {STDIN_NAME if f == STDIN else printable(f)}", err=True)
            status = ExitCode.BAD_INPUT
        else:
            try:
                write_atomic(f, new)
            except OSError as err:
                click.echo(f"{printable(f)}: error: cannot write: {err.strerror or err}", err=True)
                status = ExitCode.RUNTIME
                continue
            click.echo(f"reformatted {printable(f)}", err=True)
    sys.exit(status)


@click.command("lsp", context_settings=CONTEXT)
@click.option("--stdio", is_flag=True, help="Accepted for clients that pass it: stdio is the one transport.")
def lsp_cmd(stdio: bool) -> None:
    """Run the MDL language server on stdin and stdout (for editors).

    Diagnostics (as mdl check), formatting (as mdl fmt), hover, go to definition and
    references, completion, the outline, a "run" lens on each program and a "learn" lens
    on the modes. Needs the lsp extra: pip install 'mdl[lsp]'.
    """
    try:
        from ..lsp.server import serve
    except ImportError as err:  # pygls is the lsp extra
        missing = (err.name or "pygls").split(".")[0]
        click.echo(f"error: mdl lsp needs the lsp extra ({missing} is missing): pip install 'mdl[lsp]'", err=True)
        sys.exit(ExitCode.RUNTIME)
    serve()


__all__ = ["check_cmd", "fmt_cmd", "lsp_cmd"]
