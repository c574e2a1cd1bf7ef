"""The environment variables mdl reads, each through one parser.

A variable that is set but cannot be read is a usage error (exit 2) whose one line names
the variable and what it takes, never a traceback (``int('²')``, Python's 4300-digit
limit, a port past 65535) and never a silent default; a variable that is unset or empty
is the default.  The variables: the input limits ``MDL_MAX_*`` (base/limits.py) and
``RAY_ADDRESS`` (learn/cluster.py).
"""

from __future__ import annotations

import os
import re
from typing import Callable, TypeVar

from .errors import UsageError
from .shown import shortened

T = TypeVar("T")
_WHOLE = re.compile(r"[0-9](_?[0-9])*")  # ASCII digits, Python's underscores between them
_DIGITS = 19  # a whole number of more digits is past every limit (2^62 has 19)
HUGE = 1 << 63  # what such a number reads as: past every limit's hard cap


def read(name: str, parse: Callable[[str], T], takes: str) -> T | None:
    """The value of variable ``name`` through ``parse`` (which raises ValueError for a
    value it does not take), or None when it is unset or empty.

    Raises
    ------
    UsageError
        ``NAME='value' is not <takes>`` (the value shortened and made printable).
    """
    raw = os.environ.get(name)
    if raw is None or not raw.strip():
        return None
    try:
        return parse(raw.strip())
    except ValueError:
        raise UsageError(f"{name}='{shortened(raw, 40)}' is not {takes}") from None


def positive_whole(text: str) -> int:
    """A whole number of at least 1 in ASCII digits (underscores between them allowed);
    one of more than 19 digits reads as ``HUGE``, without converting it."""
    if not _WHOLE.fullmatch(text):
        raise ValueError(text)
    digits = text.replace("_", "").lstrip("0")
    if len(digits) > _DIGITS:
        return HUGE
    if not digits:
        raise ValueError(text)  # zero
    return int(digits)


__all__ = ["HUGE", "positive_whole", "read"]
