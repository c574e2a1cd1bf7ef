"""Live parameters: sliders over a problem's constants that re-learn or re-run at each change.

The core takes numbers as data (mdl/sim/tape.py): a problem whose constants changed is
checked again (milliseconds) and runs on the machine code compiled for its structure,
which is shared while the problem it came from is held (mdl/sim/native.py).  So moving a
slider costs a check and a learn (a tenth of a second or two for planar), never a compile:
``Interactive`` keeps the problem it showed last until the next one has run.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .api import Problem, load
from .base.errors import MdlError, UsageError
from .base.numbers import exact, short
from .lang import ast

ACTIONS = ("learn", "run")
STEPS = 100  # a slider's steps over its range, unless given


def scalar_constants(problem: Problem, names) -> dict[str, ast.Const]:
    """The main file's declarations of ``names``, each a constant that is a number.

    Raises
    ------
    UsageError
        A name that is not a constant of the main file, or a constant that is no number.
    """
    m = problem.model
    declared = {i.name: i for i in m.module.items if isinstance(i, ast.Const)}
    for name in names:
        if name not in declared:
            have = ", ".join(declared) or "none"
            where = " (it is declared in an included file)" if name in m.consts else ""
            raise UsageError(f"no constant '{name}' in {m.file}{where}; its constants: {have}")
        if np.shape(m.consts[name]) != ():
            raise UsageError(f"constant '{name}' is not a number (its shape is {np.shape(m.consts[name])})")
    return {name: declared[name] for name in names}


def with_constants(problem: Problem, **values: float) -> Problem:
    """``problem`` with constants of its main file set to ``values``, checked anew.

    The text is the problem's own with each constant's expression replaced by the number
    (``const M = 1`` -> ``const M = 1.5``), so every use of the constant, in other constants,
    families and expressions, follows; diagnostics point into that text.  A name that is
    not a constant of the main file, or a value that is not a finite number, is a
    UsageError.
    """
    declared = scalar_constants(problem, values)
    edits = []
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not math.isfinite(value):
            raise UsageError(f"constant '{name}' is set to a finite number, got {value!r}")
        edits.append((declared[name].expr.span, exact(float(value))))
    text = problem.model.module.source
    starts = np.cumsum([0] + [len(line) + 1 for line in text.split("\n")])
    for span, number in sorted(edits, key=lambda e: (e[0].line, e[0].column), reverse=True):
        a = starts[span.line - 1] + span.column - 1
        b = starts[span.end_line - 1] + span.end_column - 1
        text = text[:a] + number + text[b:]
    return load(text, file=problem.path or problem.model.file)


def interact(problem: Problem, *, action: str = "learn", program=None, horizon: int | None = None,
             method: str | None = None, seed: int | None = None, constants: dict | None = None,
             **ranges) -> Interactive:
    """Sliders over constants of ``problem``; at each change the problem is re-learned
    (``action="learn"``, with ``horizon``, ``method``, ``seed``) or ``program`` re-run
    (``action="run"``), and the result shown with its picture and cost.

    ``ranges`` are ``NAME=(low, high)`` or ``(low, high, step)`` for constants of the main
    file (a constant whose name is also an option here goes in ``constants={...}``).
    Whole-number bounds give a whole-number slider.  Returns an ``Interactive``: shown as
    its widgets; ``set(M=1.5)`` moves sliders in code, ``result`` is what is shown.
    """
    if action not in ACTIONS:
        raise UsageError(f"the action is 'learn' or 'run', got {action!r}")
    ranges = {**(constants or {}), **ranges}
    if not ranges:
        raise UsageError("name the constants to slide: interact(problem, M=(0.5, 2.0))")
    scalar_constants(problem, ranges)
    return Interactive(problem, ranges, action, program, {"horizon": horizon, "method": method, "seed": seed})


def _slider(name: str, spec, value: float):
    import ipywidgets as widgets

    if not isinstance(spec, (tuple, list)) or len(spec) not in (2, 3) or not spec[0] < spec[1]:
        raise UsageError(f"the range of '{name}' is (low, high) or (low, high, step) with low < high, got {spec!r}")
    low, high = spec[0], spec[1]
    whole = float(value).is_integer() and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool)
                                              for v in spec)
    step = spec[2] if len(spec) == 3 else (1 if whole else (high - low) / STEPS)
    kind = widgets.IntSlider if whole else widgets.FloatSlider
    options = {} if whole else {"readout_format": ".4g"}
    return kind(value=min(max(value, low), high), min=low, max=high, step=step, description=name,
                continuous_update=False, **options)


class Interactive:
    """Sliders, a status line and the result they show (an ipywidgets ``VBox``: ``widget``).

    Attributes
    ----------
    sliders : dict
        Constant name -> its slider.
    problem : Problem
        The problem with the sliders' values (what ``result`` came from).
    result : Trace or LearnResult
        What the last change computed.
    error : str or None
        The diagnostic of the last change, when it failed (the last result stays shown).
    """

    def __init__(self, problem: Problem, ranges: dict, action: str, program, options: dict):
        import ipywidgets as widgets

        self.base, self.action, self.program, self.options = problem, action, program, options
        self.sliders = {k: _slider(k, spec, float(problem.model.consts[k])) for k, spec in ranges.items()}
        self.status = widgets.HTML()
        self.output = widgets.Output()
        self.widget = widgets.VBox([widgets.HBox(list(self.sliders.values())), self.status, self.output])
        self.problem, self.result, self.error, self.seconds = problem, None, None, math.nan
        for s in self.sliders.values():
            s.observe(lambda _change: self.update(), names="value")
        self.update()

    def values(self) -> dict[str, float]:
        return {k: s.value for k, s in self.sliders.items()}

    def set(self, **values: float) -> None:
        """Move sliders as a reader would (each move recomputes, as in the notebook)."""
        for k, v in values.items():
            if k not in self.sliders:
                raise UsageError(f"no slider '{k}' (sliders: {', '.join(self.sliders)})")
            self.sliders[k].value = v

    def update(self):
        """Check the problem with the sliders' values and learn or run it; show the result."""
        from IPython.display import clear_output, display

        from .base import html

        t0 = time.perf_counter()
        said = ", ".join(f"{k} = {short(v)}" for k, v in self.values().items())
        try:
            problem = with_constants(self.base, **self.values())
            result = problem.learn(**self.options) if self.action == "learn" else problem.run(self.program)
        except MdlError as err:  # a value the problem cannot take: say why, keep the last picture
            self.error = err.render()
            self.status.value = f"{html.esc(said)}: " + html.notes("error", [self.error])
            return None
        # Only now is the last problem let go: its compiled code served the new one.
        self.problem, self.result, self.error = problem, result, None
        self.seconds = time.perf_counter() - t0
        verb = "learned" if self.action == "learn" else "ran"
        self.status.value = html.esc(f"{said}: cost {short(result.cost, 10)} ({verb} in {self.seconds:.2f} s)")
        with self.output:
            clear_output(wait=True)
            display(result)
        return result

    def _ipython_display_(self) -> None:
        from IPython.display import display

        display(self.widget)


__all__ = ["ACTIONS", "Interactive", "interact", "scalar_constants", "with_constants"]
