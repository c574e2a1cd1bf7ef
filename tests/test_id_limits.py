"""More states or nodes than int32 ids can number: refused with a clear message, not
wrapped around (learn/table_limits.py check_ids)."""

from __future__ import annotations

import pytest

from mdl.learn import table_limits
from mdl.learn.qlearn import _Nodes
from mdl.learn.table import TransitionTable
from mdl.learn.table_limits import IdLimit, MemoryLimit


def test_more_states_than_int32_ids_are_refused_before_any_allocation():
    table = TransitionTable(3)
    with pytest.raises(IdLimit, match=r"the distinct states: more than 2147483647, the most that 32-bit ids"):
        table.reserve(2**31)
    assert table.next.shape[0] < 2**20  # nothing was allocated


def test_more_q_nodes_than_int32_ids_are_refused(monkeypatch):
    monkeypatch.setattr(table_limits, "MOST_IDS", 5000)
    nodes = _Nodes(N=3, A=2, init=0.0)
    nodes._reserve_nodes(5000)  # exactly the most: allowed
    with pytest.raises(IdLimit) as err:
        nodes._reserve_nodes(5001)
    assert isinstance(err.value, MemoryLimit)  # a memory stop: the best program so far is kept
    assert "the Q-table's nodes: more than 5000" in str(err.value)


def test_a_merge_that_could_pass_the_ids_is_refused_before_it_writes_one(monkeypatch):
    import numpy as np

    from mdl.learn.table import StateIndex

    monkeypatch.setattr(table_limits, "MOST_IDS", 10)
    index = StateIndex(1, 1e-3)
    index.merge(np.arange(8.0).reshape(4, 2, 1), np.ones((4, 2), bool), -1)  # 8 states: fine
    with pytest.raises(IdLimit):
        index.merge(np.arange(8.0, 12.0).reshape(2, 2, 1), np.ones((2, 2), bool), -1)
    assert index.size == 8 and index.cells.size == 8  # nothing was added


def test_a_q_table_sized_past_the_ids_is_refused(monkeypatch):
    monkeypatch.setattr(table_limits, "MOST_IDS", 5000)
    with pytest.raises(IdLimit):
        _Nodes(N=3, A=2, init=0.0, most=5001)
