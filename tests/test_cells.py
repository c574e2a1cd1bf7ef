"""The merge of states by hash-grid cell (mdl/learn/cells.py) against a plain dict."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from mdl.learn.cells import CellTable, cells
from mdl.learn.explorer import StateIndex


def by_dict(batches: list[np.ndarray]) -> list[np.ndarray]:
    """Ids by first appearance of each cell over the batches, in order: the reference."""
    seen: dict[tuple, int] = {}
    out = []
    for keys in batches:
        ids = []
        for row in map(tuple, keys.tolist()):
            ids.append(seen.setdefault(row, len(seen)))
        out.append(np.array(ids, dtype=np.int64))
    return out


@pytest.mark.parametrize("n", [1, 2, 5])
def test_ids_are_those_of_first_appearance_across_growing_batches(n):
    rng = np.random.default_rng(n)
    pool = rng.integers(-(2**62), 2**62, size=(3000, n))  # huge and negative cells too
    pool[:50] = rng.integers(-3, 3, size=(50, n))  # and small ones, near each other
    batches = [pool[rng.integers(0, 3000, size=rng.integers(0, 700))] for _ in range(25)]
    table = CellTable(n, capacity=4)  # grows many times: every rehash is exercised
    for keys, want in zip(batches, by_dict(batches)):
        before = table.size
        ids, fresh = table.insert(np.ascontiguousarray(keys))
        assert (ids == want).all()
        assert (fresh == np.array([i for i, v in enumerate(want) if v >= before and v not in want[:i]])).all()
        assert table.size == before + fresh.size


def test_states_in_one_cell_are_one_state_and_the_first_is_kept():
    index = StateIndex(2, 1e-6)
    X = np.array([[1.0, 2.0], [1.0 + 1e-9, 2.0], [-1.0, 2.0], [1.0, 2.0 - 1e-9], [5e30, -5e30]])
    ids, added = index.insert(X)
    same = cells(X, 1e-6)
    assert (same[0] == same[1]).all()  # ~1e-9 apart: the same cell here
    assert ids.tolist()[:3] == [0, 0, 1] and added == 3 + int(not (same[3] == same[0]).all())
    assert (index.xs[0] == X[0]).all()  # the first of its cell is the state kept
    again, more = index.insert(X[::-1])
    assert more == 0 and again.tolist() == ids.tolist()[::-1]


def test_the_owner_of_a_cell_is_the_same_everywhere_and_spread_evenly():
    from mdl.learn.cells import owners

    # Fixed values: a cluster's driver and workers (other machines, other Python
    # processes with other hash salts) must agree on every cell's shard.
    keys = np.array([[0, 0], [1, -1], [123456789, -987654321]], dtype=np.int64)
    assert owners(keys, 7).tolist() == [1, 2, 4]
    rng = np.random.default_rng(5)
    many = rng.integers(-10**6, 10**6, size=(80_000, 3))
    for parts in (1, 2, 5, 32):
        got = owners(many, parts)
        assert got.min() >= 0 and got.max() < parts
        counts = np.bincount(got, minlength=parts)
        assert counts.min() > 0.9 * many.shape[0] / parts  # no shard holds much less than its share
    assert owners(np.empty((0, 2), dtype=np.int64), 3).size == 0


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("n", [1, 3])
def test_a_merge_of_end_states_numbers_cells_as_first_appearance(monkeypatch, threads, n):
    # StateIndex.merge (cells, then a parallel look-up and an in-order add) against the
    # dict of first appearances over the rows that are ok, batch after batch; the rows
    # that are not ok get the absent id and add nothing.
    from mdl.sim.core import threads as pool

    monkeypatch.setattr(pool, "_threads", threads)
    rng = np.random.default_rng(10 * threads + n)
    tol = 1e-3
    states = rng.standard_normal((2500, n)) * 10.0 ** rng.integers(-4, 6, size=(2500, 1))
    index = StateIndex(n, tol)
    want_ids: dict[tuple, int] = {}
    for _ in range(12):
        F, A = int(rng.integers(0, 400)), 3
        X = states[rng.integers(0, 2500, size=(F, A))] * (1.0 + 1e-12 * rng.standard_normal((F, A, 1)))
        ok = rng.random((F, A)) < 0.8
        before = index.size
        ids, added = index.merge(X, ok, -1)
        keys = cells(X.reshape(-1, n), tol)
        want = [want_ids.setdefault(tuple(k), len(want_ids)) if good else -1
                for k, good in zip(keys.tolist(), ok.reshape(-1))]
        assert ids.dtype == np.int32 and ids.reshape(-1).tolist() == want
        assert added == index.size - before == len(want_ids) - before
        for k, i in want_ids.items():  # the state kept for a cell is its first arrival
            if i >= before:
                first = next(j for j, (kk, good) in enumerate(zip(keys.tolist(), ok.reshape(-1)))
                             if good and tuple(kk) == k)
                assert (index.xs[i] == X.reshape(-1, n)[first]).all()


def test_cells_are_those_of_the_c_library_log1p_and_non_finite_components_have_one_cell():
    import math

    rng = np.random.default_rng(3)
    X = rng.standard_normal((4000, 2)) * 10.0 ** rng.integers(-300, 300, size=(4000, 2))
    X[:4] = [[0.0, -0.0], [np.inf, -np.inf], [np.nan, 1.0], [5e-324, -1.7e308]]
    got = cells(X, 1e-6)
    for row, key in zip(X.tolist(), got.tolist()):
        for v, k in zip(row, key):
            want = np.iinfo(np.int64).min if not math.isfinite(v) else \
                int(math.floor(math.copysign(math.log1p(abs(v)), v) / 1e-6))
            assert k == want, (v, k, want)


_CELLS_TWICE = """
import sys
import numpy as np
from mdl.learn import calls, cells
keys = cells.cells(np.array([[0.5, -2.0], [0.5, -2.0]]), 1e-3)
table = cells.CellTable(2)
table.insert(keys)
cells.owners(keys, 3)
table.merge(np.array([[1.0, 2.0]]), np.ones(1, dtype=bool), 1e-3, np.empty((4, 2)), -1, 4)
print(" ".join(calls.LEARNING.entry(n).source for n in ("cells_of", "insert", "owners_of", "look", "add")),
      "numba" in sys.modules)
"""


@pytest.mark.slow
def test_the_merge_is_compiled_once_per_cache_whichever_of_its_functions_runs_first(tmp_path):
    # A miss of one of learning's functions compiles the whole group at once (objects.py,
    # Group.together), so the second command after an installation loads them all.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    env.pop("MDL_CACHE_DIR", None)
    runs = [subprocess.run([sys.executable, "-c", _CELLS_TWICE], env=env, capture_output=True, text=True)
            for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr + runs[1].stderr
    assert runs[0].stdout.split() == ["compiled"] * 5 + ["True"]
    assert runs[1].stdout.split() == ["cache"] * 5 + ["False"]
    assert runs[0].stderr.count("compiling mdl's learning code") == 1 and runs[1].stderr == ""
