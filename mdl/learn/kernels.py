"""Learning's compiled code: the merge's cells and hash table, the layers' marks, Q-learning's
rounds (qkernels.py), each called from Python as a C function ``int64 f(int64 *d)`` (base/descriptors.py).

Like the simulation core's entry points (sim/core/entries.py), these are compiled by numba
once per installation and kept as object files (sim/core/objects.py, the group
``calls.LEARNING``), which a later ``mdl learn`` loads without importing numba.  The Python
side of each is in cells.py, explorer.py and qloop.py, which pack the arguments by the
layouts of ``LAYOUTS`` and call these through learn/calls.py.  Only the C functions are
compiled to machine code; what they call is linked into them (base/compiled.py, ``linked``).
"""

from __future__ import annotations

import math

import numpy as np

from ..base import compiled
from ..base.compiled import c_array1, c_array2, c_float, prefetch
from . import qkernels
from .calls import LAYOUTS
from .cells import _MIX1, _MIX2, AHEAD, EMPTY, NEW, OUTSIDE
from .qkernels import _inline, _linked, b1, f8, i4, i8


@_inline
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


@_linked
def _cells(X, tol, out) -> None:
    for i in range(X.shape[0]):
        _cell(X[i], tol, out[i])


@_inline
def _hash(key: np.ndarray) -> np.uint64:
    h = np.uint64(0x9E3779B97F4A7C15)
    for v in key:
        h ^= np.uint64(v) + np.uint64(0x9E3779B97F4A7C15) + (h << np.uint64(6)) + (h >> np.uint64(2))
        h = (h ^ (h >> np.uint64(30))) * _MIX1
        h = (h ^ (h >> np.uint64(27))) * _MIX2
        h ^= h >> np.uint64(31)
    return h


@_inline
def _slot(key: np.ndarray, mask: np.uint64) -> np.int64:
    return np.int64(_hash(key) & mask)


@_linked
def _owners(keys: np.ndarray, parts: int, out: np.ndarray) -> None:
    for i in range(keys.shape[0]):
        # The high bits: the low ones choose the slot within the owner's own table.
        out[i] = np.int64((_hash(keys[i]) >> np.uint64(32)) % np.uint64(parts))


@_inline
def _same(a: np.ndarray, b: np.ndarray) -> bool:
    for j in range(a.size):
        if a[j] != b[j]:
            return False
    return True


@_inline
def _probe(s, key, slots, known, mask) -> np.int64:
    """The slot of ``key``'s cell, probing from slot ``s``: where it is, or the empty
    slot where it would go."""
    while True:
        sid = slots[s]
        if sid == EMPTY or _same(known[sid], key):
            return s
        s = (s + 1) & np.int64(mask)


@_inline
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


@_linked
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


# One function: the requests ahead and the probes share the loop's place in the rows.
@_linked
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
@_linked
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


@_linked
def _rehash(known, size, slots) -> None:
    mask = np.uint64(slots.size - 1)
    for sid in range(size):
        s = _slot(known[sid], mask)
        while slots[s] != EMPTY:
            s = (s + 1) & np.int64(mask)
        slots[s] = sid


# The C functions: each unpacks its descriptor (LAYOUTS, calls.py) and calls the above.  Each
# is made by a function that reads the offsets into its locals: numba takes the variables a
# function closes over as constants (a dict it cannot read).


def _cells_of():
    X, tol, out = LAYOUTS["cells_of"].at("X", "tol", "out")

    def cells_of(d):
        _cells(c_array2(d, X, f8), c_float(d, tol), c_array2(d, out, i8))
        return 0
    return cells_of


def _owners_of():
    keys, parts, out = LAYOUTS["owners_of"].at("keys", "parts", "out")

    def owners_of(d):
        _owners(c_array2(d, keys, i8), d[parts], c_array1(d, out, i8))
        return 0
    return owners_of


def _insert_c():
    keys, slots, known, size, ids, fresh = LAYOUTS["insert"].at("keys", "slots", "known", "size", "ids", "fresh")

    def insert(d):
        return _insert(c_array2(d, keys, i8), c_array1(d, slots, i4), c_array2(d, known, i8), d[size],
                       c_array1(d, ids, i8), c_array1(d, fresh, i8))
    return insert


def _look_c():
    X, ok, tol, slots, known, keys, at, ids, absent, first, end = LAYOUTS["look"].at(
        "X", "ok", "tol", "slots", "known", "keys", "at", "ids", "absent", "first", "end")

    def look(d):
        _look(c_array2(d, X, f8), c_array1(d, ok, b1), c_float(d, tol), c_array1(d, slots, i4),
              c_array2(d, known, i8), c_array2(d, keys, i8), c_array1(d, at, i8), c_array1(d, ids, i4),
              d[absent], d[first], d[end])
        return 0
    return look


def _add_c():
    X, keys, at, slots, known, size, xs, ids = LAYOUTS["add"].at("X", "keys", "at", "slots", "known", "size", "xs",
                                                                 "ids")

    def add(d):
        return _add(c_array2(d, X, f8), c_array2(d, keys, i8), c_array1(d, at, i8), c_array1(d, slots, i4),
                    c_array2(d, known, i8), d[size], c_array2(d, xs, f8), c_array1(d, ids, i4))
    return add


def _rehash_c():
    known, size, slots = LAYOUTS["rehash"].at("known", "size", "slots")

    def rehash(d):
        _rehash(c_array2(d, known, i8), d[size], c_array1(d, slots, i4))
        return 0
    return rehash


@_linked
def _reached_marks(nxt, frontier, seen) -> int:
    count = 0
    for x in frontier:
        for a in range(nxt.shape[1]):
            y = nxt[x, a]
            if y >= 0 and not seen[y]:
                seen[y] = True
                count += 1
    return count


def _reached_marks_c():
    nxt, frontier, seen = LAYOUTS["reached_marks"].at("next", "frontier", "seen")

    def reached_marks(d):
        return _reached_marks(c_array2(d, nxt, i4), c_array1(d, frontier, i8), c_array1(d, seen, b1))
    return reached_marks


_MAKERS = {"cells_of": _cells_of, "owners_of": _owners_of, "insert": _insert_c, "look": _look_c, "add": _add_c,
           "rehash": _rehash_c, "reached_marks": _reached_marks_c, "q_round": qkernels.q_round_c,
           "q_compare": qkernels.q_compare_c}
assert set(_MAKERS) == set(LAYOUTS)


def build(name: str):
    """numba's C function ``name`` (LAYOUTS), compiled now (uncached: objects.py keeps its
    machine code)."""
    return compiled.compile_c(compiled.C_SIGNATURE, _MAKERS[name](), error_model="numpy")


__all__ = ["build"]
