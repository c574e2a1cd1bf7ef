"""The Ray tasks of the sharded exploration and DP (learn/shards.py), and their pieces.

Each task is a pure function of its arguments, which Ray resolves from the cluster's store:
a task lost with its worker is run again with the same inputs and gives the same outputs.
A shard's data is a list of pieces, one per layer: the states first reached there
(``Fresh``), their transitions (``Rows``), and the shard's nodes at each depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.run_mode import NOOP
from .cells import CellTable, cells, owners
from .cluster import compiled
from .dp import node_values, q_values
from .expand import expand_chunk
from .explorer import CHI, CHUNK, CHUNK_RK, TransitionTable
from .product import shape
from .table import UNKNOWN


@dataclass(frozen=True)
class Fresh:
    """The states first reached at one layer on one shard, in id order: their local ids
    follow those of the shard's earlier layers."""

    xs: np.ndarray  # (m, n)
    cells: np.ndarray  # (m, n) int64
    gid: np.ndarray  # (m,) int64: the ids of a run in one process
    terminal: np.ndarray  # (m,), inf where not finite
    goal: np.ndarray  # (m,) bool


@dataclass(frozen=True)
class Rows:
    """The transitions of one ``Fresh``, row by row: the successor's id (CHI, UNKNOWN),
    its shard and local id there (-1 for none), and the duration, cost, cause and rate."""

    next: np.ndarray  # (m, A) int64
    owner: np.ndarray  # (m, A) int64
    local: np.ndarray  # (m, A) int64
    tau: np.ndarray
    cost: np.ndarray
    cause: np.ndarray
    rate: np.ndarray


def new_fresh(system, xs: np.ndarray, cells_: np.ndarray, gid: np.ndarray) -> Fresh:
    """New states with their terminal cost and goal flag (as ``Explorer._grow`` has them)."""
    with np.errstate(all="ignore"):
        term = system.terminal_cost(xs)
        goal = system.at_goal(xs)
    return Fresh(xs, cells_, gid, np.where(np.isfinite(term), term, np.inf), np.asarray(goal, dtype=bool))


def by_local(pieces, name: str) -> np.ndarray:
    """One field of a shard's pieces (one per layer), concatenated: indexed by local id."""
    return np.concatenate([getattr(p, name) for p in pieces])


def expand_task(digest, model_and_sim, parts: int, k: int, fresh: Fresh):
    """Every mode from the states of ``fresh`` that are expanded at depth k (all at the
    root, else those not on the goal): (what ``rows_task`` needs, then one bucket of end
    states (xs, cells, keys) per shard)."""
    model, sim = model_and_sim
    system = compiled(digest, model)
    A, n = len(model.modes), shape(model, system)[0]
    todo = np.arange(fresh.gid.size) if k == 0 else np.flatnonzero(~fresh.goal)
    affine = all(cm.affine is not None for cm in system.modes)
    step = max(1, (CHUNK if affine else CHUNK_RK) // A)
    parts_ = [expand_chunk(system, fresh.xs[todo[i:i + step]], tuple(range(A)), sim)
              for i in range(0, todo.size, step)]
    x = np.concatenate([e.x for e in parts_]) if parts_ else np.empty((0, A, n))
    cols = {name: (np.concatenate([getattr(e, name) for e in parts_]) if parts_ else
                   np.empty((0, A), dtype=np.int8 if name == "cause" else float))
            for name in ("tau", "cost", "cause", "rate")}
    ok = cols["cause"] <= NOOP
    ends = x[ok]  # row-major: by state, then mode, as one process merges them
    keys = (fresh.gid[todo][:, None] * A + np.arange(A))[ok]
    c = cells(ends, model.learn.merge_tol)
    dest = owners(c, parts)
    pending = dict(todo=todo, ok=ok, dest=dest, m=fresh.gid.size, **cols)
    return (pending, *((ends[dest == q], c[dest == q], keys[dest == q]) for q in range(parts)))


def merge_task(n: int, old: int, *args):
    """Merge the arrivals of every shard (``args[old:]``) into this shard's cells (those
    of its ``old`` earlier ``Fresh`` pieces, ``args[:old]``), in the order of their keys.
    Returns ((local id of each arrival, per source), (new xs, new cells, earlier count)),
    and the keys of the new states, sorted."""
    earlier, buckets = args[:old], args[old:]
    size = sum(f.gid.size for f in earlier)
    table = CellTable(n, max(1024, size + sum(b[2].size for b in buckets)))
    if size:
        table.insert(np.concatenate([f.cells for f in earlier]))
    xs = np.concatenate([b[0] for b in buckets])
    cs = np.concatenate([b[1] for b in buckets])
    keys = np.concatenate([b[2] for b in buckets])
    order = np.argsort(keys, kind="stable")  # keys are distinct: (state, mode) pairs
    ids, new = table.insert(np.ascontiguousarray(cs[order]))
    local = np.empty(keys.size, dtype=np.int64)
    local[order] = ids
    splits = np.cumsum([b[2].size for b in buckets])[:-1]
    merged = (np.split(local, splits), xs[order][new], cs[order][new], size)
    return merged, keys[order][new]


def settle_task(digest, model_and_sim, merged, gids: np.ndarray, *earlier: Fresh):
    """This shard's new states (a ``Fresh``), and to each source shard the (id, local id)
    of the state each of its arrivals reached."""
    model, _ = model_and_sim
    per_source, xs, cs, _size = merged
    fresh = new_fresh(compiled(digest, model), xs, cs, gids)
    gid_of = np.concatenate([f.gid for f in earlier] + [gids])
    return (fresh, *((gid_of[loc], loc) for loc in per_source))


def rows_task(A: int, pending: dict, *answers) -> Rows:
    """The transitions of the states an ``expand_task`` ran, from the owners' answers
    (rows it did not run stay unknown, as ``TransitionTable`` fills them)."""
    m, todo, ok, dest = pending["m"], pending["todo"], pending["ok"], pending["dest"]
    cols = {name: np.full((m, A), fill, dtype=dtype) for name, dtype, fill in TransitionTable.FILL}
    nxt = np.full(ok.shape, CHI, dtype=np.int64)
    owner = np.full(ok.shape, -1, dtype=np.int64)
    local = np.full(ok.shape, -1, dtype=np.int64)
    flat = np.flatnonzero(ok.ravel())
    for q, (gid, loc) in enumerate(answers):
        sel = flat[dest == q]
        nxt.flat[sel], owner.flat[sel], local.flat[sel] = gid, q, loc
    full_next = np.full((m, A), UNKNOWN, dtype=np.int64)
    full_owner = np.full((m, A), -1, dtype=np.int64)
    full_local = np.full((m, A), -1, dtype=np.int64)
    full_next[todo], full_owner[todo], full_local[todo] = nxt, owner, local
    cols["tau"][todo], cols["cause"][todo], cols["rate"][todo] = pending["tau"], pending["cause"], pending["rate"]
    cols["cost"][todo] = np.where(ok, pending["cost"], np.inf)
    return Rows(full_next, full_owner, full_local, cols["tau"], cols["cost"], cols["cause"], cols["rate"])


def _frontier(k: int, layer: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The nodes of a layer that choose a mode: all at the root, else those off the goal."""
    return layer if k == 0 else layer[~goal[layer]]


def present_task(parts: int, k: int, layer: np.ndarray, count: int, *pieces):
    """To each shard, the sorted local ids of its states that this shard's frontier at
    depth k reaches (``pieces``: ``count`` Fresh, then as many Rows)."""
    goal = by_local(pieces[:count], "goal")
    frontier = _frontier(k, layer, goal)
    owner = by_local(pieces[count:], "owner")[frontier].ravel()
    local = by_local(pieces[count:], "local")[frontier].ravel()
    return _returns(tuple(np.unique(local[owner == q]) for q in range(parts)))


def union_task(*presence) -> np.ndarray:
    """This shard's layer: its states that any shard's frontier reaches, sorted."""
    return np.unique(np.concatenate(presence))


def values_task(layer: np.ndarray, V: np.ndarray, *requests):
    """The values of this shard's nodes of one layer that each shard asked for."""
    return _returns(tuple(V[np.searchsorted(layer, r)] for r in requests))


def sweep_task(model, k: int, exactly: bool, layer: np.ndarray, count: int, *args) -> np.ndarray:
    """V_k of this shard's nodes of layer k (``args``: ``count`` Fresh, ``count`` Rows,
    then the requests this shard made of each shard and their answers)."""
    fresh, rows, rest = args[:count], args[count:2 * count], args[2 * count:]
    parts = len(rest) // 2
    requests, answers = rest[:parts], rest[parts:]
    terminal, goal = by_local(fresh, "terminal")[layer], by_local(fresh, "goal")[layer]
    owner, local = by_local(rows, "owner")[layer], by_local(rows, "local")[layer]
    chooses = np.ones(layer.size, dtype=bool) if k == 0 else ~goal
    v = np.full(owner.shape, np.inf)
    for q in range(parts):
        sel = (owner == q) & chooses[:, None]
        v[sel] = answers[q][np.searchsorted(requests[q], local[sel])]
    q_rows = q_values(model, by_local(rows, "cost")[layer], by_local(rows, "tau")[layer], v)
    return node_values(q_rows, terminal, goal, k, exactly)


def terminal_task(layer: np.ndarray, count: int, *fresh: Fresh) -> np.ndarray:
    """V_N of this shard's nodes of the last layer: their terminal costs."""
    return by_local(fresh, "terminal")[layer]


def row_task(A: int, local: int, count: int, *pieces) -> dict:
    """One state's row for reading the program: terminal cost, goal flag, transitions
    (``pieces``: ``count`` Fresh, then the Rows of the first of them; a state without
    rows, reached at the last layer, has every transition unknown)."""
    start = 0
    for j, fr in enumerate(pieces[:count]):  # noqa: B007 - j is read after the loop
        if local < start + fr.gid.size:
            break
        start += fr.gid.size
    i = local - start
    rows = pieces[count:]
    row = dict(terminal=float(fr.terminal[i]), goal=bool(fr.goal[i]))
    if j < len(rows):
        r = rows[j]
        return dict(row, next=r.next[i], owner=r.owner[i], local=r.local[i], cost=r.cost[i], tau=r.tau[i])
    return dict(row, next=np.full(A, UNKNOWN), owner=np.full(A, -1), local=np.full(A, -1), cost=np.zeros(A),
                tau=np.zeros(A))


def _returns(out: tuple):
    """A task's returns: Ray stores one return as the value itself, not a 1-tuple."""
    return out if len(out) > 1 else out[0]


def value_at_task(layer: np.ndarray, V: np.ndarray, local: int) -> float:
    return float(V[np.searchsorted(layer, local)])


def reached_task(layers: int, *args) -> bool:
    """Whether a node of this shard at depth 1 or more is on the goal (``args``: the
    ``layers`` layers 1..N, then the Fresh pieces)."""
    goal = by_local(args[layers:], "goal")
    return bool(any(goal[layer].any() for layer in args[:layers]))


def choosers_task(layers: int, *args) -> int:
    """This shard's nodes that choose a mode (``args``: layers 0..N-1, then the Fresh)."""
    goal = by_local(args[layers:], "goal")
    return sum(int(_frontier(k, layer, goal).size) for k, layer in enumerate(args[:layers]))


TASKS = ("expand", "merge", "settle", "rows", "present", "union", "values", "sweep", "terminal", "row",
          "value_at", "reached", "choosers")


__all__ = ["TASKS", "Fresh", "Rows", "by_local", "new_fresh"]
