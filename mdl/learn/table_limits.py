"""The limits of exploration and Q-learning: states, (state, depth) nodes and table bytes.

Each limit is its own termination cause (``stopped`` in the JSON): a run stopped by the
state limit is resumable with a larger ``--max-states``, one stopped by memory is not.

``MDL_MAX_TABLE_BYTES`` bounds the tables of one learning together (``Ledger``): the
transitions, the states and their cells, the terminal costs, the Q-table, its node lookup,
pools and snapshot.  Each table asks before it grows, with the others counted; what a
batch allocates for itself (end states, the merge's keys, a chunk of the DP) is bounded
apart, by ``BATCH_BYTES``.
"""

from __future__ import annotations

from ..base.errors import MdlRuntimeError
from ..base.limits import LIMITS, limit
from ..base.stopping import MEMORY_LIMIT, STATE_LIMIT, Stop

MOST_IDS = 2**31 - 1  # states and (state, depth) nodes are numbered by int32 ids
# The memory a batch of work may take for itself beside the tables: the end states of an
# expansion and their cells, a chunk of the DP's values, of pruning, of biased draws.
BATCH_BYTES = 32 << 20


def batch_rows(row_bytes: int, most: int | None = None) -> int:
    """Rows of ``row_bytes`` each that one batch holds (at least 1; at most ``most``)."""
    rows = max(1, BATCH_BYTES // max(1, row_bytes))
    return rows if most is None else max(1, min(rows, most))


def check_ids(what: str, count: int) -> None:
    """Refuse more states or nodes than int32 ids can number (a machine with memory for
    them is not out of the question: 2^31 states of one mode take 8 GiB of successors)."""
    if count > MOST_IDS:
        raise IdLimit(what, count)


def size_text(nbytes: int) -> str:
    """Bytes for people: GiB, MiB or KiB, whichever reads best."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20)):
        if nbytes >= scale:
            return f"{nbytes / scale:.{2 if unit == 'GiB' else 1}f} {unit}"
    return f"{nbytes / 2**10:.1f} KiB"


class Ledger:
    """The bytes the tables of one learning hold, by table: a table that grows is checked
    with every other counted, before it is allocated, so that ``MDL_MAX_TABLE_BYTES``
    bounds them together (one table at a time let a problem of 10^4 modes pass 5 GB with
    a limit of 1 GB)."""

    def __init__(self):
        self._held: dict[str, int] = {}

    @property
    def total(self) -> int:
        return sum(self._held.values())

    def check(self, table: str, what: str, nbytes: int) -> None:
        """Refuse ``table`` at ``nbytes`` when the tables together would pass the limit."""
        together = self.total - self._held.get(table, 0) + int(nbytes)
        if together > limit("table_bytes"):
            raise MemoryLimit(what, int(nbytes), together)

    def hold(self, table: str, nbytes: int) -> None:
        """``table`` now holds ``nbytes`` (after it was allocated, or freed: 0)."""
        self._held[table] = int(nbytes)

    def rows(self, table: str, what: str, need: int, want: int, nbytes) -> int:
        """Rows to allocate for ``table``: ``want`` (room to grow) when ``nbytes(want)``
        fits with the others, else exactly ``need`` when that fits; refused beyond."""
        if want > need:
            try:
                self.check(table, what, nbytes(want))
                return want
            except MemoryLimit:
                pass
        self.check(table, what, nbytes(need))
        return need


class StateLimit(Stop):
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

    def __init__(self, what: str, nbytes: int, together: int | None = None):
        most = limit("table_bytes")
        together = nbytes if together is None else together
        beside = "" if size_text(together) == size_text(nbytes) else \
            f" ({size_text(together)} with the other tables of learning)"
        MdlRuntimeError.__init__(
            self, f"{what} would take {size_text(nbytes)}{beside}, more than the limit of {size_text(most)} (set "
                  f"{LIMITS['table_bytes'].env}, in bytes, to raise it); lower the horizon or the number of modes")
        self.limit = most
        self.reached = together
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


__all__ = ["BATCH_BYTES", "IdLimit", "Ledger", "MemoryLimit", "NodeLimit", "StateLimit", "batch_rows", "check_ids",
           "size_text"]
