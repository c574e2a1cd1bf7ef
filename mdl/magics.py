"""``%%mdl`` cells: MDL text in a notebook, checked, run, learned, analysed or refined.

``%load_ext mdl`` loads this (``mdl.load_ipython_extension``).  A cell::

    %%mdl learn -N 5 --as p
    problem planar
    ...

is checked like ``mdl check`` (every error and warning, each ``<cell>:line:col:`` with its
source line and caret, printed on stderr: never a traceback), then loaded as a
``Problem`` (bound to ``p`` with ``--as p``) and, by the action, learned, run, analysed or
refined; the cell's value is the result, shown with its picture (mdl/display.py) and kept
in ``_`` and ``Out``.  Bad options are IPython's usage errors (one line, no traceback).
"""

from __future__ import annotations

import shlex
import sys

from IPython.core.error import UsageError as MagicUsageError
from IPython.core.magic import Magics, cell_magic, magics_class
from IPython.core.magic_arguments import argument, magic_arguments

from .api import Problem, load
from .base.errors import MdlError
from .display import register
from .model.diagnose import diagnose

CELL = "<cell>"  # the file name the diagnostics of a cell give
ACTIONS = ("check", "run", "learn", "robust", "refine")


def _x0(text: str | None):
    """``1,1`` or ``[1, 1]`` or ``1 1`` -> a list of floats."""
    if text is None:
        return None
    parts = text.strip().strip("[]").replace(",", " ").split()
    try:
        return [float(p) for p in parts]
    except ValueError:
        raise MagicUsageError(f"--x0 is numbers separated by commas, e.g. --x0 1,1; got {text!r}") from None


def _act(problem: Problem, args):
    """The action of the cell on its loaded problem: its result (MdlError for bad input)."""
    program = args.modes or args.program
    if args.action == "check":
        return problem
    if args.action == "run":
        return problem.run(program, _x0(args.x0), time_limit=args.time_limit)
    if args.action == "learn":
        return problem.learn(horizon=args.horizon, method=args.method, seed=args.seed, time_limit=args.time_limit)
    if args.action == "robust":
        return problem.analyse(program, x0=_x0(args.x0), samples=args.samples, radius=args.radius, seed=args.seed)
    return problem.refine(program, starts=args.starts, seed=args.seed)


@magics_class
class MdlMagics(Magics):
    """The ``%%mdl`` cell magic."""

    @magic_arguments()
    @argument("action", nargs="?", default="check", choices=ACTIONS,
              help="check (default: the problem's summary), run, learn, robust or refine")
    @argument("--as", dest="name", metavar="NAME", help="bind the loaded Problem to NAME")
    @argument("--modes", help='the mode string to run, analyse or refine: "(k2, xi2[3]) (k1, xi1[3])"')
    @argument("--program", help="the program to run, analyse or refine, by name")
    @argument("--x0", help="the start state: 1,1")
    @argument("-N", "--horizon", type=int, help="learn: at most N modes")
    @argument("--method", choices=("q", "dp"), help="learn: Q-learning or exact DP")
    @argument("--seed", type=int, help="learn, robust, refine: the seed")
    @argument("--time-limit", type=float, help="run, learn: wall-clock seconds")
    @argument("--samples", type=int, default=200, help="robust: Monte-Carlo starts")
    @argument("--radius", type=float, default=1e-3, help="robust: the radius of the perturbed starts")
    @argument("--starts", type=int, default=1, help="refine: starting points")
    @cell_magic
    def mdl(self, line: str, cell: str):
        """MDL text: ``%%mdl [check|run|learn|robust|refine] [--as NAME] [options]``."""
        try:  # quotes as a shell reads them (IPython's own splitting keeps them in the value)
            args = self.mdl.parser.parse_args(shlex.split(line))
        except ValueError as err:
            raise MagicUsageError(f"%%mdl {line}: {err}") from None
        if args.name is not None and not args.name.isidentifier():
            raise MagicUsageError(f"--as takes a Python name, got {args.name!r}")
        found = diagnose(cell, file=CELL)
        for d in found.errors + found.warnings:  # errors first, as mdl check prints them
            print(d.detail or d.render(), file=sys.stderr)
        if found.errors:
            return None
        try:
            problem = load(cell, file=CELL)
            if args.name:
                self.shell.user_ns[args.name] = problem
            return _act(problem, args)
        except MdlError as err:
            print(err.render(), file=sys.stderr)
            return None


def load_extension(shell) -> None:
    """Register the magic and the result formatters in ``shell``."""
    shell.register_magics(MdlMagics)
    register(shell)


__all__ = ["ACTIONS", "CELL", "MdlMagics", "load_extension"]
