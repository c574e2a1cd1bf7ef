"""mdl: learn optimal multi-modal control programs (Mehta & Egerstedt, HSCC 2005).

The public API, small enough to read here::

    problem = mdl.load("programs/planar.mdl")     # parsed, checked, compiled once
    trace = problem.run("(k2, xi2[3]) (k1, xi1[3])")  # -> Trace (segments, cost, to_json())
    result = problem.learn(horizon=5)             # -> LearnResult (program_text(), to_json())
    report = mdl.analyse(problem, result.program) # -> RobustReport (Appendix A)
    refined = mdl.refine(problem, result.program) # -> RefineResult (thresholds tuned)

and, stage by stage: ``mdl.parse(text)`` (text -> syntax tree), ``mdl.check(...)`` (-> the
checked model), ``mdl.format(module)`` (-> canonical MDL text), ``mdl.diagnose(text)`` (every error and warning
of a file, as ``mdl check`` and the editor show them).  Errors are ``MdlError``s
with a position; ``err.render()`` is the ``file:line:col: error:`` diagnostic.  Every
argument is checked where it comes in: a wrong type is a TypeError naming the parameter,
a value out of range (a NaN start, a negative seed) an ``mdl.UsageError``.

In a notebook: results show as tables with their pictures, ``%load_ext mdl`` gives
``%%mdl`` cells, and ``mdl.interact(problem, M=(0.5, 2.0))`` sliders over the constants
(mdl/display.py, mdl/magics.py, mdl/widgets.py; the ``notebook`` extra).
"""

import importlib as _importlib
import sys as _sys

from .base import numba_env as _numba_env

# numba reads its variables when it is first imported: mdl's compiled code follows
# MDL_CACHE_DIR, and a value numba would fail on is dropped (base/numba_env.py).
_numba_env.prepare()

from .base.errors import CheckError, ExitCode, MdlError, MdlRuntimeError, MdlSyntaxError, Span, UsageError  # noqa: E402

__version__ = "0.1.0"

# The rest of the API is imported at its first use (``mdl.load``, ``from mdl import check``):
# ``mdl --help`` needs none of it, and the parser, the checker and their syntax trees are
# a tenth of a second of imports.
_LAZY = {
    "Problem": "api", "analyse": "api", "load": "api", "refine": "api", "write_graph": "api",
    "Diagnosis": "model.diagnose", "Diagnostic": "model.diagnose",
    "check": "stages", "diagnose": "stages", "format": "stages", "parse": "stages", "parse_file": "stages",
}
_SUBMODULES = ("api", "stages", "display", "lang", "model")  # what ``import mdl`` used to import

# The same names for readers of the source (type checkers, editors, mkdocstrings' API
# reference), never run: typing.TYPE_CHECKING would cost ``import mdl`` the typing module.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from .api import Problem, analyse, load, refine, write_graph
    from .model.diagnose import Diagnosis, Diagnostic
    from .stages import check, diagnose, format, parse, parse_file  # noqa: A004 -- mdl.format is the API's name


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(_importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    elif name in _SUBMODULES:
        value = _importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def interact(problem, **options):
    """Sliders over a problem's constants that re-learn or re-run at each change: see
    ``mdl.widgets.interact`` (needs ipywidgets, the ``notebook`` extra)."""
    from .widgets import interact as sliders

    return sliders(problem, **options)


def load_ipython_extension(shell) -> None:
    """``%load_ext mdl``: the ``%%mdl`` cell magic, and results shown with their pictures."""
    from .magics import load_extension

    load_extension(shell)


def _in_ipython() -> None:
    # In a running IPython (a notebook's kernel), results show with their pictures from the
    # first ``import mdl`` on; IPython itself is never imported here.
    ipython = _sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None and hasattr(ipython, "get_ipython") else None
    if shell is not None and hasattr(shell, "display_formatter"):
        from .display import register

        register(shell)


_in_ipython()

__all__ = [
    "load", "analyse", "refine", "write_graph", "Problem", "interact",
    "parse", "parse_file", "check", "diagnose", "Diagnosis", "Diagnostic", "format",
    "MdlError", "MdlSyntaxError", "CheckError", "MdlRuntimeError", "UsageError", "ExitCode", "Span",
    "__version__",
]
