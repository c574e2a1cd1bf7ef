"""Size limits on input, so that a mistaken or hostile file is refused before work starts.

Each limit has a default that no sensible problem comes near, and an environment variable
that raises it; every refusal says the limit and the variable (``limit_hint``).  The limits
are read when used, so a test or a session can set the variable without re-importing; a
value that is not a whole number of at least 1 is a usage error (base/environment.py).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from .environment import positive_whole, read


def _half_memory() -> int:
    """Half the physical memory (8 GiB where the system does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (AttributeError, ValueError, OSError):
        return 8 << 30


@dataclass(frozen=True)
class Limit:
    env: str
    default: int
    hard: int  # no setting raises a limit past this (recursion, memory)


LIMITS = {
    # Checked before parsing: the parser handles about 20k tokens a second, so these bound
    # the time spent on a file before anything else is looked at.
    "source_bytes": Limit("MDL_MAX_SOURCE_BYTES", 4_000_000, 1 << 31),
    "tokens": Limit("MDL_MAX_TOKENS", 100_000, 1 << 31),
    # Nesting is walked recursively in later stages: 200 levels stay far from Python's stack.
    "nesting": Limit("MDL_MAX_NESTING", 200, 200),
    "include_depth": Limit("MDL_MAX_INCLUDE_DEPTH", 16, 256),
    # Statements after every include is expanded: a file included many times by files
    # included many times grows exponentially (16 files, 8 includes each: 8^16).
    "statements": Limit("MDL_MAX_STATEMENTS", 100_000, 1 << 31),
    # Components of the state: a dense matrix of the closed loop is n x n (the exact
    # affine flow), and the compiled functions grow with n.
    "state_size": Limit("MDL_MAX_STATE_SIZE", 2_000, 1 << 20),
    # Bytes of the transition table the explorer may allocate (states x modes x 29 bytes):
    # half the machine's memory, so that the rest of the process and the machine fit too.
    "table_bytes": Limit("MDL_MAX_TABLE_BYTES", _half_memory(), 1 << 62),
    "family": Limit("MDL_MAX_FAMILY", 10_000, 1 << 31),
    "repeat": Limit("MDL_MAX_REPEAT", 1_000_000, 1 << 62),
    "grid_cells": Limit("MDL_MAX_GRID_CELLS", 1_000_000, 1 << 31),
    "elements": Limit("MDL_MAX_ELEMENTS", 100_000, 1 << 31),
    # Starts of a start set (learn.starts): each mode runs on every start of every node.
    "starts": Limit("MDL_MAX_STARTS", 10_000, 1 << 31),
}


TAKES = "a whole number of at least 1, such as 1000000 (or unset, for the default)"


def limit(name: str) -> int:
    """The current value of a limit: the environment's (at most the hard cap), else the
    default.

    Raises
    ------
    UsageError
        The variable is set to something that is not a whole number of at least 1.
    """
    spec = LIMITS[name]
    value = read(spec.env, positive_whole, TAKES)
    return spec.default if value is None else min(value, spec.hard)


def check_limits() -> None:
    """Read every limit's variable once, so that a bad one is refused before any work."""
    for name in LIMITS:
        limit(name)


def limit_hint(name: str) -> str:
    """'the limit is N; set MDL_... to raise it' (or 'fixed' when it cannot be raised)."""
    spec = LIMITS[name]
    value = limit(name)
    if value >= spec.hard:
        return f"the limit is {value}, which cannot be raised"
    return f"the limit is {value}; set {spec.env} to raise it"


__all__ = ["LIMITS", "check_limits", "limit", "limit_hint"]
