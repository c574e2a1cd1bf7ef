"""Merging states by their hash-grid cell: an open-addressing hash table, compiled.

A state's cell is floor(phi(x) / merge_tol) per component, with phi(x) = sign(x) log(1 + |x|)
(an absolute tolerance near zero, a relative one for large states). Two states in one cell
are one state; the first to arrive is kept. A batch is merged in one pass over its rows, in
order, so new states get their ids in order of first appearance in the batch, as a sort
of the batch's cells would give them, and no step is more than O(1) per row: the sorted
index this replaces cost a sort per batch and an O(states) insert per batch.
"""

from __future__ import annotations

import numpy as np

from ..base.compiled import njit

EMPTY = -1
_MIX1, _MIX2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)  # splitmix64's


def cells(X: np.ndarray, tol: float) -> np.ndarray:
    """The hash-grid cells of the rows of X (B, n) as int64 (B, n)."""
    phi = np.sign(X) * np.log1p(np.abs(X))
    return np.ascontiguousarray(np.floor(phi / tol).astype(np.int64))


@njit(nogil=True)
def _hash(key: np.ndarray) -> np.uint64:
    h = np.uint64(0x9E3779B97F4A7C15)
    for v in key:
        h ^= np.uint64(v) + np.uint64(0x9E3779B97F4A7C15) + (h << np.uint64(6)) + (h >> np.uint64(2))
        h = (h ^ (h >> np.uint64(30))) * _MIX1
        h = (h ^ (h >> np.uint64(27))) * _MIX2
        h ^= h >> np.uint64(31)
    return h


@njit(nogil=True)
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
        _owners(np.ascontiguousarray(keys), parts, out)
    return out


@njit(nogil=True)
def _same(a: np.ndarray, b: np.ndarray) -> bool:
    for j in range(a.size):
        if a[j] != b[j]:
            return False
    return True


@njit(nogil=True)
def _insert(keys, slots, known, size, ids, fresh) -> int:
    """Merge the rows of ``keys`` (B, n) into the table: ``ids[i]`` the id of row i's
    cell, ``fresh[:k]`` the rows that were new (in order); returns k. ``known`` (>= size
    + B rows) holds the cells of the states by id; ``slots`` has room for them all."""
    mask = np.uint64(slots.size - 1)
    k = 0
    for i in range(keys.shape[0]):
        s = _slot(keys[i], mask)
        while True:
            sid = slots[s]
            if sid == EMPTY:
                slots[s] = size + k
                known[size + k] = keys[i]
                ids[i] = size + k
                fresh[k] = i
                k += 1
                break
            if _same(known[sid], keys[i]):
                ids[i] = sid
                break
            s = (s + 1) & np.int64(mask)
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
    """The cells of the distinct states, by id, and a hash table over them."""

    def __init__(self, n: int, capacity: int = 1024):
        self.n = n
        self.size = 0
        self.known = np.empty((capacity, n), dtype=np.int64)
        self.slots = np.full(2 * _pow2(capacity), EMPTY, dtype=np.int32)  # ids < 2^31

    @property
    def nbytes(self) -> int:
        return self.known.nbytes + self.slots.nbytes

    def insert(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ids of the rows of ``keys``, the rows that were new, in order)."""
        B = keys.shape[0]
        need = self.size + B
        if need > self.known.shape[0]:
            grown = np.empty((max(need, 2 * self.known.shape[0]), self.n), dtype=np.int64)
            grown[: self.size] = self.known[: self.size]
            self.known = grown
        if 2 * need > self.slots.size:  # at most half full: short probes
            self.slots = np.full(2 * _pow2(need), EMPTY, dtype=np.int32)
            _rehash(self.known, self.size, self.slots)
        ids = np.empty(B, dtype=np.int64)
        fresh = np.empty(B, dtype=np.int64)
        k = _insert(keys, self.slots, self.known, self.size, ids, fresh)
        self.size += k
        return ids, fresh[:k]


def _pow2(n: int) -> int:
    return 1 << max(4, int(n - 1).bit_length())


__all__ = ["CellTable", "cells", "owners"]
