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
"""

import os as _os

# mdl's compiled code (numba's cache) follows MDL_CACHE_DIR when it is set and numba's own
# NUMBA_CACHE_DIR is not; numba reads the variable when it is first imported.
if _os.environ.get("MDL_CACHE_DIR") and not _os.environ.get("NUMBA_CACHE_DIR"):
    _os.environ["NUMBA_CACHE_DIR"] = _os.path.join(_os.environ["MDL_CACHE_DIR"], "numba")

from .api import Problem, analyse, load, refine  # noqa: E402
from .base.errors import CheckError, ExitCode, MdlError, MdlRuntimeError, MdlSyntaxError, Span, UsageError  # noqa: E402
from .model.diagnose import Diagnosis, Diagnostic  # noqa: E402
from .stages import check, diagnose, format, parse, parse_file  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "load", "analyse", "refine", "Problem",
    "parse", "parse_file", "check", "diagnose", "Diagnosis", "Diagnostic", "format",
    "MdlError", "MdlSyntaxError", "CheckError", "MdlRuntimeError", "UsageError", "ExitCode", "Span",
    "__version__",
]
