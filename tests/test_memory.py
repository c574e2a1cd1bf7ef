"""Memory past the table limit (issue 30, item 3): the tables of one learning are limited
together, every batch of work beside them is bounded, a memory stop leaves the graph whole,
and the message's estimate of what the layer needs is what it takes.
"""

from __future__ import annotations

import dataclasses
import re
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import mdl
from mdl.learn import table_limits
from mdl.learn.learner import learn
from mdl.learn.table import UNKNOWN, TransitionTable
from mdl.learn.table_limits import Ledger, MemoryLimit

ROOT = Path(__file__).resolve().parent.parent
PLANAR = ROOT / "programs" / "planar.mdl"
MANY = ROOT / "tests" / "cases" / "limits" / "ten_thousand_modes.mdl"


@pytest.mark.slow
def test_the_tables_of_learning_are_limited_together(planar, monkeypatch):
    # Planar at N = 7: the exploration's tables take 31 MB and the Q-table 118 MB; each
    # passed a limit of 130 MB alone, together they do not.
    whole = learn(planar.model, 7, "q", system=planar.system)
    assert whole.stopped is None and 130e6 < whole.explorer.ledger.total < 170e6
    monkeypatch.setenv("MDL_MAX_TABLE_BYTES", "130000000")
    result = learn(planar.model, 7, "q", system=planar.system)
    assert result.stopped == "memory_limit" and result.status == "incomplete"
    assert "the Q-table of" in result.message and "with the other tables of learning" in result.message
    assert result.explorer.ledger.total <= 130e6
    # The exploration was whole: the DP answered, the optimum of the graph.
    assert result.program == whole.program and result.cost == whole.cost


@pytest.mark.parametrize("most", [12e6, 20e6, 25e6])
def test_the_estimate_of_a_layer_is_what_the_layer_takes(planar, monkeypatch, most):
    whole = learn(planar.model, 7, "dp", system=planar.system).explorer.ledger.total
    monkeypatch.setenv("MDL_MAX_TABLE_BYTES", str(int(most)))
    result = learn(planar.model, 7, "dp", system=planar.system)
    assert result.stopped == "memory_limit"
    need = re.search(r"at depth 7 of 7 \(whose 38899 states and 10 modes need about ([\d.]+) MiB of tables",
                     result.message)
    assert need, result.message
    assert abs(float(need.group(1)) * 2**20 / whole - 1) < 0.15  # it said 3729 GiB for 3 GB


def test_a_state_is_stored_with_all_its_transitions_or_none(monkeypatch):
    # A stop while its row is made must not leave a state with successors and no costs
    # (the DP read them as free moves, and the path cost read another state's row).
    table = TransitionTable(10, capacity=16, ledger=Ledger())
    table.reserve(40)
    table.clear(slice(0, 40))
    monkeypatch.setenv("MDL_MAX_TABLE_BYTES", str(table.ledger.total + 100))
    xids = np.arange(20, 40)
    with pytest.raises(MemoryLimit):
        table.store(xids, np.zeros((20, 10), dtype=np.int32), tau=np.ones((20, 10)), cost=np.ones((20, 10)),
                    cause=np.zeros((20, 10), dtype=np.int8), rate=np.ones((20, 10)))
    assert (table.next[xids] == UNKNOWN).all() and (table.row[xids] == -1).all()
    assert table.unexpanded(xids).size == 20


@pytest.fixture(scope="module")
def five_hundred():
    """The family of ten_thousand_modes.mdl with 500 modes, every mode compiled and prepared."""
    problem = mdl.load(MANY.read_text().replace("10000", "500").replace("20000", "1000"), file=str(MANY))
    learn(problem.model, 1, "dp", system=problem.system)
    return problem


@pytest.mark.slow
@pytest.mark.parametrize("method", ["dp", "q"])
def test_the_batches_beside_the_tables_are_bounded(monkeypatch, five_hundred, method):
    # 500 modes: a DP chunk of the depth-1 layer was 500 x 500 pairs of temporaries, the
    # size of the tables again; every batch now stays within BATCH_BYTES.
    problem = five_hundred
    monkeypatch.setattr(table_limits, "BATCH_BYTES", 1 << 20)
    tracemalloc.start()
    try:
        result = learn(problem.model, 2, method, system=problem.system)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert result.status == "ok" and result.states == 1001
    assert peak < result.explorer.ledger.total + 4 * (1 << 20) + (1 << 20)


@pytest.mark.slow
def test_a_state_whose_modes_pass_a_batch_is_expanded_in_slices_with_the_ids_of_one_pass(planar, monkeypatch):
    # With room for 4 pairs a batch, each of planar's states is expanded 4 modes at a
    # time (4, 4, 2), each slice merged in turn: the same states, ids and table.
    whole = learn(planar.model, 5, "dp", system=planar.system)
    from mdl.learn.expand import pair_bytes

    monkeypatch.setattr(table_limits, "BATCH_BYTES", 4 * pair_bytes(2))
    sliced = learn(planar.model, 5, "dp", system=planar.system)
    a, b = whole.explorer, sliced.explorer
    assert b._pairs == 4
    assert (sliced.distinct, sliced.states, sliced.pairs) == (whole.distinct, whole.states, whole.pairs)
    assert np.array_equal(a.index.xs[: a.size], b.index.xs[: b.size])
    assert np.array_equal(a.table.next[: a.size], b.table.next[: b.size])
    assert np.array_equal(a.table.column("cost", np.arange(a.size)), b.table.column("cost", np.arange(b.size)))
    assert sliced.program == whole.program and len(whole.program) == 5 and sliced.cost == whole.cost
    # (the model time integrated is a sum of floats, grouped by the slices: equal to rounding)
    assert sliced.stats.time_integrated == pytest.approx(whole.stats.time_integrated, rel=1e-12)
    assert dataclasses.replace(sliced.stats, seconds={}, time_integrated=0.0) == dataclasses.replace(
        whole.stats, seconds={}, time_integrated=0.0)
