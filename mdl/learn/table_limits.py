"""The limits of exploration and Q-learning: states, (state, depth) nodes and table bytes.

Each limit is its own termination cause (``stopped`` in the JSON): a run stopped by the
state limit is resumable with a larger ``--max-states``, one stopped by memory is not.
"""

from __future__ import annotations

from ..base.errors import MdlRuntimeError
from ..base.limits import LIMITS, limit
from ..base.stopping import MEMORY_LIMIT, STATE_LIMIT


MOST_IDS = 2**31 - 1  # states and (state, depth) nodes are numbered by int32 ids


def check_ids(what: str, count: int) -> None:
    """Refuse more states or nodes than int32 ids can number (a machine with memory for
    them is not out of the question: 2^31 states of one mode take 8 GiB of successors)."""
    if count > MOST_IDS:
        raise IdLimit(what, count)


def check_table(what: str, nbytes: int) -> None:
    """Refuse a table that would take more memory than ``MDL_MAX_TABLE_BYTES``, before it
    is allocated (a problem of 10^4 modes reached 5 GB before the state limit could act)."""
    if nbytes > limit("table_bytes"):
        raise MemoryLimit(what, nbytes)


class StateLimit(MdlRuntimeError):
    """More distinct states than ``learn.max_states``."""

    reason = STATE_LIMIT

    def __init__(self, limit: int, reached: int):
        super().__init__(
            f"more than {limit} distinct states (learn.max_states or --max-states); reached {reached} "
            "before stopping; lower the horizon or raise the limit"
        )
        self.limit = limit
        self.reached = reached


class MemoryLimit(StateLimit):
    """A table of the exploration or of Q-learning would pass ``MDL_MAX_TABLE_BYTES``."""

    reason = MEMORY_LIMIT

    def __init__(self, what: str, nbytes: int):
        most = limit("table_bytes")
        MdlRuntimeError.__init__(
            self, f"{what} would take {nbytes / 2**30:.2f} GiB, more than the limit of {most / 2**30:.2f} GiB "
                  f"(set {LIMITS['table_bytes'].env}, in bytes, to raise it); lower the horizon or the number of modes")
        self.limit = limit("table_bytes")
        self.reached = nbytes
        self.what = what


class IdLimit(MemoryLimit):
    """More states or nodes than int32 ids can number (``check_ids``)."""

    def __init__(self, what: str, count: int):
        MdlRuntimeError.__init__(self, f"{what}: more than {MOST_IDS}, the most that 32-bit ids can number; lower "
                                       "the horizon or the number of modes")
        self.limit = MOST_IDS
        self.reached = count
        self.what = what


class NodeLimit(StateLimit):
    """More (state, depth) nodes than twice ``max_states``: a long horizon over few states."""

    def __init__(self, limit_: int, reached: int, depth: int):
        MdlRuntimeError.__init__(
            self, f"more than {limit_} (state, depth) nodes (twice learn.max_states) by depth {depth}; lower the "
                  "horizon or raise --max-states")
        self.limit = limit_
        self.reached = reached


__all__ = ["IdLimit", "MemoryLimit", "NodeLimit", "StateLimit", "check_ids", "check_table"]
