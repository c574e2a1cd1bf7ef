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
