"""The ``mdl graph`` command: the machine mdl learns on, as DOT (drawn by Graphviz), GraphML or JSON."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import click

from .. import ExitCode, MdlRuntimeError
from ..base.files import atomic_open, replacing
from ..base.shown import printable
from .shell import CONTEXT, check_outputs, learning_options, load

FORMATS = {".dot": "dot", ".gv": "dot", ".graphml": "graphml", ".xml": "graphml", ".json": "json"}
PICTURES = (".png", ".svg", ".pdf")  # drawn from the DOT text by Graphviz
DOT_SECONDS = 600  # Graphviz on the largest graph it is given (DOT_MAX_NODES nodes) takes well under this


def draw(text: str, path: str | os.PathLike) -> None:
    """Draw DOT text to a PNG, SVG or PDF file with Graphviz's ``dot`` (atomically).

    Raises
    ------
    MdlRuntimeError
        Graphviz is not installed, or ``dot`` failed.
    """
    shown = Path(path)
    dot = shutil.which("dot")
    if dot is None:
        raise MdlRuntimeError(f"cannot draw {shown}: Graphviz's dot program is not installed "
                              "(apt-get install graphviz, brew install graphviz, or graphviz.org); "
                              f"-o {shown.with_suffix('.dot').name} writes the DOT text instead")
    with replacing(path, shown.suffix) as where:
        try:
            done = subprocess.run([dot, f"-T{shown.suffix[1:].lower()}", "-o", where], input=text.encode("utf-8"),
                                  capture_output=True, timeout=DOT_SECONDS, check=False)
        except subprocess.TimeoutExpired:
            raise MdlRuntimeError(f"Graphviz's dot took more than {DOT_SECONDS} s on {shown}; lower the horizon with "
                                  "-N") from None
        if done.returncode != 0:
            why = done.stderr.decode("utf-8", "replace").strip().splitlines()
            raise MdlRuntimeError(f"Graphviz's dot could not draw {shown}: "
                                  f"{why[0] if why else f'exit {done.returncode}'}")


def output_format(fmt: str | None, output: str | None) -> str:
    """The format to write: --format, else what the -o file's suffix says, else DOT."""
    suffix = Path(output).suffix.lower() if output else ""
    if suffix in PICTURES:
        if fmt not in (None, "dot"):
            raise click.UsageError(f"{printable(output)} is a picture, drawn from DOT: --format {fmt} cannot be drawn")
        return "dot"
    return fmt or FORMATS.get(suffix, "dot")


@click.command("graph", context_settings=CONTEXT)
@click.argument("file", type=click.Path(dir_okay=False))
@learning_options("How the program is learned (default: learn.method).")
@click.option("--format", "fmt", type=click.Choice(["dot", "graphml", "json"]),
              help="dot (Graphviz), graphml, or json (networkx node-link); default: from -o's suffix, else dot.")
@click.option("-o", "--output", type=click.Path(dir_okay=False),
              help="Write here (atomically): .dot/.gv, .graphml, .json, or .png/.svg/.pdf drawn by Graphviz.")
@click.option("-q", "--quiet", is_flag=True, help="No summary on stderr.")
def graph_cmd(file, horizon, method, seed, max_states, fmt, output, quiet) -> None:
    """The state machine mdl learns on, as a graph.

    Learns FILE as `mdl learn` does, then writes the layered machine it explored: a node
    per (state, depth) with its state, terminal cost, goal flag and optimal cost-to-go; an
    edge per (node, mode) pair with duration, cost, cause, no-op and chi-infinity marked;
    the learned program's path flagged (red in DOT); chi-infinity one sink node. DOT is
    refused past 2000 nodes (lower -N, or write GraphML or JSON, which are streamed at any
    size). Without -o the text goes to stdout.

    \b
    Example:
      mdl graph programs/planar.mdl -N 2 -o planar_machine.png
      mdl graph programs/planar.mdl -o planar.graphml
      mdl graph programs/maze45.mdl --format json > maze45.json
    """
    from .. import write_graph

    fmt = output_format(fmt, output)
    problem = load(Path(file))
    check_outputs(problem, output, stdout=not output)
    result = problem.learn(horizon=horizon, method=method, seed=seed, max_states=max_states)
    name = problem.model.name or Path(file).stem
    picture = bool(output) and Path(output).suffix.lower() in PICTURES
    try:
        if fmt == "dot":
            text = io.StringIO()
            nodes, edges = write_graph(result, text, "dot", name)
            if picture:
                draw(text.getvalue(), output)
            elif output:
                with atomic_open(output) as fh:
                    fh.write(text.getvalue())
            else:
                click.echo(text.getvalue(), nl=False)
        elif output:
            with atomic_open(output) as fh:
                nodes, edges = write_graph(result, fh, fmt, name)
        else:
            nodes, edges = write_graph(result, _UntilReaderGone(sys.stdout), fmt, name)
    except BrokenPipeError:
        # The reader of stdout stopped (| head): no more to write; the code is the work's.
        sys.exit(ExitCode.RUNTIME if result.stopped is not None else ExitCode.OK)
    except OSError as err:
        raise click.FileError(printable(output or "<stdout>"), hint=err.strerror or str(err)) from None
    if not quiet:
        where = f"wrote {printable(output)}" if output else f"{fmt} on stdout"
        program = " ".join(m.name or m.key for m in result.program) or "(empty)"
        depth = len(result.layers.depth) - 1 if result.layers is not None else result.horizon
        click.echo(f"{where}: {nodes} nodes, {edges} edges ({printable(name)}, N = {depth}; "
                   f"program {program})", err=True)
    if result.stopped is not None:
        click.echo(f"incomplete: {printable(result.message)}; the graph is the part explored", err=True)
        sys.exit(ExitCode.RUNTIME)
    sys.exit(ExitCode.OK)


class _UntilReaderGone:
    """A stream for the graph writers that ends a streamed graph once stdout's reader has
    gone (mdl.ui.cli's stdout then swallows the rest): a million nodes need not be written
    to the null device."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text: str) -> int:
        n = self._stream.write(text)
        if getattr(self._stream, "gone", False):
            raise BrokenPipeError("stdout's reader has gone")
        return n


__all__ = ["draw", "graph_cmd", "output_format"]
