"""Numbers as mdl writes them: exactly in MDL text, shortly for people, plainly in JSON.

Three forms, each with one purpose, so that goldens and round trips stay stable:

* ``exact``: the shortest MDL text that reads back as exactly the same float (the
  formatter, emitted programs);
* ``short``: a number for a person, ``digits`` significant digits (tables, summaries,
  program headers);
* ``plain``: a value made JSON-ready, numpy scalars and arrays to Python numbers and lists,
  inf and NaN to null (JSON has neither; docs/commands.md says so).
"""

from __future__ import annotations

import json
import math

import numpy as np


def exact(value: float) -> str:
    """Shortest text that reads back as exactly ``value``: ``1``, ``0.75``, ``1e-9``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if value.is_integer() and abs(value) < 1e16:
        return str(int(value))
    text = repr(value)
    if "e" in text:
        mantissa, exp = text.split("e")
        sign = "-" if exp.startswith("-") else ""
        text = f"{mantissa}e{sign}{exp.lstrip('+-').lstrip('0') or '0'}"
    return text


def short(x: float | None, digits: int = 6) -> str:
    """``digits`` significant digits; ``-`` for None, ``0`` for a negative zero."""
    if x is None:
        return "-"
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = f"{x:.{digits}g}"
    return "0" if text in ("-0", "0") else text


def vec(v) -> str:
    """A vector for a person: ``[0.487139, -0.0878067]``."""
    return "[" + ", ".join(short(a) for a in v) + "]"


def plain(v):
    """``v`` with numpy values made Python ones and non-finite numbers None, recursively."""
    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [plain(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def dumps(record: dict) -> str:
    """A JSON record as mdl prints it (two-space indent, no NaN or inf)."""
    return json.dumps(plain(record), indent=2, allow_nan=False)


__all__ = ["dumps", "exact", "plain", "short", "vec"]
