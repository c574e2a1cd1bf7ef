"""mdl: learn optimal multi-modal control programs (Mehta & Egerstedt, HSCC 2005).

The public API is small, one function per pipeline stage::

    module = mdl.parse(text)          # text -> syntax tree
    model = mdl.check(path="p.mdl")   # -> checked model (names, shapes, families)
    text = mdl.format(module)         # -> canonical MDL text
"""

from .model.checker import check
from .base.errors import CheckError, ExitCode, MdlError, MdlRuntimeError, MdlSyntaxError, Span
from .lang.parser import parse, parse_file
from .lang.printer import format_module as format

__version__ = "0.1.0"

__all__ = [
    "parse", "parse_file", "check", "format",
    "MdlError", "MdlSyntaxError", "CheckError", "MdlRuntimeError", "ExitCode", "Span",
    "__version__",
]
