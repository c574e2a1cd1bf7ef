"""The public Python API: load a problem once, then run, learn and analyse it.

A ``Problem`` is a file parsed, checked and compiled once; every run, learn and analysis
of it reuses what was compiled, so a notebook that edits a constant and loads again pays
milliseconds, not a compile.  The command line (mdl/ui/cli.py) is a shell over exactly
these calls.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .base.arguments import expect, kind, path_like, state, whole
from .base.errors import MdlError, Span, UsageError
from .base.files import why_no_picture
from .base.shown import printable
from .base.stopping import Budget
from .display import noted
from .lang import ast
from .lang.parser import parse
from .lang.printer import format_module
from .model.checker import check
from .model.ir import Model, ModeModel, ProgramModel

if TYPE_CHECKING:
    from .analysis.refine import RefineResult
    from .analysis.robust import RobustReport
    from .learn.learner import LearnResult
    from .learn.starts import OverStarts
    from .sim.compile.compiled_system import CompiledSystem
    from .sim.run_program import Trace

MODES_PREFIX = "program __modes__ = "
Program = ProgramModel | Sequence[ModeModel] | str | None


def load(source: str | os.PathLike, *, file: str | None = None) -> Problem:
    """A problem from an ``.mdl`` file or from MDL text: parsed and checked.

    Parameters
    ----------
    source : str or path-like
        A path (a ``pathlib.Path``, or a one-line string ending in ``.mdl``), or MDL text.
    file : str, optional
        The name diagnostics give text (default ``<string>``); its folder is where the
        text's includes are looked for.

    Raises
    ------
    MdlError
        The file cannot be read, or does not parse or check (``err.render()`` gives the
        ``file:line:col: error:`` diagnostic with its caret).
    TypeError
        ``source`` is not a str or a path, ``file`` not a str.
    """
    expect(source, "source", (str, os.PathLike), "a path or MDL text (str)")
    if file is not None:
        expect(file, "file", str, "a name for the text (str)")
    if isinstance(source, os.PathLike) or (isinstance(source, str) and "\n" not in source
                                           and source.strip().endswith(".mdl")):
        path = str(source)
        return Problem(check(path=path), path)
    return Problem(check(source, file=file or "<string>"), None)


def _modes_only(module: ast.Module, label: str) -> None:
    """A mode string is one program's modes: a statement after them (an ``include``, a
    ``simulate { }``, a second program) would be read and applied as part of the file."""
    if len(module.items) > 1:  # (the first is the program the prefix opens)
        extra = module.items[1]
        raise UsageError(f"{label} takes modes only, such as \"(k1, xi1[3]) (k2, xi2[5])\", not a statement "
                         f"({type(extra).__name__.lower()})", extra.span)


class Problem:
    """A checked problem, compiled once.

    Attributes
    ----------
    model : Model
        The checked model (names resolved, families expanded, expressions typed).
    path : str or None
        The file it was loaded from.
    """

    def __init__(self, model: Model, path: str | None = None):
        self.model = model
        self.path = path
        self._system: CompiledSystem | None = None

    def __repr__(self) -> str:
        s = self.model.system
        return (f"<Problem {self.model.name or self.path or '<string>'}: {s.kind}, {s.n} states, "
                f"{len(self.model.modes)} modes, programs {list(self.model.programs)}>")

    def _repr_html_(self) -> str:
        from .display import problem_html

        return problem_html(self)

    @property
    def system(self) -> CompiledSystem:
        """The compiled model (machine code of its modes, numpy closures), built once."""
        if self._system is None:
            from .sim.compile.compiled_system import CompiledSystem

            self._system = CompiledSystem(self.model)
        return self._system

    def default_program(self) -> ProgramModel | None:
        """The program to run when none is named: the only one, or else the only one the
        main file declares itself (a learned program beside its problem's own); None when
        there is none or the choice is not clear."""
        m = self.model
        if len(m.programs) == 1:
            return next(iter(m.programs.values()))
        own = [i.name for i in getattr(m.module, "items", ()) if isinstance(i, ast.Program)]
        return m.programs[own[0]] if len(own) == 1 and own[0] in m.programs else None

    def program(self, spec: Program = None, *, label: str = "<modes>") -> ProgramModel | tuple[ModeModel, ...]:
        """The program ``spec`` names.

        ``None``: the ``default_program``; a name of one of its programs; a mode string
        such as ``"(k1, xi1[3]) (k2, xi2[5])"`` (checked against the file, its errors
        pointing into the string, named ``label``); or a sequence of modes.
        """
        m = self.model
        if spec is None:
            if self.default_program() is not None:
                return self.default_program()
            if not m.programs:
                raise UsageError(f"{m.file} has no program: give a mode string \"(law, interrupt) ...\" or add one")
            raise UsageError(f"{m.file} has {len(m.programs)} programs; choose one ({', '.join(m.programs)})")
        if isinstance(spec, ProgramModel):
            return spec
        if not isinstance(spec, str):
            if isinstance(spec, Sequence) and all(isinstance(mode, ModeModel) for mode in spec):
                return tuple(spec)
            raise TypeError(f"program must be a program's name, a mode string, a ProgramModel or a sequence of "
                            f"modes (ModeModel), got {kind(spec)}")
        if spec in m.programs:
            return m.programs[spec]
        if "(" not in spec and spec.isidentifier():
            have = ", ".join(m.programs) or "none"
            raise UsageError(f"no program '{spec}' in {m.file} (programs: {have})")
        return self._mode_string(spec, label)

    def _mode_string(self, text: str, label: str) -> ProgramModel:
        try:
            _modes_only(parse(MODES_PREFIX + text, file=label), label)
            if self.path is not None:
                model = check(path=self.path, extra=(MODES_PREFIX + text, label))
            else:
                model = check(self.model.sources.get(self.model.file, ""), file=self.model.file,
                              extra=(MODES_PREFIX + text, label))
        except MdlError as err:
            if err.span is not None and err.span.file == label:
                # Point into the mode string itself, not the statement made around it.
                shift = len(MODES_PREFIX)
                sp = err.span
                err.span = Span(label, 1, max(1, sp.column - shift), 1, max(2, sp.end_column - shift))
                err.source = text
            raise
        return model.programs["__modes__"]

    def run(self, program: Program = None, x0=None, *, time_limit: float | None = None,
            budget: Budget | None = None) -> Trace:
        """Run a program (see ``program``) from x0 (default: the file's); returns its Trace.

        ``time_limit`` (wall-clock seconds) or a ``Budget`` ends a run that takes longer with
        cause ``deadline``.  A run ending in chi-infinity is a Trace with status "incomplete".
        """
        from .sim.run_program import simulate

        budget = _budget(budget, time_limit)
        start = None if x0 is None else state(x0, self.model.system.n)
        return noted(simulate(self.model, self.program(program), start, system=self.system, budget=budget), self)

    def learn(self, *, horizon: int | None = None, method: str | None = None, seed: int | None = None,
              max_states: int | None = None, time_limit: float | None = None, budget: Budget | None = None,
              progress=None, cluster: str | None = None, starts=None, objective: str | None = None) -> LearnResult:
        """Learn the optimal program of at most ``horizon`` modes (default: the file's
        ``learn { }`` settings); returns a LearnResult (``program_text()``, ``to_json()``).

        ``time_limit`` or a ``Budget`` stops it early with the best program so far.
        ``cluster="ray"`` (or ``"ray://HOST:PORT"``) expands the frontiers on a Ray
        cluster (the ``ray`` extra), with the same result.  ``starts`` (see
        ``start_set``) learns the one program best over a set of starts, by
        ``objective`` ``"mean"`` (the default) or ``"max"``; the result's ``cost`` is
        then that objective, ``over`` its cost per start, ``nominal`` the single-start
        optimum's over the same starts.
        """
        from .learn.learner import learn

        budget = _budget(budget, time_limit)
        if progress is not None and not callable(progress):
            raise TypeError(f"progress must be a function (phase, done, tick), got {kind(progress)}")
        return noted(learn(self.model, horizon, method, seed, max_states, progress, budget, system=self.system,
                           cluster=cluster, starts=self.start_set(starts), objective=objective), self)

    def start_set(self, spec=None, *, label: str = "starts"):
        """A start set of this problem's state: ``None`` (the file's ``learn.starts``, or
        none), a ``StartSet``, MDL text as in the file (``"box([0.9, 0.9], [1.1, 1.1],
        64)"``), or an array of points (K, n). UsageError when it does not fit the state."""
        from .model.ir import StartSet
        from .model.start_set import checked, starts_from_text

        n = self.model.system.n
        if spec is None:
            return None
        if isinstance(spec, str):
            return starts_from_text(spec, n, label)
        if not isinstance(spec, StartSet):
            try:
                points = np.asarray(spec, dtype=float)
            except (TypeError, ValueError):
                raise TypeError(f"starts is a StartSet, MDL text or an array of points, got {kind(spec)}") from None
            spec = StartSet(points=points.reshape(-1, 1) if n == 1 and points.ndim == 1 else points.copy())
        return checked(spec, n)

    def evaluate(self, program: Program = None, *, starts=None, objective: str | None = None,
                 seed: int | None = None) -> OverStarts:
        """A program's costs over a start set (``mdl robust --starts``): each start run as
        ``run(program, x0=start)`` runs it, and their objective (``"mean"`` or ``"max"``;
        default the file's ``learn.objective``). ``starts`` as in ``start_set`` (default:
        the file's ``learn.starts``); a box's points are drawn with ``seed`` (default
        ``learn.seed``). Returns an OverStarts (``costs``, ``value``, ``summary()``,
        ``to_dict()``)."""
        from .learn.product import OBJECTIVES
        from .learn.starts import evaluate

        chosen = self.start_set(starts) or self.model.learn.starts
        if chosen is None:
            raise UsageError(f"{self.model.file} has no learn.starts: give a start set")
        objective = self.model.learn.objective if objective is None else objective
        if objective not in OBJECTIVES:
            raise UsageError(f"the objective is 'mean' or 'max', got {objective!r}")
        seed = self.model.learn.seed if seed is None else whole(seed, "seed", 0)
        return evaluate(self.model, self.program(program), chosen.resolve(seed), objective, self.system)

    def include_path(self, out: str | None = None) -> str:
        """How a text written to ``out`` (None: not known, a pipe) includes this problem's
        file: relative to ``out``'s folder, or absolute. UsageError when the path cannot be
        written in an MDL include (a quote, a line end, a control character)."""
        from .learn.emit import include_path

        if self.path is None:
            raise UsageError("a problem loaded from text has no file to include")
        return include_path(self.path, out)

    def program_name(self, name: str | None = None) -> str:
        """The name a learned program of this problem gets: ``name`` if the problem does not
        declare it (UsageError otherwise), else ``best``, or ``best_2``, ... when taken."""
        from .learn.emit import program_name

        return program_name(self.model.names, None if name is None else expect(name, "name", str, "a name (str)"))

    def analyse(self, program: Program = None, *, x0=None, radius: float = 1e-3, samples: int = 200,
                optimality: int = 0, horizon: int | None = None, seed: int | None = None) -> RobustReport:
        """Appendix A for one program: see ``mdl.analyse``."""
        from .analysis.robust import analyse

        rng = _rng(self.model, seed)
        start = None if x0 is None else state(x0, self.model.system.n)
        horizon = None if horizon is None else whole(horizon, "horizon", 1)
        return noted(analyse(self.model, self.program(program), radius, samples, rng, start,
                             optimality_samples=optimality, horizon=horizon, system=self.system), self)

    def refine(self, program: Program = None, *, starts: int = 1, free: bool = False, seed: int | None = None,
               iterations: int | None = None) -> RefineResult:
        """Tune the thresholds of a program's interrupts, its structure kept: see ``mdl.refine``."""
        from .analysis.refine import MAX_ITERATIONS, refine

        rng = _rng(self.model, seed)
        return noted(refine(self.model, self.program(program), rng, starts=starts, free=free,
                            max_iterations=MAX_ITERATIONS if iterations is None else iterations, system=self.system),
                     self)

    def format(self) -> str:
        """The main file in canonical form (``mdl fmt``), comments kept."""
        return format_module(self.model.module)

    def plot(self, trace: Trace, path: str | os.PathLike | None = None, *, ax=None, over=None):
        """Draw a run (a Trace of this problem) into ``ax`` or a new figure, and to a PNG or
        SVG file when ``path`` is given; returns the matplotlib Figure.  ``over`` (a
        learn result's ``over``, or ``evaluate``'s) draws the program's runs from every
        start of a start set under it."""
        from .plot.trace import plot_trace
        from .sim.run_program import Trace

        expect(trace, "trace", Trace, "a Trace (what Problem.run gives)")
        if path is not None:
            why = why_no_picture(path_like(path, "path"))
            if why is not None:
                raise UsageError(f"cannot draw to '{printable(str(path))}': {why}")
        return plot_trace(self.model, trace, path, ax=ax, system=self.system, over=over)


def write_graph(result: LearnResult, out, fmt: str = "dot", name: str | None = None) -> tuple[int, int]:
    """Write the machine a learn result explored to the text stream ``out``, as ``mdl
    graph`` does: ``fmt`` "dot" (for Graphviz; MdlError past what DOT can draw), "graphml"
    or "json" (networkx node-link), both streamed block by block. Returns (nodes, edges)."""
    from .learn import dot, graph

    m = graph.machine(result, name)
    if fmt == "dot":
        out.write(dot.to_dot(m))
        nodes, edges, _chi = graph.counts(m)
        return nodes, edges
    if fmt not in ("graphml", "json"):
        raise UsageError(f"the graph's format is dot, graphml or json, got {fmt!r}")
    return (graph.write_graphml if fmt == "graphml" else graph.write_json)(m, out)


def _budget(budget: Budget | None, time_limit: float | None) -> Budget | None:
    """The budget of a run or a learning: the one given, or one of ``time_limit`` seconds
    (0, NaN or a negative limit a usage error, not no limit)."""
    if budget is not None:
        return expect(budget, "budget", Budget, "a Budget (mdl.base.stopping)")
    return Budget(time_limit) if time_limit is not None else None


def _rng(model: Model, seed: int | None) -> np.random.Generator:
    """The one generator of an analysis, from ``seed`` (a whole number from 0) or the
    file's ``learn.seed``: a negative seed is a usage error, not numpy's ValueError."""
    return np.random.default_rng(model.learn.seed if seed is None else whole(seed, "seed", 0))


def analyse(problem: Problem | str | os.PathLike, program: Program = None, **options) -> RobustReport:
    """Appendix A: how a program's final state depends on its start.

    The sensitivity dx_f/dx0 through every switch, a transversality margin per switch, a
    Monte-Carlo check of the linear prediction (``samples`` starts within ``radius``) and,
    with ``optimality`` > 0, exact re-solves from that many perturbed starts.  ``problem``
    is a Problem or what ``load`` takes; ``options`` are those of ``Problem.analyse``.
    """
    if not isinstance(problem, Problem):
        problem = load(problem)
    return problem.analyse(program, **options)


def refine(problem: Problem | str | os.PathLike, program: Program = None, **options) -> RefineResult:
    """Polish a learned program: the thresholds of its interrupts tuned for a lower cost.

    One threshold per comparison of each mode's interrupt, within the range its family
    spans (``free=True``: anywhere); L-BFGS-B on the exact gradient (flow Jacobians and the
    switching-time derivative -(dg/da)/(L_f g)) from the program's values and ``starts - 1``
    random ones (``seed``), the switching structure kept; discrete systems search the
    neighbouring whole numbers of ``steps`` thresholds.  Returns a RefineResult
    (``cost``, ``values``, ``program_text()``, ``to_json()``).  ``options`` are those of
    ``Problem.refine``.
    """
    if not isinstance(problem, Problem):
        problem = load(problem)
    return problem.refine(program, **options)


__all__ = ["Problem", "analyse", "load", "refine", "write_graph"]
