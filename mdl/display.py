"""Rich results in a notebook: the problem's summary, the results' pictures, IPython's formatters.

A result's own ``_repr_html_`` (mdl/base/html.py blocks) is written from its fields at its
own stage, so it has no picture: a run does not know the problem it ran on, and a picture
needs the problem (its model, its compiled system) and mdl/plot, a stage above it.  The
public API knows the problem: ``Problem.run``, ``learn``, ``analyse`` and ``refine`` note
each result they return here (``noted``: by identity, for as long as the result lives,
nothing added to the result), and the HTML formatters that ``register`` installs for the
result types add the picture when the result's problem is known.  ``import mdl`` inside a
running IPython (a notebook's kernel) registers them, and so does ``%load_ext mdl``.
Nothing here imports IPython: the shell is handed in.
"""

from __future__ import annotations

import io
import re
import weakref

import numpy as np

from .base import html
from .base.errors import MdlError
from .base.numbers import exact, vec

# id(result) -> (a weak reference to it, its problem); an entry goes when its result does.
_ORIGINS: dict[int, tuple[weakref.ref, object]] = {}
_FAMILY = re.compile(r"(\w+)\[(\d+)\]\Z")


def noted(result, problem):
    """``result``, remembered as made by ``problem`` (the public API's results)."""
    key = id(result)
    _ORIGINS[key] = (weakref.ref(result, lambda _ref: _ORIGINS.pop(key, None)), problem)
    return result


def origin(result):
    """The problem that made ``result``, or None when it was made below the public API."""
    ref, problem = _ORIGINS.get(id(result), (None, None))
    return problem if ref is not None and ref() is result else None


def _result_types() -> tuple[type, ...]:
    from .analysis.refine import RefineResult
    from .analysis.robust import RobustReport
    from .learn.learner import LearnResult
    from .sim.run_program import Trace

    return Trace, LearnResult, RobustReport, RefineResult


def figure(problem, result):
    """The picture of a result of ``problem``, as ``mdl run|learn|robust|refine --plot``
    draws it: a matplotlib Figure (made without pyplot)."""
    Trace, LearnResult, RobustReport, RefineResult = _result_types()
    if isinstance(result, Trace):
        return problem.plot(result)
    if isinstance(result, LearnResult):
        return problem.plot(result.trace)
    if isinstance(result, RobustReport):
        from .plot.robust import plot_robust

        return plot_robust(problem.model, result, system=problem.system)
    if isinstance(result, RefineResult):
        from .plot.refine import plot_refine

        trace, checked = result.rerun(problem.path)
        return plot_refine(problem.model, result.trace_before, checked, trace, system=problem.system)
    raise TypeError(f"no picture of a {type(result).__name__}")


def png(fig) -> bytes:
    """The Figure as PNG bytes, laid out as the ``--plot`` files are."""
    from .plot.trace import render

    buf = io.BytesIO()
    render(fig, buf, "png")
    return buf.getvalue()


def result_html(result) -> str:
    """A result's own HTML, with its picture below when its problem is known."""
    own = result._repr_html_()
    problem = origin(result)
    if problem is None:
        return own
    try:
        return own + html.image(png(figure(problem, result)), f"the picture of the {type(result).__name__}")
    except MdlError as err:  # a run that cannot be drawn still shows its numbers
        return own + html.notes("warning", [f"no picture: {err.message}"])


def problem_html(problem) -> str:
    """A problem in a notebook: its system, constants, laws, interrupts, modes, cost, programs."""
    m = problem.model
    s = m.system
    states = ", ".join(f"{v.name} = {_value(s.x0[v.start:v.start + v.size], v.shape)}" for v in s.states)
    inputs = ", ".join(v.name + (f"[{v.size}]" if v.shape else "") for v in s.inputs)
    rows = [("system", f"{s.kind}, {s.n} state{'s' * (s.n != 1)}: {states}" + (f"; inputs {inputs}" if inputs else ""))]
    if m.consts:
        rows.append(("constants", ", ".join(f"{k} = {_value(v, np.shape(v))}" for k, v in m.consts.items())))
    rows += [("laws", ", ".join(families(list(m.laws)))), ("interrupts", ", ".join(families(list(m.interrupts)))),
             ("modes", f"{len(m.modes)}: " + ", ".join(_mode_groups(m.modes)))]
    rows.append(("cost", _cost_text(m)))
    worlds = [f"grid {k} ({g.cells.shape[0]} x {g.cells.shape[1]})" for k, g in m.grids.items()]
    worlds += [f"obstacle {k} ({len(o.polygons)} shape{'s' * (len(o.polygons) != 1)})" for k, o in m.obstacles.items()]
    if worlds:
        rows.append(("worlds", ", ".join(worlds)))
    rows.append(("programs", ", ".join(m.programs) or "none"))
    rows.append(("learn", f"horizon {m.learn.horizon}, method {m.learn.method}, seed {m.learn.seed}"))
    where = f" ({problem.path})" if problem.path else ""
    return html.box(f"problem {html.esc(m.name or '(unnamed)')}{html.esc(where)}", html.facts(rows))


def _cost_text(model) -> str:
    """The problem's cost block as written (``terminal: norm(x)``), wherever it is declared."""
    from .lang import ast
    from .lang.parser import parse
    from .lang.printer import expr_text

    for file, text in model.sources.items():
        for item in (model.module if file == model.file else parse(text, file)).items:
            if isinstance(item, ast.Cost):
                return "; ".join(f"{i.key}: {expr_text(i.expr)}" + (f" per {i.per}" if i.per else "")
                                 for i in item.items)
    return "none"


def _value(v, shape) -> str:
    v = np.asarray(v, dtype=float)
    return exact(float(v.reshape(-1)[0])) if not shape else vec(v.reshape(-1)) if len(shape) == 1 else \
        "[" + ", ".join(vec(row) for row in v) + "]"


def families(keys: list[str]) -> list[str]:
    """``xi1[1], xi1[2], xi1[3], k1`` -> ``xi1[1..3], k1``: a family's members in one range
    when their indices run on by one, else each as it is."""
    out: list[str] = []
    runs: list[tuple[str, int, int]] = []  # (base, first, last) of the family being read
    for key in keys:
        f = _FAMILY.match(key)
        if f and runs and runs[-1][0] == f.group(1) and int(f.group(2)) == runs[-1][2] + 1:
            runs[-1] = (f.group(1), runs[-1][1], int(f.group(2)))
            out[-1] = f"{f.group(1)}[{runs[-1][1]}..{runs[-1][2]}]"
            continue
        runs.append((f.group(1), int(f.group(2)), int(f.group(2))) if f else ("", 0, -2))
        out.append(key)
    return out


def _mode_groups(modes) -> list[str]:
    """The modes as their declarations read: ``(k1, xi1[1..5])`` for a law with a range of
    one interrupt family, named modes by name."""
    groups: list[tuple[str, str, list[str]]] = []  # (law, interrupt family, interrupts)
    for mode in modes:
        family = mode.interrupt.key.split("[", 1)[0]
        if mode.name is None and groups and groups[-1][:2] == (mode.law.key, family):
            groups[-1][2].append(mode.interrupt.key)
        else:
            groups.append(("", "", [mode.name]) if mode.name else (mode.law.key, family, [mode.interrupt.key]))
    return [f"({law}, {key})" if law else key for law, _, keys in groups for key in families(keys)]


def _figure_shown(formatter) -> bool:
    """Whether a PNG formatter for matplotlib's Figure is there already (an inline backend's)."""
    if ("matplotlib.figure", "Figure") in formatter.deferred_printers:
        return True
    import sys

    module = sys.modules.get("matplotlib.figure")
    if module is None:
        return False
    try:
        formatter.lookup_by_type(module.Figure)
    except KeyError:
        return False
    return True


def register(shell) -> None:
    """Show mdl's results with their pictures in ``shell`` (an IPython shell), and
    matplotlib Figures as pictures (mdl draws them without pyplot, which is what registers
    that otherwise); idempotent."""
    formatters = shell.display_formatter.formatters
    for cls in _result_types():
        formatters["text/html"].for_type(cls, result_html)
    if not _figure_shown(formatters["image/png"]):
        formatters["image/png"].for_type_by_name("matplotlib.figure", "Figure", png)


__all__ = ["families", "figure", "noted", "origin", "png", "problem_html", "register", "result_html"]
