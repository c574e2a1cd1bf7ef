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
machine and not on another.
"""

from __future__ import annotations

import math

import numpy as np

from ..base import compiled
from ..base.compiled import njit, prefetch
from ..sim.core import threads
from ..sim.core.threads import run_chunks
from . import table_limits
from .table_limits import Ledger

EMPTY = -1
OUTSIDE = np.iinfo(np.int64).min  # the cell component of inf and nan (numpy's cast of them on x86)
# Rows ahead of the merge whose slot, then (half as far ahead) whose stored cell, is asked
# for before their turn: the table is far larger than the caches, and each row's probe
# otherwise waits for two misses, one after the other. The requests change no number.
AHEAD = 16
# The helpers below are inlined where they are called (``inline="always"``): a compiled
# call that takes an array row builds the row's array structure, about 18 ns, which was
# most of a hash and half of the merge.
_MIX1, _MIX2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)  # splitmix64's


@njit(nogil=True, inline="always")
def _cell(x: np.ndarray, tol: float, key: np.ndarray) -> None:
    """floor(sign(x) log1p(|x|) / tol) per component into ``key``: always in range, as
    |log1p(x)| <= 710 and tol >= 1e-15 (model/settings.py MIN_MERGE_TOL)."""
    for j in range(x.size):
        v = x[j]
        if math.isfinite(v):
            phi = math.log1p(abs(v))
            key[j] = np.int64(math.floor((-phi if v < 0 else phi) / tol))
        else:
            key[j] = OUTSIDE


@njit(nogil=True)
def _cells(X, tol, out) -> None:
    for i in range(X.shape[0]):
        _cell(X[i], tol, out[i])


def cells(X: np.ndarray, tol: float) -> np.ndarray:
    """The hash-grid cells of the rows of X (B, n) as int64 (B, n)."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    out = np.empty(X.shape, dtype=np.int64)
    if X.size:
        STAMP.drop_stale()  # before the group's first compiled call, which it would drop
        _cells(X, tol, out)
    return out


@njit(nogil=True, inline="always")
def _hash(key: np.ndarray) -> np.uint64:
    h = np.uint64(0x9E3779B97F4A7C15)
    for v in key:
        h ^= np.uint64(v) + np.uint64(0x9E3779B97F4A7C15) + (h << np.uint64(6)) + (h >> np.uint64(2))
        h = (h ^ (h >> np.uint64(30))) * _MIX1
        h = (h ^ (h >> np.uint64(27))) * _MIX2
        h ^= h >> np.uint64(31)
    return h


@njit(nogil=True, inline="always")
def _slot(key: np.ndarray, mask: np.uint64) -> np.int64:
    return np.int64(_hash(key) & mask)


@njit(nogil=True)
def _owners(keys: np.ndarray, parts: int, out: np.ndarray) -> None:
    for i in range(keys.shape[0]):
        # The high bits: the low ones choose the slot within the owner's own table.
        out[i] = np.int64((_hash(keys[i]) >> np.uint64(32)) % np.uint64(parts))


def owners(keys: np.ndarray, parts: int) -> np.ndarray:
    """The owner, in 0..parts-1, of each cell of ``keys`` (B, n): the same on every
    machine (a hash of the cell's integers, not Python's salted ``hash``)."""
    out = np.empty(keys.shape[0], dtype=np.int64)
    if keys.shape[0]:
        STAMP.drop_stale()
        _owners(np.ascontiguousarray(keys), parts, out)
    return out


@njit(nogil=True, inline="always")
def _same(a: np.ndarray, b: np.ndarray) -> bool:
    for j in range(a.size):
        if a[j] != b[j]:
            return False
    return True


@njit(nogil=True, inline="always")
def _probe(s, key, slots, known, mask) -> np.int64:
    """The slot of ``key``'s cell, probing from slot ``s``: where it is, or the empty
    slot where it would go."""
    while True:
        sid = slots[s]
        if sid == EMPTY or _same(known[sid], key):
            return s
        s = (s + 1) & np.int64(mask)


@njit(nogil=True, inline="always")
def _claim(s, key, slots, known, new, mask) -> np.int64:
    """The id of ``key``'s cell, probing from slot ``s``; when it is not there, the cell
    gets id ``new`` (its slot and its row of ``known``)."""
    s = _probe(s, key, slots, known, mask)
    if slots[s] == EMPTY:
        slots[s] = new
        for j in range(key.size):  # element by element: an array assigned to a row compiles numba's
            known[new, j] = key[j]  # shape-mismatch message, a second or two of the first compile
        return np.int64(new)
    return np.int64(slots[s])


@njit(nogil=True)
def _insert(keys, slots, known, size, ids, fresh) -> int:
    """Merge the rows of ``keys`` (B, n) into the table: ``ids[i]`` the id of row i's
    cell, ``fresh[:k]`` the rows that were new (in order); returns k. ``known`` (>= size
    + B rows) holds the cells of the states by id; ``slots`` has room for them all."""
    mask = np.uint64(slots.size - 1)
    k = 0
    for i in range(keys.shape[0]):
        ids[i] = _claim(_slot(keys[i], mask), keys[i], slots, known, size + k, mask)
        if ids[i] == size + k:
            fresh[k] = i
            k += 1
    return k


NEW = np.int32(-(2**31))  # a row whose cell was not in the table when its batch came


# One function: the requests ahead and the probes share the loop's place in the rows.
@njit(nogil=True)
def _look(X, ok, tol, slots, known, keys, at, ids, absent, first, end) -> None:
    """Rows first..end-1 of a merge: their cells and slots, and the ids of the cells that
    are in the table already (``absent`` where not ``ok``, NEW where not found). It only
    reads the table, so chunks of a batch's rows run on several threads."""
    mask = np.uint64(slots.size - 1)
    for i in range(first, end):
        if ok[i]:
            _cell(X[i], tol, keys[i])
            at[i] = _slot(keys[i], mask)
    n = keys.shape[1]
    for i in range(first, end):
        if i + AHEAD < end and ok[i + AHEAD]:
            prefetch(slots, at[i + AHEAD])
        if i + AHEAD // 2 < end and ok[i + AHEAD // 2]:
            sid = slots[at[i + AHEAD // 2]]
            if sid != EMPTY:
                prefetch(known, sid * n)
        if not ok[i]:
            ids[i] = absent
            continue
        sid = slots[_probe(at[i], keys[i], slots, known, mask)]
        ids[i] = NEW if sid == EMPTY else sid


# One function: the requests ahead and the probes share the loop's place in the rows.
@njit(nogil=True)
def _add(X, keys, at, slots, known, size, xs, ids) -> int:
    """The rows of a merge that ``_look`` did not find, in order: a row whose cell came
    earlier in the batch gets that cell's id, the others new ids in order of first
    appearance, their states written to ``xs``. Returns the number of new states."""
    mask = np.uint64(slots.size - 1)
    B = ids.size
    k = 0
    for i in range(B):
        if i + AHEAD < B and ids[i + AHEAD] == NEW:
            prefetch(slots, at[i + AHEAD])
        if ids[i] != NEW:
            continue
        ids[i] = _claim(at[i], keys[i], slots, known, size + k, mask)
        if ids[i] == size + k:
            for j in range(X.shape[1]):  # (element by element: see _claim)
                xs[size + k, j] = X[i, j]
            k += 1
    return k


@njit(nogil=True)
def _rehash(known, size, slots) -> None:
    mask = np.uint64(slots.size - 1)
    for sid in range(size):
        s = _slot(known[sid], mask)
        while slots[s] != EMPTY:
            s = (s + 1) & np.int64(mask)
        slots[s] = sid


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
            _rehash(self.known, self.size, self.slots)
        self.ledger.hold("cells", self.nbytes)

    def insert(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ids of the rows of ``keys``, the rows that were new, in order)."""
        B = keys.shape[0]
        STAMP.drop_stale()
        self._room(self.size + B)
        ids = np.empty(B, dtype=np.int64)
        fresh = np.empty(B, dtype=np.int64)
        k = _insert(keys, self.slots, self.known, self.size, ids, fresh)
        self.size += k
        return ids, fresh[:k]

    def merge(self, X: np.ndarray, ok: np.ndarray, tol: float, xs: np.ndarray, absent: int,
              most: int) -> tuple[np.ndarray, int]:
        """``insert`` of the cells of the rows of X (B, n) where ``ok``: (ids as int32,
        ``absent`` where not ok; the number of new states, whose rows are written to
        ``xs`` at their ids). ``most`` (the cells there could be after it: size + the ok
        rows) is what the table and ``xs`` must have room for.

        In two passes: the rows' cells and the ids of those already known (``_look``, on
        the threads of this process, sim/core/threads.py), then the rest in order
        (``_add``). A cell known before the batch keeps its id and the new ones are
        numbered in order of first appearance: the ids of one pass in order."""
        B, n = X.shape
        STAMP.drop_stale()
        self._room(most)
        X = np.ascontiguousarray(X, dtype=np.float64)
        keys = np.empty((B, n), dtype=np.int64)
        at = np.empty(B, dtype=np.int64)
        ids = np.empty(B, dtype=np.int32)
        slots, known = self.slots, self.known
        run_chunks(lambda a, b: _look(X, ok, tol, slots, known, keys, at, ids, absent, a, b), B)
        k = _add(X, keys, at, slots, known, self.size, xs, ids)
        self.size += k
        return ids, k


# The merge compiles in the prefetch of mdl/base/compiled.py: its stamp covers that file and
# the others this module imports (the rule of base/compiled.py, Stamp).
STAMP = compiled.Stamp("mdl-cells.sha256", [__name__], imports=[compiled, threads, table_limits])


def _pow2(n: int) -> int:
    return 1 << max(4, int(n - 1).bit_length())


__all__ = ["CellTable", "cells", "owners"]
