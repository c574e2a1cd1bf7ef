"""The explorer's stores: distinct states merged by cell, and their transitions.

``StateIndex`` holds the distinct states, merged by hash-grid cell as they arrive
(``cells.CellTable``); ``TransitionTable`` their successors, and for the states expanded
the duration, cost, cause and rate of every mode.
"""

from __future__ import annotations

import numpy as np

from .cells import CellTable, cells
from .table_limits import Ledger, check_ids

CHI = -1  # the absorbing chi-infinity state
UNKNOWN = -2  # transition not integrated yet


class StateIndex:
    """Distinct states, merged by hash-grid cell (``cells.CellTable``) as they arrive.

    Their rows and cells count in the ``ledger`` of the learning's tables."""

    def __init__(self, n: int, tol: float, capacity: int = 1024, ledger: Ledger | None = None):
        self.n = n
        self.tol = tol
        self.ledger = ledger or Ledger()
        self.ledger.check("states", f"the rows of {capacity} states", capacity * n * 8)
        self.xs = np.empty((capacity, n))
        self.ledger.hold("states", self.xs.nbytes)
        self.size = 0
        self.cells = CellTable(n, capacity, self.ledger)

    def insert(self, X: np.ndarray) -> tuple[np.ndarray, int]:
        """Ids of the rows of X (B, n), adding the new ones; returns (ids, number added).

        New states get their ids in order of first appearance in X: the first row of a
        cell is the state kept for it."""
        if X.shape[0] == 0:
            return np.empty(0, dtype=np.int64), 0
        ids, fresh = self.cells.insert(cells(X, self.tol))
        if fresh.size:
            self._append(X[fresh])
        return ids, int(fresh.size)

    def merge(self, X: np.ndarray, ok: np.ndarray, absent: int) -> tuple[np.ndarray, int]:
        """``insert`` of the end states X (F, A, n) where ``ok`` (F, A), compiled
        (``CellTable.merge``): (their ids (F, A) as int32, ``absent`` where not ok; the
        number added)."""
        F, A, n = X.shape
        most = self.size + int(np.count_nonzero(ok))  # every ok row a new state
        check_ids("the distinct states", most)  # before ids past 2^31 could be written
        self._room(most)
        ids, k = self.cells.merge(X.reshape(F * A, n), ok.reshape(F * A), self.tol, self.xs, absent, most)
        self.size += k
        return ids.reshape(F, A), k

    def _room(self, need: int) -> None:
        if need > self.xs.shape[0]:
            rows = self.ledger.rows("states", f"the rows of {need} states", need, max(need, 2 * self.xs.shape[0]),
                                    lambda k: k * self.n * 8)
            self.xs = grown(self.xs, rows, self.size)
            self.ledger.hold("states", self.xs.nbytes)

    def _append(self, X: np.ndarray) -> None:
        need = self.size + X.shape[0]
        self._room(need)
        self.xs[self.size:need] = X
        self.size = need


class TransitionTable:
    """Per distinct state and mode: the successor's id; per expanded state and mode, the
    duration, cost, cause and rate.

    ``next`` has a row for every state (UNKNOWN until it is expanded): the graph's shape.
    The other columns have a row only for the states expanded, ``row[x]`` (-1 for none), in
    the order they were expanded: the states first reached at the last layer (four fifths of
    a planar graph) are never expanded, and their 25 bytes per mode were most of the
    memory. ``column`` and ``at`` read them.
    """

    ROW_BYTES = 8 + 8 + 1 + 8  # per expanded state and mode: tau, cost, cause, rate
    STATE_BYTES = 4 + 8 + 8 + 1 + 8  # a state and mode in one row everywhere (the shards' pieces, a gathered graph)

    # Each column, its type and what an unexpanded state reads.
    FILL = (("next", np.int32, UNKNOWN), ("tau", np.float64, 0.0), ("cost", np.float64, 0.0),
            ("cause", np.int8, 0), ("rate", np.float64, np.nan))
    ROWS = FILL[1:]  # the columns of expanded states
    GROWTH = 8  # the columns grow by at least 1/GROWTH of their rows

    def __init__(self, modes: int, capacity: int = 1024, ledger: Ledger | None = None):
        self.A = modes
        self.ledger = ledger or Ledger()
        # Small at first when there are many modes: 1024 states x 10^4 modes is 340 MB.
        capacity = max(16, min(capacity, (1 << 22) // max(modes, 1)))
        self.ledger.check("transitions", "the transition table", self.nbytes(capacity, capacity))
        self.next = np.full((capacity, modes), UNKNOWN, dtype=np.int32)
        self.row = np.full(capacity, -1, dtype=np.int32)
        self.rows = 0  # expanded states
        for name, dtype, fill in self.ROWS:
            setattr(self, name, np.full((capacity, modes), fill, dtype=dtype))
        self.ledger.hold("transitions", self.nbytes(capacity, capacity))

    def nbytes(self, states: int, expanded: int) -> int:
        """The bytes of a table of that many states and expanded states."""
        return int(states * (self.A * 4 + 4) + expanded * self.A * self.ROW_BYTES)

    def unexpanded(self, xids: np.ndarray) -> np.ndarray:
        """The states of ``xids`` not expanded yet (no row): one look per state, where a
        look at their successors took a copy of every pair."""
        return xids[self.row[xids] < 0]

    def reserve(self, size: int) -> None:
        """Room for ``size`` states. The rows past the states are not filled: ``clear``
        fills a state's row when it becomes one (filling the whole capacity at each growth
        touched every page twice and cost a fifth of the exploration)."""
        check_ids("the distinct states", size)
        self._grow(("next", "row"), size, f"the transition table of {size} states x {self.A} modes",
                   lambda n: self.nbytes(n, self.tau.shape[0]))

    def _grow(self, names: tuple[str, ...], size: int, what: str, nbytes) -> None:
        """Columns ``names`` (one first dimension) with room for ``size`` rows; ``nbytes(n)``
        is the table's memory with n of them, refused past the limit.

        The columns grow in place (``ndarray.resize``: realloc, which moves a large block's
        pages instead of copying them; copying into fresh memory touched every page again
        and was a sixth of the exploration). numpy zeroes the new rows, so they grow by
        only an eighth at least (``GROWTH``). When a column is referred to from elsewhere
        (a view, a profiler) it cannot be resized: the columns are copied into new ones,
        twice as large."""
        cap = getattr(self, names[0]).shape[0]
        if size <= cap:
            return
        new = self.ledger.rows("transitions", what, size, max(size, cap + cap // self.GROWTH), nbytes)
        for name in names:
            try:  # (no name may hold the column here: resize counts its references)
                getattr(self, name).resize((new,) + getattr(self, name).shape[1:], refcheck=True)
            except ValueError:
                break
        else:
            self.ledger.hold("transitions", nbytes(new))
            return
        new = self.ledger.rows("transitions", what, size, max(size, 2 * cap), nbytes)
        for name in names:
            setattr(self, name, grown(getattr(self, name), new, cap))
        self.ledger.hold("transitions", nbytes(new))

    def clear(self, rows: slice) -> None:
        """The rows of new states: not expanded yet."""
        self.next[rows] = UNKNOWN
        self.row[rows] = -1

    def store(self, xids: np.ndarray, nxt: np.ndarray, **columns: np.ndarray) -> None:
        """The transitions of newly expanded states ``xids``: their successors and the
        ``ROWS`` columns (each (len(xids), A)). Room first: a state is expanded with all
        of its row or not at all (a successor without its cost read as a free move)."""
        fresh = self.row[xids] < 0
        need = self.rows + int(fresh.sum())
        self._grow(tuple(name for name, _, _ in self.ROWS), need,
                   f"the transitions of {need} expanded states x {self.A} modes",
                   lambda n: self.nbytes(self.next.shape[0], n))
        self.next[xids] = nxt
        self.row[xids[fresh]] = np.arange(self.rows, need, dtype=np.int32)
        self.rows = need
        r = self.row[xids]
        for name, _, _ in self.ROWS:
            getattr(self, name)[r] = columns[name]

    def column(self, name: str, xids: np.ndarray) -> np.ndarray:
        """(len(xids), A): a ``ROWS`` column of the states, what ``FILL`` says where a
        state is not expanded."""
        r = self.row[xids]
        values = getattr(self, name)[np.maximum(r, 0)]
        missing = r < 0
        if missing.any():
            values[missing] = {n: f for n, _, f in self.ROWS}[name]
        return values

    def at(self, name: str, xids, modes):
        """A ``ROWS`` column at (state, mode) pairs of expanded states (arrays or one pair)."""
        return getattr(self, name)[self.row[xids], modes]


def grown(a: np.ndarray, rows: int, keep: int | None = None) -> np.ndarray:
    """``a`` with room for ``rows`` rows: its first ``keep`` rows (all) copied, the rest
    not touched."""
    keep = a.shape[0] if keep is None else keep
    out = np.empty((rows,) + a.shape[1:], dtype=a.dtype)
    out[:keep] = a[:keep]
    return out


__all__ = ["CHI", "UNKNOWN", "StateIndex", "TransitionTable", "grown"]
