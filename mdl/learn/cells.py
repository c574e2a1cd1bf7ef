"""Merging states by their hash-grid cell: an open-addressing hash table, compiled.

A state's cell is floor(phi(x) / merge_tol) per component, with phi(x) = sign(x) log(1 + |x|)
(an absolute tolerance near zero, a relative one for large states). Two states in one cell
are one state; the first to arrive is kept. A batch is merged as if row by row, in order,
so new states get their ids in order of first appearance in the batch, as a sort of the
batch's cells would give them, and no step is more than O(1) per row: the sorted index
this replaces cost a sort per batch and an O(states) insert per batch. (The end states of
an exploration are merged in two passes, ``CellTable.merge``, with the same ids.)

The cells are computed in compiled code with the C library's log1p. numpy's own log1p
depends on the CPU: on machines with AVX-512 it runs SIMD code whose last bit differs from
the C library's for about 2% of arguments, so a state at a cell's edge could merge on one
machine and not on another.  The compiled code is kernels.py, called through calls.py.
"""

from __future__ import annotations

import numpy as np

from ..sim.core.threads import run_chunks
from .calls import call
from .table_limits import Ledger

EMPTY = -1
OUTSIDE = np.iinfo(np.int64).min  # the cell component of inf and nan (numpy's cast of them on x86)
# Rows ahead of the merge whose slot, then (half as far ahead) whose stored cell, is asked
# for before their turn: the table is far larger than the caches, and each row's probe
# otherwise waits for two misses, one after the other. The requests change no number.
AHEAD = 16
_MIX1, _MIX2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)  # splitmix64's
NEW = np.int32(-(2**31))  # a row whose cell was not in the table when its batch came


def cells(X: np.ndarray, tol: float) -> np.ndarray:
    """The hash-grid cells of the rows of X (B, n) as int64 (B, n)."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    out = np.empty(X.shape, dtype=np.int64)
    if X.size:
        call("cells_of", X, tol, out)
    return out


def owners(keys: np.ndarray, parts: int) -> np.ndarray:
    """The owner, in 0..parts-1, of each cell of ``keys`` (B, n): the same on every
    machine (a hash of the cell's integers, not Python's salted ``hash``)."""
    out = np.empty(keys.shape[0], dtype=np.int64)
    if keys.shape[0]:
        call("owners_of", np.ascontiguousarray(keys, dtype=np.int64), parts, out)
    return out


class CellTable:
    """The cells of the distinct states, by id, and a hash table over them; their bytes
    count in the ``ledger`` of the learning's tables (learn/table_limits.py)."""

    def __init__(self, n: int, capacity: int = 1024, ledger: Ledger | None = None):
        self.n = n
        self.size = 0
        self.ledger = ledger or Ledger()
        self.ledger.check("cells", f"the cells of {capacity} states", self._bytes(capacity, 2 * _pow2(capacity)))
        self.known = np.empty((capacity, n), dtype=np.int64)
        self.slots = np.full(2 * _pow2(capacity), EMPTY, dtype=np.int32)  # ids < 2^31
        self.ledger.hold("cells", self.nbytes)

    @property
    def nbytes(self) -> int:
        return self.known.nbytes + self.slots.nbytes

    def _bytes(self, rows: int, slots: int) -> int:
        return rows * self.n * 8 + slots * 4

    def _room(self, need: int) -> None:
        """Rows for ``need`` cells, and a table at most half full with them: short probes."""
        what = f"the cells of {need} states"
        slots = 2 * _pow2(need) if 2 * need > self.slots.size else self.slots.size
        if need > self.known.shape[0]:
            rows = self.ledger.rows("cells", what, need, max(need, 2 * self.known.shape[0]),
                                    lambda k: self._bytes(k, slots))
            grown = np.empty((rows, self.n), dtype=np.int64)
            grown[: self.size] = self.known[: self.size]
            self.known = grown
        if slots > self.slots.size:
            self.ledger.check("cells", what, self._bytes(self.known.shape[0], slots))
            self.slots = np.full(slots, EMPTY, dtype=np.int32)
            call("rehash", self.known, self.size, self.slots)
        self.ledger.hold("cells", self.nbytes)

    def insert(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ids of the rows of ``keys``, the rows that were new, in order)."""
        B = keys.shape[0]
        keys = np.ascontiguousarray(keys, dtype=np.int64)
        self._room(self.size + B)
        ids = np.empty(B, dtype=np.int64)
        fresh = np.empty(B, dtype=np.int64)
        k = call("insert", keys, self.slots, self.known, self.size, ids, fresh)
        self.size += k
        return ids, fresh[:k]

    def merge(self, X: np.ndarray, ok: np.ndarray, tol: float, xs: np.ndarray, absent: int,
              most: int) -> tuple[np.ndarray, int]:
        """``insert`` of the cells of the rows of X (B, n) where ``ok``: (ids as int32,
        ``absent`` where not ok; the number of new states, whose rows are written to
        ``xs`` at their ids). ``most`` (the cells there could be after it: size + the ok
        rows) is what the table and ``xs`` must have room for.

        In two passes: the rows' cells and the ids of those already known (kernels.look, on
        the threads of this process, sim/core/threads.py), then the rest in order
        (kernels.add). A cell known before the batch keeps its id and the new ones are
        numbered in order of first appearance: the ids of one pass in order."""
        B, n = X.shape
        self._room(most)
        X = np.ascontiguousarray(X, dtype=np.float64)
        ok = np.ascontiguousarray(ok, dtype=np.bool_)
        keys = np.empty((B, n), dtype=np.int64)
        at = np.empty(B, dtype=np.int64)
        ids = np.empty(B, dtype=np.int32)
        slots, known = self.slots, self.known
        run_chunks(lambda a, b: call("look", X, ok, tol, slots, known, keys, at, ids, absent, a, b), B)
        k = call("add", X, keys, at, slots, known, self.size, xs, ids)
        self.size += k
        return ids, k


def _pow2(n: int) -> int:
    return 1 << max(4, int(n - 1).bit_length())


__all__ = ["CellTable", "cells", "owners"]
